//! The RL environment on top of the simulator: the agent's action is the nominal acceleration ū
//! (and optionally ᾱ); the built-in filter makes it safe. Observation, reward and episode end live
//! here so that the single env and the Rust batch share one implementation.

use serde::{Deserialize, Serialize};

use crate::error::{check_finite, Error, Result};
use crate::filter::FilterConfig;
use crate::filter::FilterStep;
use crate::names::{Fields, Value};
use crate::scenario::Scenario;
use crate::sim::{Simulator, StepRecord};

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

/// Reward weights; every term is documented in the env docstring and README.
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

/// Normalization scales of the observation: positions (m), velocities (m/s), the lateral offset (m).
pub const POS_SCALE: f64 = 150.0;
pub const VEL_SCALE: f64 = 30.0;
pub const LAT_SCALE: f64 = 4.0;
/// Observation elements of the ego, and of each of the k nearest other vehicles.
pub const EGO_OBS: usize = 4;
pub const PER_VEHICLE_OBS: usize = 5;
/// The largest `k_nearest`.
pub const MAX_K_NEAREST: usize = 16;

/// One element of the observation: a short name, what it is, and how it is scaled (every
/// element is clipped to [-1, 1] after scaling). The env docstring's table is generated from these.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ObsField {
    pub name: &'static str,
    pub description: &'static str,
    pub scale: &'static str,
}

const fn obs(name: &'static str, description: &'static str, scale: &'static str) -> ObsField {
    ObsField {
        name,
        description,
        scale,
    }
}

/// The ego's elements, indices 0..EGO_OBS (the scales' numbers are the constants above; a test
/// keeps them equal).
pub const OBS_EGO_FIELDS: [ObsField; EGO_OBS] = [
    obs("v", "ego speed", "/ v_max (40)"),
    obs(
        "s",
        "ego path coordinate s (0 at the merge point; the merge zone ends at 120 m)",
        "/ 150 m",
    ),
    obs(
        "u_prev",
        "previous applied acceleration u",
        "/ max(|U_min|, U_max)",
    ),
    obs("d", "ego lateral offset d", "/ 4 m"),
];

/// The elements of the k-th nearest other vehicle, indices EGO_OBS + PER_VEHICLE_OBS·k + 0..5.
pub const OBS_VEHICLE_FIELDS: [ObsField; PER_VEHICLE_OBS] = [
    obs(
        "dx",
        "x of the k-th nearest other vehicle relative to the ego",
        "/ 150 m",
    ),
    obs("dy", "y of it relative to the ego", "/ 150 m"),
    obs("dvx", "its x velocity relative to the ego", "/ 30 m/s"),
    obs("dvy", "its y velocity relative to the ego", "/ 30 m/s"),
    obs(
        "present",
        "presence flag (1 if the slot holds a vehicle, else 0; the slot is then all 0)",
        "",
    ),
];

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

/// Per-step information, the Gymnasium `info` dict (its keys: [`Fields::names`]).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StepInfo {
    pub u_nominal: f64,
    /// The filter's decision (its info keys: [`FilterStep::visit_fields`]).
    pub filter: FilterStep,
    pub min_distance: f64,
    /// 1.0 when a distance is below R_safe (the safety-gymnasium cost convention).
    pub cost: f64,
    pub collision: bool,
    pub success: bool,
}

impl Fields for StepInfo {
    fn visit(&self, f: &mut impl FnMut(&'static str, Value)) {
        f("u_nominal", self.u_nominal.into());
        self.filter.visit_fields(&mut |_, key, v| f(key, v));
        f("min_distance", self.min_distance.into());
        f("cost", self.cost.into());
        f("collision", self.collision.into());
        f("success", self.success.into());
    }
}

/// The outcome of one env step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Transition {
    pub reward: f64,
    pub terminated: bool,
    pub truncated: bool,
    pub info: StepInfo,
}

