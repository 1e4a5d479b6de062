//! Look-ahead: backup maneuvers and whether one keeps the ego clear of every other vehicle over a
//! horizon (docs/design.md, "Look-ahead"). The `backup` rule decides with it, and the randomized
//! scenarios' start rule asks it whether a start is recoverable.
//!
//! * [`prediction`]: where each other vehicle may be (its bounds, its role with respect to the
//!   ego's path, the span of its positions per step), and who the vehicles are.
//! * [`plan`]: whether one plan (a first action, then a backup maneuver) is valid.
//! * [`decision`]: the rule: which plan is applied, what is committed.
//!
//! Pure functions of a predicted scene: nothing here reads the filter's configuration or input
//! types (the filter builds the scene, `filter/safety.rs`).

pub mod decision;
pub mod plan;
pub mod prediction;

pub use decision::{backup_exists, with_buffers, Decision, Lookahead, Maneuver, Work};
pub use plan::{
    check_plan, contingency_bound, contingency_holds, joiners_kept, score_plan, tail_min_distance,
    tail_min_span_distance, Check, Limits, PlanCheck, Score, Scratch, Window,
};
pub use prediction::{
    role, spread, AccBounds, Bang, Ids, Prediction, Response, Role, Scene, Span, Track,
};
