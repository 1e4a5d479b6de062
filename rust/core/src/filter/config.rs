//! The filter's configuration: [`FilterConfig`] (every setting, validated), the name-valued
//! settings, and [`FilterOverrides`] (a partial configuration layered over a scenario's).

use serde::{Deserialize, Serialize};

use super::cbf::{ellipse_matrix, Shape, Vec2};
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

crate::names::named_enum! {
    /// The shape of the safe set around each other vehicle (docs/design.md, "The lane-aware
    /// safe set").
    #[derive(Default)]
    pub enum SafeSet: "safe_set" {
        /// h = ‖Δx‖² − R_safe² (default, the paper's).
        #[default]
        Circle = "circle",
        /// h = ΔxᵀQΔx − 1, Q = t_e t_eᵀ/r_lon² + n_e n_eᵀ/r_lat² in the ego's frame
        /// (`safe_radii` = [r_lon, r_lat]).
        Ellipse = "ellipse",
    }
}

/// A setting's type as it is given in a [`FilterOverrides`]: a number or a pair as it is, a
/// name-valued setting as its name (so that a bad value is reported with its field name).
pub trait Setting: Sized {
    type Given;
    fn from_given(given: &Self::Given) -> Result<Self>;
    /// The finiteness check of `validate`, for a number (the other kinds have checks of their
    /// own).
    fn check_finite(&self, _name: &str) -> Result<()> {
        Ok(())
    }
}

impl Setting for f64 {
    type Given = f64;
    fn from_given(given: &f64) -> Result<f64> {
        Ok(*given)
    }
    fn check_finite(&self, name: &str) -> Result<()> {
        check_finite(name, *self)
    }
}

impl Setting for [f64; 2] {
    type Given = [f64; 2];
    fn from_given(given: &[f64; 2]) -> Result<[f64; 2]> {
        Ok(*given)
    }
}

macro_rules! named_settings {
    ($($t:ty),*) => {$(
        impl Setting for $t {
            type Given = String;
            fn from_given(given: &String) -> Result<$t> {
                <$t>::parse(given)
            }
        }
    )*};
}
named_settings!(FilterMode, ChanceMode, InfeasibleMode, SafeSet);

