//! Scenario files (TOML). Every field has a documented default; unknown fields are rejected.
//! The scenarios in `envs/` are embedded in the binary, so `Scenario::named("default")` needs no path.

use rand::Rng;
use serde::{Deserialize, Serialize};

use super::driver::{BrakeEvent, Driver, DriverKind, IdmParams};
use super::road::Lane;
use crate::error::{check_cov, check_finite, Error, Result};
use crate::filter::{FilterConfig, FilterOverrides};

/// The scenarios shipped in `envs/`, by name.
pub const EMBEDDED: &[(&str, &str)] = &[
    ("default", include_str!("../../../../envs/default.toml")),
    ("random", include_str!("../../../../envs/random.toml")),
    (
        "interactive",
        include_str!("../../../../envs/interactive.toml"),
    ),
    ("idm", include_str!("../../../../envs/humans/idm.toml")),
    (
        "idm_aggressive",
        include_str!("../../../../envs/humans/idm_aggressive.toml"),
    ),
    (
        "braking",
        include_str!("../../../../envs/humans/braking.toml"),
    ),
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
    /// Its own IDM parameters (absent: the scenario's `[idm]`; fields left out of the table take
    /// the IDM defaults).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub idm: Option<IdmParams>,
    /// `cooperative`: the cooperation level c ∈ [0, 1].
    pub cooperation: f64,
    /// `refusing`: its desired speed while it refuses (m/s); 0 means v_desired + 5 m/s.
    pub refuse_speed: f64,
    /// A hard-braking event.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub braking: Option<BrakeEvent>,
    /// Tell the filter it may brake at its b_max at any time (implied by `braking`).
    pub may_brake: bool,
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
            idm: None,
            cooperation: 1.0,
            refuse_speed: 0.0,
            braking: None,
            may_brake: false,
        }
    }
}

/// A refusing driver's speed-up over its desired speed when none is given (m/s).
const REFUSE_GAIN: f64 = 5.0;

impl VehicleConfig {
    /// Its driver; `idm`: the scenario's IDM parameters.
    pub fn driver(&self, idm: &IdmParams) -> Driver {
        let v_desired = if self.v_desired > 0.0 {
            self.v_desired
        } else {
            self.v
        };
        Driver {
            kind: self.driver,
            idm: self.idm.unwrap_or(*idm),
            v_desired,
            cooperation: self.cooperation,
            refuse_speed: if self.refuse_speed > 0.0 {
                self.refuse_speed
            } else {
                v_desired + REFUSE_GAIN
            },
            braking: self.braking,
            may_brake: self.may_brake || self.braking.is_some(),
        }
    }

    /// This vehicle with driver `d` (every parameter of it in this configuration's fields).
    pub fn with_driver(self, d: &Driver) -> Self {
        VehicleConfig {
            driver: d.kind,
            v_desired: d.v_desired,
            idm: Some(d.idm),
            cooperation: d.cooperation,
            refuse_speed: d.refuse_speed,
            braking: d.braking,
            may_brake: d.may_brake,
            ..self
        }
    }
}

/// One kind of driver of a randomized scenario's population, with the ranges its parameters are
/// drawn from per vehicle (each `[lo, hi]` uniform).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DriverRange {
    /// Relative frequency of this kind in the population.
    pub weight: f64,
    pub driver: DriverKind,
    /// IDM parameters (m/s², m/s², s, m, m/s²; δ is the default 4).
    pub a_max: [f64; 2],
    pub b_comf: [f64; 2],
    pub headway: [f64; 2],
    pub s0: [f64; 2],
    pub b_max: [f64; 2],
    /// Desired speed as a factor of the vehicle's drawn speed.
    pub v_desired: [f64; 2],
    /// `cooperative`: the cooperation level c.
    pub cooperation: [f64; 2],
    /// `refusing`: how much faster than its desired speed it drives while it refuses (m/s).
    pub refuse_gain: [f64; 2],
    /// Probability that a vehicle of this kind has a hard-braking event; its start (s into the
    /// episode), duration (s) and deceleration (m/s², at most the vehicle's b_max).
    pub braking_prob: f64,
    pub braking_start: [f64; 2],
    pub braking_duration: [f64; 2],
    pub braking_decel: [f64; 2],
}

impl Default for DriverRange {
    fn default() -> Self {
        let p = IdmParams::default();
        DriverRange {
            weight: 1.0,
            driver: DriverKind::Idm,
            a_max: [p.a_max; 2],
            b_comf: [p.b_comf; 2],
            headway: [p.headway; 2],
            s0: [p.s0; 2],
            b_max: [p.b_max; 2],
            v_desired: [1.0, 1.0],
            cooperation: [1.0, 1.0],
            refuse_gain: [REFUSE_GAIN; 2],
            braking_prob: 0.0,
            braking_start: [0.0, 15.0],
            braking_duration: [0.5, 3.0],
            braking_decel: [3.0, 8.0],
        }
    }
}

