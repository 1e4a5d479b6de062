//! The ramp-merging simulator: the ego driven through the safety filter, human drivers around it.

use std::sync::Arc;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::driver::DriverKind;
use super::road::Road;
use super::scenario::{Scenario, VehicleConfig};
use super::vehicle::Vehicle;
use crate::error::{check_finite, Error, Result};
use crate::filter::{
    check_alpha_nominal, AccBounds, Agent, FilterInput, FilterStep, Ids, Route, Routes,
    SafetyFilter,
};
use crate::names::{Fields, Value};

thread_local! {
    /// Scratch for the world-frame agents handed to the filter: per thread rather than per env,
    /// so a batch of thousands of envs does not stream one such buffer each through the caches.
    static AGENTS: std::cell::RefCell<Vec<Agent>> = const { std::cell::RefCell::new(Vec::new()) };
    /// Scratch for the other vehicles' routes, filled only for a rule that reads them.
    static ROUTES: std::cell::RefCell<Vec<Route>> = const { std::cell::RefCell::new(Vec::new()) };
    /// Scratch for the other vehicles' acceleration bounds, filled with the routes.
    static BOUNDS: std::cell::RefCell<Vec<AccBounds>> = const { std::cell::RefCell::new(Vec::new()) };
}

crate::names::named_enum! {
    /// What kind of contact a collision was, by where the other vehicle was with respect to the
    /// ego's path: the ego hit a vehicle ahead of it on its path (the ego's to avoid), a vehicle
    /// behind it on its path hit the ego, or a merge or side contact (the other not on the ego's
    /// path, nor the ego on its). Reported per step as its index in [`Contact::NAMES`] (0: no
    /// collision).
    pub enum Contact: "collision_kind" {
        None = "none",
        Ahead = "ahead",
        Behind = "behind",
        Side = "side",
    }
}

impl Contact {
    /// The code reported per step (`collision_kind`): the index in [`Contact::NAMES`].
    pub fn code(self) -> i64 {
        Contact::ALL.iter().position(|&c| c == self).unwrap_or(0) as i64
    }

    /// The contact between the ego and vehicle `m` (both on `Road`'s lanes).
    pub fn between(ego: &Vehicle, m: &Vehicle) -> Contact {
        let on_path =
            Road::shares_path(ego.lane, m.lane, m.s) || Road::shares_path(m.lane, ego.lane, ego.s);
        if !on_path {
            Contact::Side
        } else if m.s > ego.s {
            Contact::Ahead
        } else {
            Contact::Behind
        }
    }
}

/// What one step did and where it left the world.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct StepRecord {
    /// Simulated time after the step (s).
    pub time: f64,
    pub u_nominal: f64,
    /// The filter's decision (computed at the state before the step).
    pub filter: FilterStep,
    /// Smallest centre distance from the ego to another vehicle after the step (+∞ if none).
    pub min_distance: f64,
    /// A centre distance fell below the vehicle length.
    pub collision: bool,
    /// Which kind of collision ([`Contact::code`]; 0: none), with the nearest vehicle.
    pub collision_kind: i64,
    /// A centre distance fell below R_safe.
    pub violation: bool,
    pub ego_s: f64,
    pub ego_v: f64,
}

impl StepRecord {
    /// Whether field `name` of [`Fields::visit`] belongs to the decision taken at the state
    /// before the step (ū and the filter's fields) rather than to the state the step left.
    pub fn is_decision_field(name: &str) -> bool {
        name == "u_nominal" || FilterStep::names().contains(&name)
    }
}