/// Generates, from the one list of settings below: [`FilterConfig`] with its `Default`, the
/// names in order (`FilterConfig::FIELDS`), the finiteness checks of `validate`, and
/// [`FilterOverrides`] with its `apply`. A new setting is one line in the list (and its checks
/// in `validate`); the Python `SafetyFilter(...)` signature is written out in the bindings
/// (PyO3 wants it literally), and `tests/test_filter_api.py` fails when it differs from this
/// list.
macro_rules! filter_settings {
    ( $( $(#[$meta:meta])* $name:ident : $ty:ty = $default:expr ),+ $(,)? ) => {
        /// The filter's parameters (SI units). Defaults are the paper's validity-test values.
        #[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
        #[serde(deny_unknown_fields, default)]
        pub struct FilterConfig {
            $( $(#[$meta])* pub $name: $ty, )+
        }

        impl Default for FilterConfig {
            fn default() -> Self {
                FilterConfig { $( $name: $default, )+ }
            }
        }

        impl FilterConfig {
            /// The settings' names, in the order of the list (and of the Python signature).
            pub const FIELDS: &'static [&'static str] = &[$( stringify!($name) ),+];

            /// Every number finite, in the order of the list.
            fn check_numbers(&self) -> Result<()> {
                $( Setting::check_finite(&self.$name, stringify!($name))?; )+
                Ok(())
            }
        }

        /// Partial filter settings layered over a scenario's (e.g. from `gymnasium.make`
        /// keywords). Enums are strings here so that a bad value is reported with its field name.
        #[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
        #[serde(deny_unknown_fields)]
        pub struct FilterOverrides {
            $(
                #[serde(skip_serializing_if = "Option::is_none")]
                pub $name: Option<<$ty as Setting>::Given>,
            )+
        }

        impl FilterOverrides {
            /// `base` with every given field replaced (a name parsed, in the order of the list),
            /// validated.
            pub fn apply(&self, base: FilterConfig) -> Result<FilterConfig> {
                let mut c = base;
                $(
                    if let Some(x) = &self.$name {
                        c.$name = <$ty as Setting>::from_given(x)?;
                    }
                )+
                c.validate()?;
                Ok(c)
            }
        }
    };
}

filter_settings! {
    /// Minimum allowed centre distance R_safe (m).
    r_safe: f64 = 8.0,
    /// Confidence level η ∈ (0, 1).
    eta: f64 = 0.99,
    /// Time step Δt (s).
    dt: f64 = 0.1,
    /// Acceleration bounds U_min < U_max (m/s²).
    u_min: f64 = -5.0,
    u_max: f64 = 3.0,
    /// Nominal CBF parameter ᾱ ≥ 0 (1/s).
    alpha: f64 = 1.0,
    mode: FilterMode = FilterMode::Adaptive,
    chance: ChanceMode = ChanceMode::Exact,
    /// Speed limits kept over the step: v + a·Δt ∈ [v_min, v_max] (m/s).
    v_min: f64 = 0.0,
    v_max: f64 = 40.0,
    /// What is applied when the constraint set at α is empty (`least_violation`, `nominal`).
    infeasible: InfeasibleMode = InfeasibleMode::LeastViolation,
    /// Mode `backup`, and the randomized scenarios' start rule: how far a backup maneuver must
    /// stay valid (s) and the constant part of its distance margin (m).
    backup_horizon: f64 = 12.0,
    backup_margin: f64 = 0.5,
    /// Mode `backup`: the envelope [lo, hi] (m/s², lo ≤ 0 ≤ hi) of the other vehicles'
    /// accelerations the look-ahead assumes. A vehicle the call gives no bounds for may
    /// accelerate anywhere in it; bounds given per vehicle (the simulator's drivers, or the
    /// standalone call's `others_acc_bounds`) are clipped into it.
    others_acc_bounds: [f64; 2] = [-8.0, 0.0],
    /// Mode `backup`: a vehicle behind the ego on its path responds within `response_time` (s)
    /// by braking at least `response_brake` (m/s², positive), the responsibility rule of RSS.
    response_time: f64 = 1.0,
    response_brake: f64 = 4.0,
    /// The safe set's shape (`circle`, `ellipse`); `ellipse` is refused with mode `backup`,
    /// whose look-ahead checks circles.
    safe_set: SafeSet = SafeSet::Circle,
    /// `safe_set = "ellipse"`: its semi-axes [r_lon, r_lat] (m) along and across the ego's
    /// direction. r_lon = 8 is the default R_safe (it does not follow `r_safe`); r_lat = 2.5
    /// keeps the centres of two cars abreast 2.5 m apart (0.7 m between the sides of 1.8 m-wide
    /// cars) and leaves a car one 3.2 m lane over outside. Unused by the circle.
    #[serde(deserialize_with = "exact_pair")]
    safe_radii: [f64; 2] = [8.0, 2.5],
}

/// A pair read from a list of exactly two numbers (a TOML array of three is refused rather than
/// cut to its first two).
fn exact_pair<'de, D: serde::Deserializer<'de>>(d: D) -> std::result::Result<[f64; 2], D::Error> {
    let v = Vec::<f64>::deserialize(d)?;
    <[f64; 2]>::try_from(v.as_slice())
        .map_err(|_| serde::de::Error::invalid_length(v.len(), &"an array of length 2"))
}

impl FilterConfig {
    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<()> {
        self.check_numbers()?;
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
        let [r_lon, r_lat] = self.safe_radii;
        if !(r_lon.is_finite() && r_lat.is_finite() && r_lon > 0.0 && r_lat > 0.0) {
            return Err(Error::param(
                "safe_radii",
                format!("[{r_lon}, {r_lat}]"),
                "finite [r_lon, r_lat] with both > 0",
            ));
        }
        if self.safe_set == SafeSet::Ellipse && self.mode == FilterMode::Backup {
            return Err(Error::param(
                "safe_set",
                "\"ellipse\" with mode = \"backup\"",
                "\"circle\" with mode = \"backup\" (its look-ahead checks circles), or another mode",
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

    /// The safe set of a call whose ego moves along the unit direction `dir`.
    #[inline]
    pub fn shape(&self, dir: &Vec2) -> Shape {
        match self.safe_set {
            SafeSet::Circle => Shape::Circle(self.r_safe),
            SafeSet::Ellipse => Shape::Ellipse(ellipse_matrix(dir, self.safe_radii)),
        }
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
