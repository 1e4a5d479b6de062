//! Scenario files (TOML). Every field has a documented default; unknown fields are rejected.
//! The scenarios in `envs/` are embedded in the binary, so `Scenario::named("default")` needs no path.

use rand::Rng;
use serde::{Deserialize, Serialize};

use super::driver::{DriverKind, IdmParams};
use super::road::Lane;
use crate::error::{check_cov, check_finite, Error, Result};
use crate::filter::{FilterConfig, FilterOverrides};

/// The scenarios shipped in `envs/`, by name.
pub const EMBEDDED: &[(&str, &str)] = &[
    ("default", include_str!("../../../../envs/default.toml")),
    ("random", include_str!("../../../../envs/random.toml")),
    (
        "validity",
        include_str!("../../../../envs/paper/validity.toml"),
    ),
    (
        "fixed_vs_adaptive",
        include_str!("../../../../envs/paper/fixed_vs_adaptive.toml"),
    ),
    (
        "alpha_behind",
        include_str!("../../../../envs/paper/alpha_behind.toml"),
    ),
    (
        "alpha_ahead",
        include_str!("../../../../envs/paper/alpha_ahead.toml"),
    ),
    (
        "two_vehicles_case1",
        include_str!("../../../../envs/paper/two_vehicles_case1.toml"),
    ),
    (
        "two_vehicles_case2",
        include_str!("../../../../envs/paper/two_vehicles_case2.toml"),
    ),
];

/// Road geometry and vehicle size.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RoadConfig {
    /// Angle θ_r between the ramp and the main road (degrees).
    pub ramp_angle_deg: f64,
    /// Path coordinate at which the merge zone ends; the ego passing it ends the episode (m).
    pub merge_end: f64,
    /// Lane-keeping time constant τ pulling the lateral offset back to 0 (s).
    pub lane_keeping_tau: f64,
    /// Vehicle length; centre distance below it is a collision (m).
    pub vehicle_length: f64,
}

impl Default for RoadConfig {
    fn default() -> Self {
        RoadConfig {
            ramp_angle_deg: 15.0,
            merge_end: 120.0,
            lane_keeping_tau: 1.0,
            vehicle_length: 5.0,
        }
    }
}

/// A vehicle's Gaussian velocity disturbance ε ~ N(mean, cov), world frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NoiseConfig {
    pub mean: [f64; 2],
    pub cov: [[f64; 2]; 2],
}

impl Default for NoiseConfig {
    fn default() -> Self {
        NoiseConfig {
            mean: [0.0, 0.0],
            cov: [[0.04, 0.0], [0.0, 0.04]],
        }
    }
}

/// The ego vehicle (driven through the filter).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EgoConfig {
    pub lane: Lane,
    /// Path coordinate (m; 0 at the merge point).
    pub s: f64,
    /// Speed along the lane (m/s).
    pub v: f64,
    /// Lateral offset (m).
    pub d: f64,
    /// The nominal acceleration ū of the scenario's own planner, used by rollouts and experiments (m/s²).
    pub u_nominal: f64,
    pub noise: NoiseConfig,
}

impl Default for EgoConfig {
    fn default() -> Self {
        EgoConfig {
            lane: Lane::Main,
            s: -60.0,
            v: 20.0,
            d: 0.0,
            u_nominal: 0.0,
            noise: NoiseConfig {
                mean: [0.0, 0.0],
                cov: [[0.01, 0.0], [0.0, 0.01]],
            },
        }
    }
}

/// A human-driven vehicle.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VehicleConfig {
    pub lane: Lane,
    pub s: f64,
    pub v: f64,
    pub d: f64,
    pub driver: DriverKind,
    /// Desired speed of the IDM driver; 0 means the initial speed (m/s).
    pub v_desired: f64,
    pub noise: NoiseConfig,
}

impl Default for VehicleConfig {
    fn default() -> Self {
        VehicleConfig {
            lane: Lane::Ramp,
            s: -50.0,
            v: 20.0,
            d: 0.0,
            driver: DriverKind::Constant,
            v_desired: 0.0,
            noise: NoiseConfig::default(),
        }
    }
}

