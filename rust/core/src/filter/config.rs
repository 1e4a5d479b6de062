//! The filter's configuration: [`FilterConfig`] (every setting, validated), the name-valued
//! settings, and [`FilterOverrides`] (a partial configuration layered over a scenario's).

use serde::{Deserialize, Serialize};

pub use super::modes::FilterMode;
use crate::error::{check_finite, Error, Result};

crate::names::named_enum! {
    /// Which factor multiplies the chance term z·√(ΔxᵀSΔx).
    #[derive(Default)]
    pub enum ChanceMode: "chance" {
        /// k = 2: the condition holds with probability η (default).
        #[default]
        Exact = "exact",
        /// k = 1, as printed in the paper: holds only with probability Φ(z/2).
        Paper = "paper",
    }
}

impl ChanceMode {
    pub fn factor(self) -> f64 {
        match self {
            ChanceMode::Exact => 2.0,
            ChanceMode::Paper => 1.0,
        }
    }
}

crate::names::named_enum! {
    /// What the filter applies when the constraint set at its α is empty.
    #[derive(Default)]
    pub enum InfeasibleMode: "infeasible" {
        /// The deterministic least-violation action (minimax of the normalized violations over
        /// the bounds), the library's behaviour.
        #[default]
        LeastViolation = "least_violation",
        /// ū clipped to the bounds: a traditional CBF-QP that fails and hands ū through (the
        /// validity study's "nominal" comparison).
        Nominal = "nominal",
    }
}

/// The filter's parameters (SI units). Defaults are the paper's validity-test values.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FilterConfig {
    /// Minimum allowed centre distance R_safe (m).
    pub r_safe: f64,
    /// Confidence level η ∈ (0, 1).
    pub eta: f64,
    /// Time step Δt (s).
    pub dt: f64,
    /// Acceleration bounds U_min < U_max (m/s²).
    pub u_min: f64,
    pub u_max: f64,
    /// Nominal CBF parameter ᾱ ≥ 0 (1/s).
    pub alpha: f64,
    pub mode: FilterMode,
    pub chance: ChanceMode,
    /// Speed limits kept over the step: v + a·Δt ∈ [v_min, v_max] (m/s).
    pub v_min: f64,
    pub v_max: f64,
    /// What is applied when the constraint set at α is empty (`least_violation`, `nominal`).
    pub infeasible: InfeasibleMode,
    /// Mode `backup`, and the randomized scenarios' start rule: how far a backup maneuver must
    /// stay valid (s) and the constant part of its distance margin (m).
    pub backup_horizon: f64,
    pub backup_margin: f64,
    /// Mode `backup`: the envelope [lo, hi] (m/s², lo ≤ 0 ≤ hi) of the other vehicles'
    /// accelerations the look-ahead assumes. A vehicle the call gives no bounds for may
    /// accelerate anywhere in it; bounds given per vehicle (the simulator's drivers, or the
    /// standalone call's `others_acc_bounds`) are clipped into it.
    pub others_acc_bounds: [f64; 2],
    /// Mode `backup`: a vehicle behind the ego on its path responds within `response_time` (s)
    /// by braking at least `response_brake` (m/s², positive), the responsibility rule of RSS.
    pub response_time: f64,
    pub response_brake: f64,
}

impl Default for FilterConfig {
    fn default() -> Self {
        FilterConfig {
            r_safe: 8.0,
            eta: 0.99,
            dt: 0.1,
            u_min: -5.0,
            u_max: 3.0,
            alpha: 1.0,
            mode: FilterMode::Adaptive,
            chance: ChanceMode::Exact,
            v_min: 0.0,
            v_max: 40.0,
            infeasible: InfeasibleMode::LeastViolation,
            backup_horizon: 12.0,
            backup_margin: 0.5,
            others_acc_bounds: [-8.0, 0.0],
            response_time: 1.0,
            response_brake: 4.0,
        }
    }
}

