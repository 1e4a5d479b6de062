//! The safety filter: takes the nominal acceleration ū and returns the minimally modified safe
//! one (docs/design.md, "The filter").
//!
//! * [`cbf`]: the pairwise probabilistic CBF terms; [`qp`]: the exact 1-D programs, α*, least
//!   violation, and the planar programs (Clarabel).
//! * [`config`]: the settings; [`call`]: what one call takes and gives (the input, the step);
//!   [`safety`]: the 1-D filter, which computes the shared terms and hands the decision to the
//!   rule of its mode ([`modes`]: `none`, `fixed`, `paper`, `adaptive`, `backup`, one file
//!   each); [`planar`]: the planar form.
//! * [`route`]: the vehicles' routes, for rules that look ahead; [`lookahead`]: where the others
//!   may be, backup maneuvers and whether one stays valid (mode `backup`, and the randomized
//!   scenarios' start rule).

pub mod call;
pub mod cbf;
pub mod config;
pub mod lookahead;
pub mod modes;
pub mod planar;
pub mod qp;
pub mod route;
pub mod safety;

pub use call::{FilterInput, FilterStep, PlanarStep, Step};
pub use cbf::{Agent, Mat2, PairTerm, Shape, Vec2};
pub use config::{ChanceMode, FilterConfig, FilterMode, FilterOverrides, InfeasibleMode, SafeSet};
pub use lookahead::{AccBounds, Ids};
pub use modes::{Context, Rule};
pub use route::{Route, Routes};
pub use safety::{
    check_alpha_nominal, check_others_bounds, check_others_id, unit_direction, SafetyFilter,
};