/// Ranges of a randomized start (the `SafeMerge-v0` distribution). Each `[lo, hi]` is uniform.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RandomConfig {
    /// Number of merging vehicles, inclusive range.
    pub n_merging: [usize; 2],
    pub ego_s: [f64; 2],
    pub ego_v: [f64; 2],
    /// Path coordinate of the first merging vehicle.
    pub first_s: [f64; 2],
    /// Bumper-to-bumper gap to the next merging vehicle behind (m).
    pub gap: [f64; 2],
    /// Merging vehicles' speed.
    pub merging_v: [f64; 2],
    /// Per-axis standard deviation of the merging vehicles' disturbance (m/s).
    pub noise_std: [f64; 2],
    /// Probability of a main-road lead vehicle ahead of the ego.
    pub lead_prob: f64,
    /// Lead vehicle's distance ahead of the ego (m) and speed (m/s).
    pub lead_gap: [f64; 2],
    pub lead_v: [f64; 2],
    /// Driver model of the humans.
    pub driver: DriverKind,
    /// Resampling attempts for a recoverable start before giving up.
    pub max_tries: usize,
}

impl Default for RandomConfig {
    fn default() -> Self {
        RandomConfig {
            n_merging: [1, 3],
            ego_s: [-90.0, -50.0],
            ego_v: [16.0, 24.0],
            first_s: [-80.0, -40.0],
            gap: [12.0, 35.0],
            merging_v: [16.0, 24.0],
            noise_std: [0.05, 0.3],
            lead_prob: 0.3,
            lead_gap: [30.0, 60.0],
            lead_v: [18.0, 25.0],
            driver: DriverKind::Constant,
            max_tries: 100,
        }
    }
}

/// A complete scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Scenario {
    pub name: String,
    pub description: String,
    /// Episode length in steps (the time limit is steps·dt).
    pub steps: usize,
    /// Give the filter the human drivers' current accelerations (V2V); false is the paper's u_m = 0.
    pub predict_others: bool,
    pub road: RoadConfig,
    pub filter: FilterConfig,
    pub idm: IdmParams,
    pub ego: EgoConfig,
    pub vehicles: Vec<VehicleConfig>,
    /// When present, every reset draws a new start from these ranges: the ego's `s` and `v`
    /// (its other fields, noise and lane included, come from `ego`) and every other vehicle
    /// (`vehicles` is ignored).
    pub random: Option<RandomConfig>,
}

impl Default for Scenario {
    fn default() -> Self {
        Scenario {
            name: String::new(),
            description: String::new(),
            steps: 400,
            predict_others: false,
            road: RoadConfig::default(),
            filter: FilterConfig::default(),
            idm: IdmParams::default(),
            ego: EgoConfig::default(),
            vehicles: vec![VehicleConfig::default()],
            random: None,
        }
    }
}

impl Scenario {
    /// Parses TOML and validates it; an error names the field's path.
    pub fn from_toml(text: &str) -> Result<Self> {
        let s: Scenario = crate::error::deserialize("scenario", toml::Deserializer::new(text))?;
        s.validate()?;
        Ok(s)
    }

