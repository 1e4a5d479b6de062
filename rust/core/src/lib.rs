//! safemerge-core: the probabilistic CBF safety filter with adaptive α of Lyu, Luo and Dolan,
//! "Probabilistic Safety-Assured Adaptive Merging Control for Autonomous Vehicles", and a
//! ramp-merging simulator built around it. No Python in here; see `rust/py` for the bindings.

pub mod cbf;
pub mod error;
pub mod filter;
pub mod names;
pub mod qp;

pub use cbf::{Agent, ChanceMode, Mat2, PairTerm, Vec2};
pub use error::{Error, Result};
pub use filter::{
    FilterConfig, FilterInput, FilterMode, FilterOverrides, FilterStep, InfeasibleMode, PlanarStep,
    SafetyFilter,
};
pub use names::{Fields, Value};
pub mod driver;
pub mod road;
pub mod scenario;
pub mod sim;
pub mod vehicle;

pub use scenario::Scenario;
pub use sim::{Simulator, StepRecord, Trajectory};
pub mod batch;
pub mod env;

pub use batch::{Autoreset, BatchBuffers, BatchEnv, BatchOut};
pub use env::{ActionMode, EnvConfig, MergeEnv, RewardConfig, StepInfo, Transition};
pub mod experiments;
pub mod keywords;
pub mod render;