/// A uniform draw from `[a, b]` (no draw when a = b, so that fixed values leave the stream alone).
fn uniform<R: Rng>(rng: &mut R, [a, b]: [f64; 2]) -> f64 {
    if a < b {
        rng.random_range(a..b)
    } else {
        a
    }
}

impl DriverRange {
    /// Draws one driver of this kind for a vehicle at speed `v`.
    fn draw<R: Rng>(&self, rng: &mut R, v: f64) -> Driver {
        let idm = IdmParams {
            a_max: uniform(rng, self.a_max),
            b_comf: uniform(rng, self.b_comf),
            headway: uniform(rng, self.headway),
            s0: uniform(rng, self.s0),
            delta: IdmParams::default().delta,
            b_max: uniform(rng, self.b_max),
        };
        let v_desired = v * uniform(rng, self.v_desired);
        let cooperation = uniform(rng, self.cooperation);
        let refuse_speed = v_desired + uniform(rng, self.refuse_gain);
        let braking =
            (self.braking_prob > 0.0 && rng.random_bool(self.braking_prob)).then(|| BrakeEvent {
                start: uniform(rng, self.braking_start),
                duration: uniform(rng, self.braking_duration),
                decel: uniform(rng, self.braking_decel).min(idm.b_max),
            });
        Driver {
            kind: self.driver,
            idm,
            v_desired,
            cooperation,
            refuse_speed,
            braking,
            may_brake: self.braking_prob > 0.0,
        }
    }

    fn validate(&self, field: &str) -> Result<()> {
        non_negative(&format!("{field}.weight"), self.weight)?;
        for (f, [a, b], positive_lo) in [
            ("a_max", self.a_max, true),
            ("b_comf", self.b_comf, true),
            ("headway", self.headway, false),
            ("s0", self.s0, false),
            ("b_max", self.b_max, true),
            ("v_desired", self.v_desired, true),
            ("cooperation", self.cooperation, false),
            ("refuse_gain", self.refuse_gain, false),
            ("braking_start", self.braking_start, false),
            ("braking_duration", self.braking_duration, false),
            ("braking_decel", self.braking_decel, true),
        ] {
            let name = format!("{field}.{f}");
            if !(a.is_finite() && b.is_finite() && a <= b) {
                return Err(Error::param(
                    name,
                    format!("[{a}, {b}]"),
                    "finite [lo, hi] with lo <= hi",
                ));
            }
            if positive_lo {
                positive(&name, a)?;
            } else {
                non_negative(&name, a)?;
            }
        }
        if self.cooperation[1] > 1.0 {
            return Err(Error::param(
                format!("{field}.cooperation"),
                format!("{:?}", self.cooperation),
                "0 <= lo <= hi <= 1",
            ));
        }
        if !(0.0..=1.0).contains(&self.braking_prob) {
            return Err(Error::param(
                format!("{field}.braking_prob"),
                self.braking_prob,
                "0 <= braking_prob <= 1",
            ));
        }
        Ok(())
    }
}