    /// Reads a TOML file and validates it; an error names the file and the field.
    pub fn from_path(path: &std::path::Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| {
            Error::param(
                "scenario",
                format!("{:?}", path.display().to_string()),
                format!("a readable TOML file ({e})"),
            )
        })?;
        Self::from_toml(&text).map_err(|e| match e {
            Error::Parse { field, message } => Error::Parse {
                field,
                message: format!("{message} (in {})", path.display()),
            },
            other => other,
        })
    }

    /// An embedded scenario by name, or a scenario file: `name_or_path` ending in `.toml` or
    /// naming an existing file is read as a path.
    pub fn load(name_or_path: &str) -> Result<Self> {
        let path = std::path::Path::new(name_or_path);
        if name_or_path.ends_with(".toml") || path.is_file() {
            Self::from_path(path)
        } else {
            Self::named(name_or_path)
        }
    }

    /// Layers filter overrides over the scenario's filter settings, the one place where a
    /// scenario's filter changes. The result is validated (errors name the field); on an error
    /// the scenario is unchanged.
    pub fn override_filter(&mut self, overrides: &FilterOverrides) -> Result<()> {
        self.filter = overrides.apply(self.filter)?;
        Ok(())
    }

    /// An embedded scenario by name.
    pub fn named(name: &str) -> Result<Self> {
        match EMBEDDED.iter().find(|(n, _)| *n == name) {
            Some((_, text)) => Self::from_toml(text),
            None => Err(Error::param(
                "scenario",
                format!("{name:?}"),
                format!(
                    "one of {:?}, a path to a .toml file, or a dict",
                    EMBEDDED.iter().map(|(n, _)| *n).collect::<Vec<_>>()
                ),
            )),
        }
    }

    /// The scenario as TOML text (every field, defaults included).
    pub fn to_toml(&self) -> Result<String> {
        toml::to_string(self).map_err(|e| Error::Parse {
            field: "scenario".into(),
            message: e.to_string(),
        })
    }

    /// Checks every field; the error names the field and its value.
    pub fn validate(&self) -> Result<()> {
        self.filter.validate().map_err(|e| prefix("filter", e))?;
        if self.steps == 0 {
            return Err(Error::param("steps", 0, "steps >= 1"));
        }
        let r = &self.road;
        check_finite("road.ramp_angle_deg", r.ramp_angle_deg)?;
        if !(r.ramp_angle_deg > 0.0 && r.ramp_angle_deg < 90.0) {
            return Err(Error::param(
                "road.ramp_angle_deg",
                r.ramp_angle_deg,
                "0 < ramp_angle_deg < 90",
            ));
        }
        check_finite("road.merge_end", r.merge_end)?;
        positive("road.lane_keeping_tau", r.lane_keeping_tau)?;
        positive("road.vehicle_length", r.vehicle_length)?;
        let idm = &self.idm;
        for (f, x) in [
            ("idm.a_max", idm.a_max),
            ("idm.b_comf", idm.b_comf),
            ("idm.delta", idm.delta),
            ("idm.b_max", idm.b_max),
        ] {
            positive(f, x)?;
        }
        for (f, x) in [("idm.headway", idm.headway), ("idm.s0", idm.s0)] {
            non_negative(f, x)?;
        }
        let e = &self.ego;
        for (f, x) in [
            ("ego.s", e.s),
            ("ego.d", e.d),
            ("ego.u_nominal", e.u_nominal),
        ] {
            check_finite(f, x)?;
        }
        non_negative("ego.v", e.v)?;
        check_noise("ego.noise", &e.noise)?;
        for (i, v) in self.vehicles.iter().enumerate() {
            for (f, x) in [("s", v.s), ("d", v.d)] {
                check_finite(&format!("vehicles[{i}].{f}"), x)?;
            }
            non_negative(&format!("vehicles[{i}].v"), v.v)?;
            non_negative(&format!("vehicles[{i}].v_desired"), v.v_desired)?;
            check_noise(&format!("vehicles[{i}].noise"), &v.noise)?;
        }
        if let Some(rc) = &self.random {
            rc.validate()?;
        }
        Ok(())
    }
}

