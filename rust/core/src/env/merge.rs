//! The RL environment on top of the simulator: the agent's action is the nominal acceleration ū
//! (and optionally ᾱ); the built-in filter makes it safe. Reward and episode end live here, the
//! observation in `observation.rs`, so that the single env and the Rust batch share one
//! implementation.

use std::sync::Arc;

use serde::{Deserialize, Serialize};

use super::config::{ActionMode, EnvConfig};
use super::observation::observe;
use crate::error::{Error, Result};
use crate::filter::FilterStep;
use crate::names::{Fields, Value};
use crate::world::{Scenario, Simulator, StepRecord};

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
    /// Which kind of collision (`world::Contact::code`; 0: none).
    pub collision_kind: i64,
    pub success: bool,
}

impl Fields for StepInfo {
    // Inlined so that a caller's closure is too: the batch step writes the info columns
    // through it once per env (a constant field index per call site, no call per field).
    #[inline(always)]
    fn visit(&self, f: &mut impl FnMut(&'static str, Value)) {
        f("u_nominal", self.u_nominal.into());
        self.filter.visit_fields(&mut |_, key, v| f(key, v));
        f("min_distance", self.min_distance.into());
        f("cost", self.cost.into());
        f("collision", self.collision.into());
        f("collision_kind", self.collision_kind.into());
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

/// One merging env: a simulator plus observation, reward and episode logic. Its saved state
/// ([`crate::snapshot`]) is the simulator's, the configuration and the episode's progress.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(into = "EnvState", try_from = "EnvState")]
pub struct MergeEnv {
    sim: Simulator,
    /// Shared by the clones of a batch (it never changes after construction).
    cfg: Arc<EnvConfig>,
    prev_u: f64,
    done: bool,
}

thread_local! {
    /// Scratch of the observation: indices of the other vehicles by distance. Per thread rather
    /// than per env, like the simulator's scratch, so a batch does not stream one per env.
    static ORDER: std::cell::RefCell<Vec<usize>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// What an env's saved state holds: every field, the configuration by value. Beside the env,
/// not in `snapshot.rs`: it reads private fields (see `snapshot.rs`).
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct EnvState {
    sim: Simulator,
    cfg: EnvConfig,
    prev_u: f64,
    done: bool,
}

impl From<MergeEnv> for EnvState {
    fn from(e: MergeEnv) -> Self {
        EnvState {
            sim: e.sim,
            cfg: Arc::unwrap_or_clone(e.cfg),
            prev_u: e.prev_u,
            done: e.done,
        }
    }
}

impl TryFrom<EnvState> for MergeEnv {
    type Error = Error;
    fn try_from(s: EnvState) -> Result<Self> {
        s.cfg.validate()?;
        Ok(MergeEnv {
            sim: s.sim,
            cfg: Arc::new(s.cfg),
            prev_u: s.prev_u,
            done: s.done,
        })
    }
}

impl MergeEnv {
    /// An env of `scenario` (its `filter` is the filter's configuration) and `cfg`, reset with
    /// `seed`.
    pub fn new(scenario: Scenario, cfg: EnvConfig, seed: u64) -> Result<Self> {
        cfg.validate()?;
        let sim = Simulator::new(scenario, seed)?;
        Ok(MergeEnv {
            sim,
            cfg: Arc::new(cfg),
            prev_u: 0.0,
            done: false,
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

    /// The observation of the current state (the table in `observation.rs`).
    pub fn observe(&mut self, obs: &mut [f32]) {
        ORDER.with_borrow_mut(|order| {
            observe(&self.sim, self.prev_u, self.cfg.k_nearest, order, obs)
        });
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
}

fn info_of(rec: &StepRecord, success: bool) -> StepInfo {
    StepInfo {
        u_nominal: rec.u_nominal,
        filter: rec.filter,
        min_distance: rec.min_distance,
        cost: if rec.violation { 1.0 } else { 0.0 },
        collision: rec.collision,
        collision_kind: rec.collision_kind,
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
                "backup",
                "backup_accepted",
                "backup_min_distance",
                "cost_nominal",
                "min_distance",
                "cost",
                "collision",
                "collision_kind",
                "success"
            ]
        );
    }
}