impl Fields for StepRecord {
    fn visit(&self, f: &mut impl FnMut(&'static str, Value)) {
        f("time", self.time.into());
        f("u_nominal", self.u_nominal.into());
        self.filter.visit(f);
        f("min_distance", self.min_distance.into());
        f("collision", self.collision.into());
        f("collision_kind", self.collision_kind.into());
        f("violation", self.violation.into());
        f("ego_s", self.ego_s.into());
        f("ego_v", self.ego_v.into());
    }
}

/// A seeded simulator. One RNG stream per simulator; `reset(Some(seed))` is reproducible bit for bit.
/// Its saved state ([`crate::snapshot`]) includes the stream: a restored simulator continues
/// bit for bit.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(into = "SimState", try_from = "SimState")]
pub struct Simulator {
    /// Shared by the clones of a batch: its hot fields stay in one place in the cache.
    scenario: Arc<Scenario>,
    road: Road,
    filter: SafetyFilter,
    rng: ChaCha8Rng,
    ego: Vehicle,
    others: Vec<Vehicle>,
    steps_done: usize,
    started: bool,
    distances: Vec<f64>,
    /// Scratch: the vehicle configurations of the current start.
    sampled: Vec<VehicleConfig>,
    last: StepRecord,
}

/// What a simulator's saved state holds: the rest is derived (the road, the distances) or scratch.
/// Beside the simulator, not in `snapshot.rs`: it reads private fields (see `snapshot.rs`).
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct SimState {
    scenario: Scenario,
    filter: SafetyFilter,
    rng: ChaCha8Rng,
    ego: Vehicle,
    others: Vec<Vehicle>,
    steps_done: usize,
    started: bool,
    last: StepRecord,
}

impl From<Simulator> for SimState {
    fn from(s: Simulator) -> Self {
        SimState {
            scenario: Arc::unwrap_or_clone(s.scenario),
            filter: s.filter,
            rng: s.rng,
            ego: s.ego,
            others: s.others,
            steps_done: s.steps_done,
            started: s.started,
            last: s.last,
        }
    }
}

impl TryFrom<SimState> for Simulator {
    type Error = Error;
    fn try_from(s: SimState) -> Result<Self> {
        s.scenario.validate()?;
        if s.filter.config() != &s.scenario.filter {
            return Err(Error::param(
                "filter",
                format!("{:?}", s.filter.config()),
                "the scenario's filter settings",
            ));
        }
        let road = Road::new(s.scenario.road.ramp_angle_deg);
        let mut sim = Simulator {
            scenario: Arc::new(s.scenario),
            road,
            filter: s.filter,
            rng: s.rng,
            ego: s.ego,
            others: s.others,
            steps_done: s.steps_done,
            started: s.started,
            distances: Vec::new(),
            sampled: Vec::new(),
            last: s.last,
        };
        sim.update_distances();
        Ok(sim)
    }
}

impl Simulator {
    /// A simulator of `scenario` (validated here; its `filter` is the filter's configuration),
    /// reset with `seed`.
    pub fn new(scenario: Scenario, seed: u64) -> Result<Self> {
        scenario.validate()?;
        let filter = SafetyFilter::from_valid(scenario.filter);
        let road = Road::new(scenario.road.ramp_angle_deg);
        let mut sim = Simulator {
            ego: Vehicle::ego(&scenario.ego),
            others: Vec::new(),
            scenario: Arc::new(scenario),
            road,
            filter,
            rng: ChaCha8Rng::seed_from_u64(seed),
            steps_done: 0,
            started: false,
            distances: Vec::new(),
            sampled: Vec::new(),
            last: StepRecord::default(),
        };
        sim.reset(Some(seed));
        Ok(sim)
    }

    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }
    pub fn road(&self) -> &Road {
        &self.road
    }
    pub fn filter(&self) -> &SafetyFilter {
        &self.filter
    }
    pub fn ego(&self) -> &Vehicle {
        &self.ego
    }
    pub fn others(&self) -> &[Vehicle] {
        &self.others
    }
    pub fn steps_done(&self) -> usize {
        self.steps_done
    }
    pub fn dt(&self) -> f64 {
        self.scenario.filter.dt
    }
    pub fn last(&self) -> &StepRecord {
        &self.last
    }
    /// Centre distances from the ego to each other vehicle, current state.
    pub fn distances(&self) -> &[f64] {
        &self.distances
    }
    /// Whether `step` may be called (after `reset`; stays true after episode end).
    pub fn started(&self) -> bool {
        self.started
    }