impl RandomConfig {
    fn validate(&self) -> Result<()> {
        let [n0, n1] = self.n_merging;
        if n0 > n1 || n1 > 16 {
            return Err(Error::param(
                "random.n_merging",
                format!("[{n0}, {n1}]"),
                "lo <= hi <= 16",
            ));
        }
        for (f, [a, b]) in [
            ("random.ego_s", self.ego_s),
            ("random.ego_v", self.ego_v),
            ("random.first_s", self.first_s),
            ("random.gap", self.gap),
            ("random.merging_v", self.merging_v),
            ("random.noise_std", self.noise_std),
            ("random.lead_gap", self.lead_gap),
            ("random.lead_v", self.lead_v),
        ] {
            if !(a.is_finite() && b.is_finite() && a <= b) {
                return Err(Error::param(
                    f,
                    format!("[{a}, {b}]"),
                    "finite [lo, hi] with lo <= hi",
                ));
            }
        }
        for (f, [a, _]) in [
            ("random.ego_v", self.ego_v),
            ("random.merging_v", self.merging_v),
            ("random.noise_std", self.noise_std),
            ("random.lead_v", self.lead_v),
            ("random.gap", self.gap),
        ] {
            non_negative(f, a)?;
        }
        if !(0.0..=1.0).contains(&self.lead_prob) {
            return Err(Error::param(
                "random.lead_prob",
                self.lead_prob,
                "0 <= lead_prob <= 1",
            ));
        }
        if self.max_tries == 0 {
            return Err(Error::param("random.max_tries", 0, "max_tries >= 1"));
        }
        Ok(())
    }

    /// Draws one start: returns the ego (`ego_template` with a drawn `s` and `v`) and writes the
    /// vehicles into `vehicles` (cleared first, so callers can reuse one buffer).
    pub fn sample_into<R: Rng>(
        &self,
        rng: &mut R,
        ego_template: &EgoConfig,
        vehicles: &mut Vec<VehicleConfig>,
    ) -> EgoConfig {
        let mut u = |[a, b]: [f64; 2]| if a < b { rng.random_range(a..b) } else { a };
        let ego = EgoConfig {
            s: u(self.ego_s),
            v: u(self.ego_v),
            ..*ego_template
        };
        let n = rng.random_range(self.n_merging[0]..=self.n_merging[1]);
        let mut u = |[a, b]: [f64; 2]| if a < b { rng.random_range(a..b) } else { a };
        let speed = u(self.merging_v);
        let mut s = u(self.first_s);
        vehicles.clear();
        for _ in 0..n {
            let std = u(self.noise_std);
            vehicles.push(VehicleConfig {
                lane: Lane::Ramp,
                s,
                // Speeds of a platoon differ by little, so that a slot between them stays open.
                v: (speed + u([-1.0, 1.0])).max(0.0),
                d: 0.0,
                driver: self.driver,
                v_desired: 0.0,
                noise: NoiseConfig {
                    mean: [0.0, 0.0],
                    cov: [[std * std, 0.0], [0.0, std * std]],
                },
            });
            s -= u(self.gap) + 5.0;
        }
        if rng.random_bool(self.lead_prob) {
            let mut u = |[a, b]: [f64; 2]| if a < b { rng.random_range(a..b) } else { a };
            vehicles.push(VehicleConfig {
                lane: Lane::Main,
                s: ego.s + u(self.lead_gap),
                v: u(self.lead_v),
                d: 0.0,
                driver: self.driver,
                v_desired: 0.0,
                noise: NoiseConfig::default(),
            });
        }
        ego
    }
}

fn prefix(p: &str, e: Error) -> Error {
    match e {
        Error::InvalidParam {
            field,
            value,
            expected,
        } => Error::InvalidParam {
            field: format!("{p}.{field}"),
            value,
            expected,
        },
        other => other,
    }
}

fn positive(field: &str, x: f64) -> Result<()> {
    check_finite(field, x)?;
    if x > 0.0 {
        Ok(())
    } else {
        Err(Error::param(field, x, format!("{field} > 0")))
    }
}

fn non_negative(field: &str, x: f64) -> Result<()> {
    check_finite(field, x)?;
    if x >= 0.0 {
        Ok(())
    } else {
        Err(Error::param(field, x, format!("{field} >= 0")))
    }
}

fn check_noise(field: &str, n: &NoiseConfig) -> Result<()> {
    for (i, m) in n.mean.iter().enumerate() {
        check_finite(&format!("{field}.mean[{i}]"), *m)?;
    }
    check_cov(&format!("{field}.cov"), n.cov)
}
