//! A recorded rollout: what [`Simulator::rollout`], the recorded study runs and the replayed
//! validity trials return, one type with one dict conversion in the bindings.
//!
//! `Simulator::rollout` is defined here rather than in `sim.rs`, so that the simulator does not
//! import the rollout that records it (this file builds on `sim.rs`, not the other way round).

use super::sim::{Simulator, StepRecord};
use crate::error::Error;
use crate::filter::FilterStep;

/// How a rollout runs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RolloutConfig {
    /// Steps to run at most.
    pub steps: usize,
    /// A nominal ᾱ for every step (None: the filter's own).
    pub alpha_nominal: Option<f64>,
    /// Stop after the step that ends the episode (a collision or the ego past `road.merge_end`).
    pub stop_at_end: bool,
    /// Stop after a collision (what follows has vehicles passing through each other).
    pub stop_at_collision: bool,
}

impl RolloutConfig {
    /// `steps` steps, the filter's ᾱ, no early stop.
    pub fn steps(steps: usize) -> Self {
        RolloutConfig {
            steps,
            alpha_nominal: None,
            stop_at_end: false,
            stop_at_collision: false,
        }
    }
}

/// The filter columns of row 0, where no decision led to the state: the numbers NaN,
/// `feasible` true, the rest their defaults.
fn start_step() -> FilterStep {
    FilterStep {
        u: f64::NAN,
        alpha: f64::NAN,
        alpha_min: f64::NAN,
        feasible: true,
        ..FilterStep::default()
    }
}

/// A recorded rollout. Row 0 is the start, row k the state after step k. Per-vehicle columns
/// are row-major, rows × n_others.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Rollout {
    pub n_others: usize,
    /// One record per row: time, ū, the filter's decision that led to the row (row 0: ū and the
    /// filter's numbers NaN, `feasible` true, the flags false), the smallest distance, collision
    /// and violation at the row's state, the ego's s and v.
    pub records: Vec<StepRecord>,
    /// World positions and velocities, rows × (1 + n_others) × 2, the ego first.
    pub positions: Vec<f64>,
    pub velocities: Vec<f64>,
    /// The other vehicles' path coordinates and speeds.
    pub others_s: Vec<f64>,
    pub others_v: Vec<f64>,
    /// Centre distances ego–other and h = d² − R_safe².
    pub distances: Vec<f64>,
    pub h: Vec<f64>,
}

impl Rollout {
    /// A rollout whose row 0 is the simulator's current state, with room for `steps` more rows
    /// (up to a cap: a huge `steps` from the user reserves no huge buffer up front).
    pub fn start(sim: &Simulator, steps: usize) -> Self {
        let n = steps.min(1 << 16) + 1;
        let m = sim.others().len();
        let mut tr = Rollout {
            n_others: m,
            records: Vec::with_capacity(n),
            positions: Vec::with_capacity(n * 2 * (1 + m)),
            ..Rollout::default()
        };
        let md = sim
            .distances()
            .iter()
            .copied()
            .fold(f64::INFINITY, f64::min);
        let scn = sim.scenario();
        let rec = StepRecord {
            time: sim.steps_done() as f64 * sim.dt(),
            u_nominal: f64::NAN,
            filter: start_step(),
            min_distance: md,
            collision: md < scn.road.vehicle_length,
            collision_kind: if md < scn.road.vehicle_length {
                sim.contact().code()
            } else {
                0
            },
            violation: md < scn.filter.r_safe,
            ego_s: sim.ego().s,
            ego_v: sim.ego().v,
        };
        tr.push(sim, &rec);
        tr
    }

    /// Appends the simulator's current state, reached by the step `rec`.
    pub fn push(&mut self, sim: &Simulator, rec: &StepRecord) {
        self.records.push(*rec);
        let road = sim.road();
        for v in std::iter::once(sim.ego()).chain(sim.others()) {
            let p = v.position(road);
            let vel = v.tangent(road) * v.v;
            self.positions.extend([p.x, p.y]);
            self.velocities.extend([vel.x, vel.y]);
        }
        self.others_s.extend(sim.others().iter().map(|m| m.s));
        self.others_v.extend(sim.others().iter().map(|m| m.v));
        let r2 = sim.scenario().filter.r_safe.powi(2);
        self.distances.extend_from_slice(sim.distances());
        self.h.extend(sim.distances().iter().map(|d| d * d - r2));
    }

    /// Rows.
    pub fn len(&self) -> usize {
        self.records.len()
    }
    pub fn is_empty(&self) -> bool {
        self.records.is_empty()
    }

    /// The filter's decisions, row by row (row 0: the start's placeholders).
    pub fn filter(&self) -> impl Iterator<Item = &FilterStep> + '_ {
        self.records.iter().map(|r| &r.filter)
    }
}

impl Simulator {
    /// Runs up to `cfg.steps` steps with ū from `policy` (called with the simulator before each
    /// step) and records them; stops at the first error the policy returns or a bad action, and
    /// where `cfg` says.
    pub fn rollout<E: From<Error>>(
        &mut self,
        mut policy: impl FnMut(&Simulator) -> std::result::Result<f64, E>,
        cfg: &RolloutConfig,
    ) -> std::result::Result<Rollout, E> {
        let mut tr = Rollout::start(self, cfg.steps);
        for _ in 0..cfg.steps {
            let u = policy(self)?;
            let rec = self.step(u, cfg.alpha_nominal)?;
            tr.push(self, &rec);
            if (cfg.stop_at_end && self.finished(&rec)) || (cfg.stop_at_collision && rec.collision)
            {
                break;
            }
        }
        Ok(tr)
    }
}