impl FilterConfig {
    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<()> {
        for (name, x) in [
            ("r_safe", self.r_safe),
            ("eta", self.eta),
            ("dt", self.dt),
            ("u_min", self.u_min),
            ("u_max", self.u_max),
            ("alpha", self.alpha),
            ("v_min", self.v_min),
            ("v_max", self.v_max),
            ("backup_horizon", self.backup_horizon),
            ("backup_margin", self.backup_margin),
            ("response_time", self.response_time),
            ("response_brake", self.response_brake),
        ] {
            check_finite(name, x)?;
        }
        if self.r_safe <= 0.0 {
            return Err(Error::param("r_safe", self.r_safe, "r_safe > 0"));
        }
        if !(self.eta > 0.0 && self.eta < 1.0) {
            return Err(Error::param("eta", self.eta, "0 < eta < 1"));
        }
        if self.dt <= 0.0 {
            return Err(Error::param("dt", self.dt, "dt > 0"));
        }
        if self.u_min >= self.u_max {
            return Err(Error::param(
                "u_min",
                self.u_min,
                format!("u_min < u_max = {}", self.u_max),
            ));
        }
        if self.alpha < 0.0 {
            return Err(Error::param("alpha", self.alpha, "alpha >= 0"));
        }
        if !(self.backup_horizon >= self.dt && self.backup_horizon <= 600.0) {
            return Err(Error::param(
                "backup_horizon",
                self.backup_horizon,
                format!("dt = {} <= backup_horizon <= 600", self.dt),
            ));
        }
        if self.backup_margin < 0.0 {
            return Err(Error::param(
                "backup_margin",
                self.backup_margin,
                "backup_margin >= 0",
            ));
        }
        let [lo, hi] = self.others_acc_bounds;
        if !(lo.is_finite() && hi.is_finite() && lo <= 0.0 && 0.0 <= hi) {
            return Err(Error::param(
                "others_acc_bounds",
                format!("[{lo}, {hi}]"),
                "finite [lo, hi] with lo <= 0 <= hi",
            ));
        }
        if self.response_time < 0.0 {
            return Err(Error::param(
                "response_time",
                self.response_time,
                "response_time >= 0",
            ));
        }
        if self.response_brake <= 0.0 {
            return Err(Error::param(
                "response_brake",
                self.response_brake,
                "response_brake > 0",
            ));
        }
        if self.v_min > self.v_max {
            return Err(Error::param(
                "v_min",
                self.v_min,
                format!("v_min <= v_max = {}", self.v_max),
            ));
        }
        Ok(())
    }

    /// The look-ahead window in steps: ⌈backup_horizon / Δt⌉.
    pub fn backup_steps(&self) -> usize {
        (self.backup_horizon / self.dt - 1e-9).ceil().max(1.0) as usize
    }

    /// The response time in steps: ⌈response_time / Δt⌉.
    pub fn response_steps(&self) -> usize {
        (self.response_time / self.dt - 1e-9).ceil().max(0.0) as usize
    }

    /// The effective bounds on a for an ego at speed `v`: [U_min, U_max] intersected with
    /// v + a·Δt ∈ [v_min, v_max]; when the speed is already outside the limits, the bound that
    /// brings it back fastest (never an empty interval).
    pub fn effective_bounds(&self, v: f64) -> (f64, f64) {
        // max/min rather than clamp: a NaN speed (bad input to the core API) gives the box, not a panic.
        let lo = ((self.v_min - v) / self.dt).max(self.u_min).min(self.u_max);
        let hi = ((self.v_max - v) / self.dt).max(self.u_min).min(self.u_max);
        (lo, hi)
    }
}

/// Partial filter settings layered over a scenario's (e.g. from `gymnasium.make` keywords).
/// Enums are strings here so that a bad value is reported with its field name.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FilterOverrides {
    #[serde(skip_serializing_if = "Option::is_none")]
    pub r_safe: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub eta: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dt: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub u_min: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub u_max: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub alpha: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mode: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub chance: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub v_min: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub v_max: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub infeasible: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub backup_horizon: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub backup_margin: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub others_acc_bounds: Option<[f64; 2]>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub response_time: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub response_brake: Option<f64>,
}

impl FilterOverrides {
    /// `base` with every given field replaced, validated.
    pub fn apply(&self, base: FilterConfig) -> Result<FilterConfig> {
        let mut c = base;
        let set = |dst: &mut f64, src: Option<f64>| {
            if let Some(x) = src {
                *dst = x;
            }
        };
        set(&mut c.r_safe, self.r_safe);
        set(&mut c.eta, self.eta);
        set(&mut c.dt, self.dt);
        set(&mut c.u_min, self.u_min);
        set(&mut c.u_max, self.u_max);
        set(&mut c.alpha, self.alpha);
        set(&mut c.v_min, self.v_min);
        set(&mut c.v_max, self.v_max);
        set(&mut c.backup_horizon, self.backup_horizon);
        set(&mut c.backup_margin, self.backup_margin);
        set(&mut c.response_time, self.response_time);
        set(&mut c.response_brake, self.response_brake);
        if let Some(b) = self.others_acc_bounds {
            c.others_acc_bounds = b;
        }
        if let Some(m) = &self.mode {
            c.mode = FilterMode::parse(m)?;
        }
        if let Some(k) = &self.chance {
            c.chance = ChanceMode::parse(k)?;
        }
        if let Some(k) = &self.infeasible {
            c.infeasible = InfeasibleMode::parse(k)?;
        }
        c.validate()?;
        Ok(c)
    }
}