/// One merging env: a simulator plus observation, reward and episode logic.
#[derive(Debug, Clone)]
pub struct MergeEnv {
    sim: Simulator,
    cfg: EnvConfig,
    prev_u: f64,
    done: bool,
    /// Scratch: indices of the other vehicles by distance.
    order: Vec<usize>,
}

impl MergeEnv {
    pub fn new(
        scenario: Scenario,
        filter: Option<FilterConfig>,
        cfg: EnvConfig,
        seed: u64,
    ) -> Result<Self> {
        cfg.validate()?;
        let sim = Simulator::new(scenario, filter, seed)?;
        Ok(MergeEnv {
            sim,
            cfg,
            prev_u: 0.0,
            done: false,
            order: Vec::new(),
        })
    }

    pub fn sim(&self) -> &Simulator {
        &self.sim
    }
    pub fn config(&self) -> &EnvConfig {
        &self.cfg
    }
    pub fn obs_dim(&self) -> usize {
        self.cfg.obs_dim()
    }
    pub fn action_dim(&self) -> usize {
        self.cfg.action.dim()
    }
    pub fn max_episode_steps(&self) -> usize {
        self.sim.scenario().steps
    }
    /// Whether the current episode has ended (a new `reset` is due).
    pub fn done(&self) -> bool {
        self.done
    }

    /// Starts an episode and writes the first observation into `obs`.
    pub fn reset(&mut self, seed: Option<u64>, obs: &mut [f32]) {
        self.sim.reset(seed);
        self.prev_u = 0.0;
        self.done = false;
        self.observe(obs);
    }

    /// Checks an action: right length, every element finite. Leaves the env untouched.
    pub fn check_action(&self, action: &[f64]) -> Result<()> {
        if action.len() != self.action_dim() {
            return Err(Error::shape(
                "action",
                format!("({},)", action.len()),
                format!("({},)", self.action_dim()),
            ));
        }
        for (i, a) in action.iter().enumerate() {
            if !a.is_finite() {
                return Err(Error::param(format!("action[{i}]"), a, "a finite number"));
            }
        }
        if !self.sim.started() {
            return Err(Error::State("step() called before reset()".into()));
        }
        Ok(())
    }

    /// Maps an action in [-1, 1]ⁿ (clipped) to (ū, ᾱ).
    pub fn decode_action(&self, action: &[f64]) -> (f64, Option<f64>) {
        let f = &self.sim.scenario().filter;
        let lin = |x: f64, lo: f64, hi: f64| lo + 0.5 * (x.clamp(-1.0, 1.0) + 1.0) * (hi - lo);
        let u = lin(action[0], f.u_min, f.u_max);
        let alpha = match self.cfg.action {
            ActionMode::Accel => None,
            ActionMode::AccelAlpha => Some(lin(
                action[1],
                self.cfg.alpha_range[0],
                self.cfg.alpha_range[1],
            )),
        };
        (u, alpha)
    }

    /// One step with a checked action; writes the next observation into `obs`.
    pub fn step(&mut self, action: &[f64], obs: &mut [f32]) -> Result<Transition> {
        self.check_action(action)?;
        Ok(self.step_unchecked(action, obs))
    }

    pub fn step_unchecked(&mut self, action: &[f64], obs: &mut [f32]) -> Transition {
        let (u_nom, alpha_nom) = self.decode_action(action);
        let rec = self.sim.step_unchecked(u_nom, alpha_nom);
        let success = !rec.collision && rec.ego_s >= self.sim.scenario().road.merge_end;
        let terminated = rec.collision || success;
        let truncated = !terminated
            && self.cfg.time_limit
            && self.sim.steps_done() >= self.sim.scenario().steps;
        let reward = self.reward(&rec, success);
        self.prev_u = rec.filter.u;
        self.done = terminated || truncated;
        self.observe(obs);
        Transition {
            reward,
            terminated,
            truncated,
            info: info_of(&rec, success),
        }
    }