/// Ranges of a randomized start (the `SafeMerge-v0` distribution). Each `[lo, hi]` is uniform.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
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
    /// Driver model of the humans (with the scenario's `[idm]`), unless `drivers` is given.
    pub driver: DriverKind,
    /// Resampling attempts for a recoverable start before giving up.
    pub max_tries: usize,
    /// A population of drivers: when given, each human draws its kind (by weight) and that
    /// kind's parameters, replacing `driver`.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub drivers: Vec<DriverRange>,
    /// Probability of a main-road vehicle behind the ego; its bumper gap (m) and speed (m/s).
    pub follower_prob: f64,
    pub follower_gap: [f64; 2],
    pub follower_v: [f64; 2],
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
            drivers: Vec::new(),
            follower_prob: 0.0,
            follower_gap: [20.0, 40.0],
            follower_v: [18.0, 25.0],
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
        check_idm("idm", &self.idm)?;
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
            if let Some(p) = &v.idm {
                check_idm(&format!("vehicles[{i}].idm"), p)?;
            }
            let c = v.cooperation;
            check_finite(&format!("vehicles[{i}].cooperation"), c)?;
            if !(0.0..=1.0).contains(&c) {
                return Err(Error::param(
                    format!("vehicles[{i}].cooperation"),
                    c,
                    "0 <= cooperation <= 1",
                ));
            }
            non_negative(&format!("vehicles[{i}].refuse_speed"), v.refuse_speed)?;
            if let Some(e) = &v.braking {
                non_negative(&format!("vehicles[{i}].braking.start"), e.start)?;
                non_negative(&format!("vehicles[{i}].braking.duration"), e.duration)?;
                positive(&format!("vehicles[{i}].braking.decel"), e.decel)?;
            }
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
        for (i, d) in self.drivers.iter().enumerate() {
            d.validate(&format!("random.drivers[{i}]"))?;
        }
        if !self.drivers.is_empty() && self.drivers.iter().map(|d| d.weight).sum::<f64>() <= 0.0 {
            return Err(Error::param(
                "random.drivers",
                "weights summing to 0",
                "at least one weight > 0",
            ));
        }
        if !(0.0..=1.0).contains(&self.follower_prob) {
            return Err(Error::param(
                "random.follower_prob",
                self.follower_prob,
                "0 <= follower_prob <= 1",
            ));
        }
        for (f, [a, b]) in [
            ("random.follower_gap", self.follower_gap),
            ("random.follower_v", self.follower_v),
        ] {
            if !(a.is_finite() && b.is_finite() && 0.0 <= a && a <= b) {
                return Err(Error::param(
                    f,
                    format!("[{a}, {b}]"),
                    "finite [lo, hi] with 0 <= lo <= hi",
                ));
            }
        }
        Ok(())
    }

    /// One driver drawn from the population (None: no population, the vehicle keeps `driver`
    /// with the scenario's `[idm]`).
    fn draw_driver<R: Rng>(&self, rng: &mut R, v: f64) -> Option<Driver> {
        if self.drivers.is_empty() {
            return None;
        }
        let total: f64 = self.drivers.iter().map(|d| d.weight).sum();
        let mut x = rng.random_range(0.0..total);
        let kind = self
            .drivers
            .iter()
            .find(|d| {
                x -= d.weight;
                x < 0.0
            })
            .unwrap_or(&self.drivers[self.drivers.len() - 1]);
        Some(kind.draw(rng, v))
    }

    /// Draws one start: returns the ego (`ego_template` with a drawn `s` and `v`) and writes the
    /// vehicles into `vehicles` (cleared first, so callers can reuse one buffer): the merging
    /// platoon on the ramp, then maybe a lead vehicle and a follower on the main road.
    pub fn sample_into<R: Rng>(
        &self,
        rng: &mut R,
        ego_template: &EgoConfig,
        vehicles: &mut Vec<VehicleConfig>,
    ) -> EgoConfig {
        let ego = EgoConfig {
            s: uniform(rng, self.ego_s),
            v: uniform(rng, self.ego_v),
            ..*ego_template
        };
        let n = rng.random_range(self.n_merging[0]..=self.n_merging[1]);
        let speed = uniform(rng, self.merging_v);
        let mut s = uniform(rng, self.first_s);
        vehicles.clear();
        for _ in 0..n {
            let std = uniform(rng, self.noise_std);
            // Speeds of a platoon differ by little, so that a slot between them stays open.
            let v = (speed + uniform(rng, [-1.0, 1.0])).max(0.0);
            let human = self.human(rng, Lane::Ramp, s, v);
            vehicles.push(VehicleConfig {
                noise: NoiseConfig {
                    mean: [0.0, 0.0],
                    cov: [[std * std, 0.0], [0.0, std * std]],
                },
                ..human
            });
            s -= uniform(rng, self.gap) + 5.0;
        }
        if rng.random_bool(self.lead_prob) {
            let s = ego.s + uniform(rng, self.lead_gap);
            let v = uniform(rng, self.lead_v);
            vehicles.push(self.human(rng, Lane::Main, s, v));
        }
        // Drawn only when asked for, so that scenarios without one keep their stream.
        if self.follower_prob > 0.0 && rng.random_bool(self.follower_prob) {
            let s = ego.s - uniform(rng, self.follower_gap) - 5.0;
            let v = uniform(rng, self.follower_v);
            vehicles.push(self.human(rng, Lane::Main, s, v));
        }
        ego
    }

    /// A human at `s` on `lane` at speed `v` with the default noise, its driver `driver` or one
    /// drawn from the population.
    fn human<R: Rng>(&self, rng: &mut R, lane: Lane, s: f64, v: f64) -> VehicleConfig {
        let base = VehicleConfig {
            lane,
            s,
            v,
            d: 0.0,
            driver: self.driver,
            v_desired: 0.0,
            noise: NoiseConfig::default(),
            ..VehicleConfig::default()
        };
        match self.draw_driver(rng, v) {
            Some(d) => base.with_driver(&d),
            None => base,
        }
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

fn check_idm(field: &str, idm: &IdmParams) -> Result<()> {
    for (f, x) in [
        ("a_max", idm.a_max),
        ("b_comf", idm.b_comf),
        ("delta", idm.delta),
        ("b_max", idm.b_max),
    ] {
        positive(&format!("{field}.{f}"), x)?;
    }
    for (f, x) in [("headway", idm.headway), ("s0", idm.s0)] {
        non_negative(&format!("{field}.{f}"), x)?;
    }
    Ok(())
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
