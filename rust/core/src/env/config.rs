//! The env's configuration (everything that defines an env besides its scenario): the action
//! layout, the reward weights, the observation size.

use serde::{Deserialize, Serialize};

use super::observation::{EGO_OBS, MAX_K_NEAREST, PER_VEHICLE_OBS};
use crate::error::{check_finite, Error, Result};

crate::names::named_enum! {
    /// What the action vector holds.
    #[derive(Default)]
    pub enum ActionMode: "action" {
        /// One component in [-1, 1] mapped linearly to [U_min, U_max].
        #[default]
        Accel = "accel",
        /// Two components: the acceleration as above and ᾱ mapped linearly to `alpha_range`.
        AccelAlpha = "accel_alpha",
    }
}

impl ActionMode {
    pub fn dim(self) -> usize {
        match self {
            ActionMode::Accel => 1,
            ActionMode::AccelAlpha => 2,
        }
    }
}

/// Reward weights; every term is documented in the env docstring and docs/env.md.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RewardConfig {
    /// Speed the planner should reach (m/s).
    pub target_speed: f64,
    /// Weight of the progress term 1 − |v − v_target|/v_target (per step).
    pub w_speed: f64,
    /// Weight of (u/U)² with U = max(|U_min|, U_max) (comfort).
    pub w_accel: f64,
    /// Weight of (jerk·Δt/U)², jerk = (u − u_prev)/Δt (comfort).
    pub w_jerk: f64,
    /// Weight of the filter's intervention |u − ū|/U.
    pub w_intervention: f64,
    /// Subtracted once on collision.
    pub collision_penalty: f64,
    /// Added once when the ego passes the end of the merge zone.
    pub success_bonus: f64,
}

impl Default for RewardConfig {
    fn default() -> Self {
        RewardConfig {
            target_speed: 25.0,
            w_speed: 0.1,
            w_accel: 0.02,
            w_jerk: 0.02,
            w_intervention: 0.05,
            collision_penalty: 10.0,
            success_bonus: 5.0,
        }
    }
}

/// Everything that defines an env besides its scenario.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EnvConfig {
    pub action: ActionMode,
    /// Range of ᾱ for `accel_alpha` (1/s).
    pub alpha_range: [f64; 2],
    /// Number of nearest other vehicles in the observation.
    pub k_nearest: usize,
    pub reward: RewardConfig,
    /// Truncate at the scenario's `steps`. Off for the single Gymnasium env, whose time limit is
    /// Gymnasium's `TimeLimit` wrapper alone (so `gym.make(..., max_episode_steps=K)` holds).
    pub time_limit: bool,
}

impl Default for EnvConfig {
    fn default() -> Self {
        EnvConfig {
            action: ActionMode::Accel,
            alpha_range: [0.0, 1.0],
            k_nearest: 4,
            reward: RewardConfig::default(),
            time_limit: true,
        }
    }
}

impl EnvConfig {
    pub fn validate(&self) -> Result<()> {
        let [a, b] = self.alpha_range;
        if !(a.is_finite() && b.is_finite() && 0.0 <= a && a < b) {
            return Err(Error::param(
                "alpha_range",
                format!("[{a}, {b}]"),
                "0 <= lo < hi, finite",
            ));
        }
        if self.k_nearest == 0 || self.k_nearest > MAX_K_NEAREST {
            return Err(Error::param(
                "k_nearest",
                self.k_nearest,
                format!("1 <= k_nearest <= {MAX_K_NEAREST}"),
            ));
        }
        let r = &self.reward;
        for (f, x) in [
            ("reward.target_speed", r.target_speed),
            ("reward.w_speed", r.w_speed),
            ("reward.w_accel", r.w_accel),
            ("reward.w_jerk", r.w_jerk),
            ("reward.w_intervention", r.w_intervention),
            ("reward.collision_penalty", r.collision_penalty),
            ("reward.success_bonus", r.success_bonus),
        ] {
            check_finite(f, x)?;
        }
        if r.target_speed <= 0.0 {
            return Err(Error::param(
                "reward.target_speed",
                r.target_speed,
                "target_speed > 0",
            ));
        }
        Ok(())
    }

    pub fn obs_dim(&self) -> usize {
        EGO_OBS + PER_VEHICLE_OBS * self.k_nearest
    }
}