    /// Starts a new episode. With a seed the RNG stream is re-seeded; without, it continues.
    /// A randomized scenario draws starts until one is recoverable (see [`Self::recoverable`]).
    pub fn reset(&mut self, seed: Option<u64>) {
        if let Some(s) = seed {
            self.rng = ChaCha8Rng::seed_from_u64(s);
        }
        self.filter.reset();
        self.steps_done = 0;
        self.started = true;
        // The vehicle buffers are reused across resets: a batch of envs keeps its memory where
        // it was first allocated, which matters for cache locality at thousands of envs.
        let mut configs = std::mem::take(&mut self.sampled);
        let scenario = Arc::clone(&self.scenario);
        if let Some(rc) = &scenario.random {
            for _ in 0..rc.max_tries {
                let ego = rc.sample_into(&mut self.rng, &self.scenario.ego, &mut configs);
                self.place(Vehicle::ego(&ego), &configs);
                if self.recoverable() {
                    break;
                }
            }
        } else {
            configs.clone_from(&self.scenario.vehicles);
            self.place(Vehicle::ego(&self.scenario.ego), &configs);
        }
        self.sampled = configs;
        self.last = StepRecord {
            min_distance: self.min_distance(),
            ego_s: self.ego.s,
            ego_v: self.ego.v,
            filter: FilterStep {
                alpha: self.scenario.filter.alpha,
                feasible: true,
                ..FilterStep::default()
            },
            ..StepRecord::default()
        };
    }

    fn place(&mut self, ego: Vehicle, configs: &[VehicleConfig]) {
        self.ego = ego;
        self.others.clear();
        let idm = self.scenario.idm;
        self.others
            .extend(configs.iter().map(|c| Vehicle::from_config(c, &idm)));
        self.update_distances();
    }

    fn update_distances(&mut self) {
        let pe = self.ego.position(&self.road);
        self.distances.clear();
        self.distances.extend(
            self.others
                .iter()
                .map(|m| (pe - m.position(&self.road)).norm()),
        );
    }

    /// The kind of contact with the nearest other vehicle, were they touching
    /// ([`Contact::None`]: no other vehicle).
    pub fn contact(&self) -> Contact {
        self.distances
            .iter()
            .enumerate()
            .min_by(|a, b| a.1.total_cmp(b.1))
            .map_or(Contact::None, |(j, _)| {
                Contact::between(&self.ego, &self.others[j])
            })
    }

    fn min_distance(&self) -> f64 {
        self.distances.iter().copied().fold(f64::INFINITY, f64::min)
    }

    /// A start is recoverable when some backup maneuver is valid at it if the others keep their
    /// speed (docs/design.md, "Look-ahead"): the prediction and the check of mode `backup` with
    /// every other vehicle's bounds [0, 0], whatever the filter's mode and the drivers, so that
    /// the starts do not depend on what the filter assumes of the humans.
    pub fn recoverable(&mut self) -> bool {
        let ego = self.ego.agent(&self.road);
        let dir = self.ego.tangent(&self.road);
        AGENTS.with_borrow_mut(|agents| {
            self.fill_agents(agents, false);
            ROUTES.with_borrow_mut(|routes| {
                BOUNDS.with_borrow_mut(|bounds| {
                    routes.clear();
                    routes.extend(self.others.iter().map(|m| m.route(&self.road)));
                    bounds.clear();
                    bounds.resize(self.others.len(), AccBounds::CONSTANT);
                    self.filter.backup_exists(&FilterInput {
                        routes: Some(Routes {
                            ego: self.ego.route(&self.road),
                            others: routes,
                        }),
                        others_bounds: Some(bounds),
                        others_id: Ids::Index,
                        ..FilterInput::new(&ego, dir, agents, 0.0)
                    })
                })
            })
        })
    }

    /// World-frame agents of the other vehicles; with `with_acc`, their current accelerations.
    fn fill_agents(&self, agents: &mut Vec<Agent>, with_acc: bool) {
        agents.clear();
        for m in &self.others {
            let mut a = m.agent(&self.road);
            if with_acc {
                a.acc = m.tangent(&self.road) * m.acc;
            }
            agents.push(a);
        }
    }

    /// The human drivers' accelerations at the current state, into each vehicle's `acc`.
    fn compute_human_acc(&mut self) {
        let len = self.scenario.road.vehicle_length;
        let t = self.steps_done as f64 * self.dt();
        for i in 0..self.others.len() {
            let m = &self.others[i];
            if m.driver.kind == DriverKind::Constant && m.driver.braking.is_none() {
                self.others[i].acc = 0.0;
                continue;
            }
            // Every other vehicle is a candidate leader, the ego included.
            let others = std::iter::once(&self.ego).chain(
                self.others
                    .iter()
                    .enumerate()
                    .filter(move |(j, _)| *j != i)
                    .map(|(_, o)| o),
            );
            let a = m.driver.accel(m, &self.ego, others, t, len);
            self.others[i].acc = a;
        }
    }

