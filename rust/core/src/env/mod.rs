//! The RL environment over the simulator: one env ([`MergeEnv`]), N envs stepped together
//! ([`BatchEnv`]), the observation, the env's configuration, and the `gymnasium.make` keywords.

pub mod batch;
pub mod config;
pub mod info_columns;
pub mod keywords;
pub mod merge;
pub mod observation;

pub use batch::{Autoreset, BatchBuffers, BatchEnv, BatchOut, InfoOut};
pub use config::{ActionMode, EnvConfig, RewardConfig};
pub use info_columns::{Column, ColumnKind, InfoKeys};
pub use keywords::{Keywords, ENV_KEYWORDS, FILTER_KEYWORDS};
pub use merge::{MergeEnv, StepInfo, Transition};
pub use observation::{
    ObsField, EGO_OBS, LAT_SCALE, MAX_K_NEAREST, OBS_EGO_FIELDS, OBS_VEHICLE_FIELDS,
    PER_VEHICLE_OBS, POS_SCALE, VEL_SCALE,
};