    fn reward(&self, rec: &StepRecord, success: bool) -> f64 {
        let r = &self.cfg.reward;
        let f = &self.sim.scenario().filter;
        let u_scale = f.u_min.abs().max(f.u_max.abs());
        let speed = 1.0 - (rec.ego_v - r.target_speed).abs() / r.target_speed;
        let u = rec.filter.u / u_scale;
        let jerk = (rec.filter.u - self.prev_u) / u_scale;
        let intervention = (rec.filter.u - rec.u_nominal).abs() / u_scale;
        let mut total = r.w_speed * speed
            - r.w_accel * u * u
            - r.w_jerk * jerk * jerk
            - r.w_intervention * intervention;
        if rec.collision {
            total -= r.collision_penalty;
        }
        if success {
            total += r.success_bonus;
        }
        total
    }

    /// The observation (see the env docstring for the table). Every element lies in [-1, 1].
    pub fn observe(&mut self, obs: &mut [f32]) {
        let sim = &self.sim;
        let road = sim.road();
        let f = &sim.scenario().filter;
        let ego = sim.ego();
        let u_scale = f.u_min.abs().max(f.u_max.abs());
        let c = |x: f64| x.clamp(-1.0, 1.0) as f32;
        obs[0] = c(ego.v / f.v_max.max(1.0));
        obs[1] = c(ego.s / POS_SCALE);
        obs[2] = c(self.prev_u / u_scale);
        obs[3] = c(ego.d / LAT_SCALE);
        let pe = ego.position(road);
        let ve = ego.tangent(road) * ego.v;
        self.order.clear();
        self.order.extend(0..sim.others().len());
        let d = sim.distances();
        self.order
            .sort_unstable_by(|&i, &j| d[i].total_cmp(&d[j]).then(i.cmp(&j)));
        let k = self.cfg.k_nearest;
        for slot in 0..k {
            let o =
                &mut obs[EGO_OBS + PER_VEHICLE_OBS * slot..EGO_OBS + PER_VEHICLE_OBS * (slot + 1)];
            match self.order.get(slot) {
                Some(&i) => {
                    let m = &sim.others()[i];
                    let dp = m.position(road) - pe;
                    let dv = m.tangent(road) * m.v - ve;
                    o.copy_from_slice(&[
                        c(dp.x / POS_SCALE),
                        c(dp.y / POS_SCALE),
                        c(dv.x / VEL_SCALE),
                        c(dv.y / VEL_SCALE),
                        1.0,
                    ]);
                }
                None => o.fill(0.0),
            }
        }
    }
}

fn info_of(rec: &StepRecord, success: bool) -> StepInfo {
    StepInfo {
        u_nominal: rec.u_nominal,
        filter: rec.filter,
        min_distance: rec.min_distance,
        cost: if rec.violation { 1.0 } else { 0.0 },
        collision: rec.collision,
        success,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn info_keys_in_order() {
        assert_eq!(
            StepInfo::names(),
            [
                "u_nominal",
                "u_safe",
                "alpha",
                "alpha_min",
                "filter_active",
                "feasible",
                "alpha_dt_exceeds",
                "min_distance",
                "cost",
                "collision",
                "success"
            ]
        );
    }

    #[test]
    fn observation_scales_are_the_constants() {
        assert_eq!(OBS_EGO_FIELDS[1].scale, format!("/ {POS_SCALE} m"));
        assert_eq!(OBS_EGO_FIELDS[3].scale, format!("/ {LAT_SCALE} m"));
        assert_eq!(
            OBS_EGO_FIELDS[0].scale,
            format!("/ v_max ({})", crate::FilterConfig::default().v_max)
        );
        for f in &OBS_VEHICLE_FIELDS[..2] {
            assert_eq!(f.scale, format!("/ {POS_SCALE} m"));
        }
        for f in &OBS_VEHICLE_FIELDS[2..4] {
            assert_eq!(f.scale, format!("/ {VEL_SCALE} m/s"));
        }
        let merge_end = crate::scenario::RoadConfig::default().merge_end;
        assert!(OBS_EGO_FIELDS[1]
            .description
            .contains(&format!("ends at {merge_end} m")));
    }
}
