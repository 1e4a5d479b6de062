//! safemerge-core: the probabilistic CBF safety filter with adaptive α of Lyu, Luo and Dolan,
//! "Probabilistic Safety-Assured Adaptive Merging Control for Autonomous Vehicles", and a
//! ramp-merging simulator built around it. No Python in here; see `rust/py` for the bindings.
//!
//! * [`filter`]: the filter (terms, QPs, configuration, the rules of its modes, the planar form).
//! * [`world`]: road, vehicles, drivers, scenarios, the simulator, recorded rollouts.
//! * [`env`]: the RL env, the batch of envs, the observation, the `gymnasium.make` keywords.
//! * [`study`]: the paper's experiments. [`render`]: a top-down picture.
//! * [`error`]: the one error type; [`names`]: names and field lists defined once.
//! * [`snapshot`]: saved states (Python's pickles).

pub mod env;
pub mod error;
pub mod filter;
pub mod names;
pub mod render;
pub mod snapshot;
pub mod study;
pub mod world;

pub use env::{
    ActionMode, Autoreset, BatchBuffers, BatchEnv, BatchOut, EnvConfig, Keywords, MergeEnv,
    RewardConfig, StepInfo, Transition,
};
pub use error::{Error, Result};
pub use filter::{
    AccBounds, Agent, ChanceMode, Context, FilterConfig, FilterInput, FilterMode, FilterOverrides,
    FilterStep, Ids, InfeasibleMode, Mat2, PairTerm, PlanarStep, Route, Routes, Rule, SafeSet,
    SafetyFilter, Vec2,
};
pub use names::{Fields, Value};
pub use world::{Contact, Rollout, RolloutConfig, Scenario, Simulator, StepRecord};