    /// Validates a nominal action without touching the state.
    pub fn check_action(&self, u_nominal: f64, alpha_nominal: Option<f64>) -> Result<()> {
        if !self.started {
            return Err(Error::State("step() called before reset()".into()));
        }
        check_finite("u_nominal", u_nominal)?;
        check_alpha_nominal(alpha_nominal)
    }

    /// Advances one step with nominal acceleration ū (and optionally a nominal ᾱ for this step).
    pub fn step(&mut self, u_nominal: f64, alpha_nominal: Option<f64>) -> Result<StepRecord> {
        self.check_action(u_nominal, alpha_nominal)?;
        Ok(self.step_unchecked(u_nominal, alpha_nominal))
    }

    /// [`Self::step`] for inputs already checked (the batch hot path).
    pub fn step_unchecked(&mut self, u_nominal: f64, alpha_nominal: Option<f64>) -> StepRecord {
        self.compute_human_acc();
        let ego = self.ego.agent(&self.road);
        let dir = self.ego.tangent(&self.road);
        let fs = AGENTS.with_borrow_mut(|agents| {
            self.fill_agents(agents, self.scenario.predict_others);
            let input = FilterInput {
                alpha_nominal,
                others_id: Ids::Index,
                ..FilterInput::new(&ego, dir, agents, u_nominal)
            };
            if !self.filter.wants_routes() {
                return self.filter.filter(&input);
            }
            ROUTES.with_borrow_mut(|routes| {
                BOUNDS.with_borrow_mut(|bounds| {
                    routes.clear();
                    routes.extend(self.others.iter().map(|m| m.route(&self.road)));
                    bounds.clear();
                    bounds.extend(self.others.iter().map(|m| m.driver.bounds(m.v)));
                    let ego = self.ego.route(&self.road);
                    self.filter.filter(&FilterInput {
                        routes: Some(Routes {
                            ego,
                            others: routes,
                        }),
                        others_bounds: Some(bounds),
                        ..input
                    })
                })
            })
        });
        let (dt, tau) = (self.dt(), self.scenario.road.lane_keeping_tau);
        let (v_lo, v_hi) = (self.scenario.filter.v_min, self.scenario.filter.v_max);
        self.ego.advance(
            &self.road,
            fs.u,
            dt,
            v_lo.min(self.ego.v),
            v_hi.max(self.ego.v),
            tau,
            &mut self.rng,
        );
        for m in self.others.iter_mut() {
            m.advance(
                &self.road,
                m.acc,
                dt,
                0.0,
                f64::INFINITY,
                tau,
                &mut self.rng,
            );
        }
        self.steps_done += 1;
        self.update_distances();
        let min_distance = self.min_distance();
        let collision = min_distance < self.scenario.road.vehicle_length;
        let collision_kind = if collision {
            self.contact()
        } else {
            Contact::None
        };
        self.last = StepRecord {
            time: self.steps_done as f64 * dt,
            u_nominal,
            filter: fs,
            min_distance,
            collision,
            collision_kind: collision_kind.code(),
            violation: min_distance < self.scenario.filter.r_safe,
            ego_s: self.ego.s,
            ego_v: self.ego.v,
        };
        self.last
    }

    /// Whether a step ended the episode: a collision, or the ego past `road.merge_end`.
    pub fn finished(&self, rec: &StepRecord) -> bool {
        rec.collision || rec.ego_s >= self.scenario.road.merge_end
    }

    /// The scenario's own constant ū (`ego.u_nominal`), the default planner of rollouts.
    pub fn scenario_u_nominal(&self) -> f64 {
        self.scenario.ego.u_nominal
    }

    /// The predicted routes of the ego and of the other vehicles (as a rule that asks for
    /// them gets them).
    pub fn routes(&self) -> (Route, Vec<Route>) {
        let others = self.others.iter().map(|m| m.route(&self.road)).collect();
        (self.ego.route(&self.road), others)
    }
}
