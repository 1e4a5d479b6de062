//! The paper's experiments (Section IV) as plain functions over the simulator.
//!
//! * [`run_validity`]: the batched validity study. Trial i draws a start from the scenario's
//!   `[random]` ranges (the simulator's own recoverable-start rule, exactly as a reset of the
//!   scenario's Gymnasium env), a nominal ᾱ and ū from [`ValidityConfig`], and runs to the end of
//!   the episode: the ego past `road.merge_end`, a collision, or `steps`. Trials run in parallel
//!   (rayon, one chunk of trials per task) with a progress callback; trial i depends only on
//!   (seed, i), so the result does not depend on the number of threads or the chunk size.
//! * [`run_trace`]: one recorded rollout with a constant ū and ᾱ, for the figures and for the
//!   fixed-α comparison. [`Fallback::Nominal`] models the "traditional" CBF whose QP simply fails
//!   when its constraint set is empty and hands the nominal ū through.
//!
//! Trial seeds: `trial_seed(seed, i)` (SplitMix64 of SplitMix64(seed) + i) seeds the simulator;
//! ᾱ and ū come from a ChaCha8 stream 1 with the same seed, so they do not shift the noise.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::cbf::Agent;
use crate::error::{Error, Result};
use crate::filter::{FilterConfig, FilterInput, FilterMode, FilterStep, SafetyFilter};
use crate::names::{Fields, Value};
use crate::scenario::Scenario;
use crate::sim::{Simulator, StepRecord};

/// SplitMix64: a fast bijective mixer (Steele et al. 2014), used to derive per-trial seeds.
#[inline]
pub fn splitmix64(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    x ^ (x >> 31)
}

/// The simulator seed of trial `i` of a study seeded with `seed`.
#[inline]
pub fn trial_seed(seed: u64, i: u64) -> u64 {
    splitmix64(splitmix64(seed).wrapping_add(i))
}

/// What a filter does when its constraint set is empty at the α it uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Fallback {
    /// The library's behaviour: the deterministic least-violation action.
    #[default]
    LeastViolation,
    /// A CBF-QP that simply fails: the nominal ū (clipped to the bounds) is applied.
    Nominal,
}

impl Fallback {
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "least_violation" => Ok(Fallback::LeastViolation),
            "nominal" => Ok(Fallback::Nominal),
            _ => Err(Error::param(
                "fallback",
                format!("{s:?}"),
                "\"least_violation\" or \"nominal\"",
            )),
        }
    }
    pub fn name(self) -> &'static str {
        match self {
            Fallback::LeastViolation => "least_violation",
            Fallback::Nominal => "nominal",
        }
    }
}

/// A simulator plus the filter decision rule: the library filter inside the simulator, or, for
/// [`Fallback::Nominal`], an outside filter whose output is applied through a `none` filter.
struct Runner {
    sim: Simulator,
    /// Some for [`Fallback::Nominal`]: the filter that decides; the simulator's own is `none`.
    outer: Option<SafetyFilter>,
    agents: Vec<Agent>,
}

impl Runner {
    fn new(
        scenario: Scenario,
        filter: FilterConfig,
        fallback: Fallback,
        seed: u64,
    ) -> Result<Self> {
        let nominal = fallback == Fallback::Nominal && filter.mode != FilterMode::None;
        let (sim_cfg, outer) = if nominal {
            if scenario.predict_others {
                return Err(Error::param(
                    "fallback",
                    "\"nominal\"",
                    "a scenario with predict_others = false",
                ));
            }
            let mut none = filter;
            none.mode = FilterMode::None;
            (none, Some(SafetyFilter::new(filter)?))
        } else {
            (filter, None)
        };
        Ok(Runner {
            sim: Simulator::new(scenario, Some(sim_cfg), seed)?,
            outer,
            agents: Vec::new(),
        })
    }

    fn reset(&mut self, seed: u64) {
        self.sim.reset(Some(seed));
        if let Some(f) = &mut self.outer {
            f.reset();
        }
    }

    /// One step; the record's `filter` is the deciding filter's step with `u` the applied action.
    fn step(&mut self, u_nominal: f64, alpha_nominal: Option<f64>) -> StepRecord {
        let Some(f) = &mut self.outer else {
            return self.sim.step_unchecked(u_nominal, alpha_nominal);
        };
        let road = *self.sim.road();
        let ego = self.sim.ego().agent(&road);
        let dir = self.sim.ego().tangent(&road);
        self.agents.clear();
        self.agents
            .extend(self.sim.others().iter().map(|m| m.agent(&road)));
        let fs = f.filter(&FilterInput {
            ego: &ego,
            dir,
            others: &self.agents,
            u_nominal,
            alpha_nominal,
        });
        let applied = if fs.feasible {
            fs.u
        } else {
            u_nominal.clamp(fs.lo, fs.hi)
        };
        let mut rec = self.sim.step_unchecked(applied, None);
        rec.u_nominal = u_nominal;
        rec.filter = FilterStep {
            u: applied,
            active: applied != u_nominal.clamp(fs.lo, fs.hi),
            ..fs
        };
        rec
    }

    fn finished(&self, rec: &StepRecord) -> bool {
        rec.collision || rec.ego_s >= self.sim.scenario().road.merge_end
    }
}

// ---------------------------------------------------------------------------------------------
// The validity study

/// The validity study: the start distribution is `scenario.random` (required), the filter is
/// `scenario.filter`; per trial ᾱ ~ U(alpha_range) and ū ~ U(u_nominal_range) (lo = hi: fixed).
#[derive(Debug, Clone)]
pub struct ValidityConfig {
    pub scenario: Scenario,
    pub alpha_range: [f64; 2],
    pub u_nominal_range: [f64; 2],
    pub fallback: Fallback,
    /// Trials per parallel task (and per progress callback).
    pub chunk: usize,
}

impl ValidityConfig {
    /// The defaults of the experiment: ᾱ ~ U(0.1, 1), the scenario's constant ū. (The paper gives
    /// no range; above ᾱ ≈ 1 the 0-violation claim stops holding, see docs/experiments.md.)
    pub fn new(scenario: Scenario) -> Self {
        let u = scenario.ego.u_nominal;
        ValidityConfig {
            scenario,
            alpha_range: [0.1, 1.0],
            u_nominal_range: [u, u],
            fallback: Fallback::LeastViolation,
            chunk: 500,
        }
    }

    pub fn validate(&self) -> Result<()> {
        self.scenario.validate()?;
        if self.scenario.random.is_none() {
            return Err(Error::param(
                "scenario.random",
                "None",
                "a scenario with a [random] section (the start distribution)",
            ));
        }
        for (f, [a, b]) in [
            ("alpha_range", self.alpha_range),
            ("u_nominal_range", self.u_nominal_range),
        ] {
            if !(a.is_finite() && b.is_finite() && a <= b) {
                return Err(Error::param(
                    f,
                    format!("[{a}, {b}]"),
                    "finite [lo, hi] with lo <= hi",
                ));
            }
        }
        if self.alpha_range[0] < 0.0 {
            return Err(Error::param(
                "alpha_range",
                self.alpha_range[0],
                "alpha_range[0] >= 0",
            ));
        }
        if self.chunk == 0 {
            return Err(Error::param("chunk", 0, "chunk >= 1"));
        }
        Ok(())
    }
}

/// The outcome of one trial. Step indices count from 1 (the first step); `None`: never.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TrialStats {
    pub alpha_nominal: f64,
    pub u_nominal: f64,
    pub ego_s0: f64,
    pub ego_v0: f64,
    /// Initial distance to the nearest other vehicle.
    pub d0: f64,
    /// The start passed the recoverable-start check (else `max_tries` draws all failed).
    pub recoverable: bool,
    pub steps: u32,
    /// Smallest distance to any other vehicle over the trial (start included).
    pub min_distance: f64,
    pub collision_step: Option<u32>,
    pub first_violation: Option<u32>,
    pub violation_steps: u32,
    pub first_infeasible: Option<u32>,
    pub infeasible_steps: u32,
    pub first_alpha_dt: Option<u32>,
    pub alpha_dt_steps: u32,
    pub active_steps: u32,
    pub max_alpha: f64,
    /// The ego reached `road.merge_end` without a collision.
    pub success: bool,
    /// At the end: how many other vehicles are behind the ego along the path.
    pub ahead_of: u32,
    pub n_others: u32,
}

impl TrialStats {
    pub fn collision(&self) -> bool {
        self.collision_step.is_some()
    }
    pub fn violation(&self) -> bool {
        self.first_violation.is_some()
    }
    /// `event` happened after (or at) a step whose filter was infeasible.
    fn after_infeasible(&self, event: Option<u32>) -> Option<bool> {
        event.map(|e| self.first_infeasible.is_some_and(|k| k <= e))
    }
    fn after_alpha_dt(&self, event: Option<u32>) -> Option<bool> {
        event.map(|e| self.first_alpha_dt.is_some_and(|k| k <= e))
    }
}

/// A step index as an int: −1 for never.
fn step_of(x: Option<u32>) -> i64 {
    x.map_or(-1, i64::from)
}

impl Fields for TrialStats {
    fn visit(&self, f: &mut impl FnMut(&'static str, Value)) {
        f("alpha_nominal", self.alpha_nominal.into());
        f("u_nominal", self.u_nominal.into());
        f("ego_s0", self.ego_s0.into());
        f("ego_v0", self.ego_v0.into());
        f("d0", self.d0.into());
        f("min_distance", self.min_distance.into());
        f("max_alpha", self.max_alpha.into());
        f("recoverable", self.recoverable.into());
        f("success", self.success.into());
        f("collision", self.collision().into());
        f("violation", self.violation().into());
        f("steps", self.steps.into());
        f("collision_step", step_of(self.collision_step).into());
        f("first_violation", step_of(self.first_violation).into());
        f("first_infeasible", step_of(self.first_infeasible).into());
        f("first_alpha_dt", step_of(self.first_alpha_dt).into());
        f("violation_steps", self.violation_steps.into());
        f("infeasible_steps", self.infeasible_steps.into());
        f("alpha_dt_steps", self.alpha_dt_steps.into());
        f("active_steps", self.active_steps.into());
        f("ahead_of", self.ahead_of.into());
        f("n_others", self.n_others.into());
    }
}

/// Draws trial i's start, ᾱ and ū into `runner`.
fn setup_trial(runner: &mut Runner, cfg: &ValidityConfig, seed: u64, i: u64) -> (f64, f64, bool) {
    let ts = trial_seed(seed, i);
    runner.reset(ts);
    let recoverable = runner.sim.recoverable();
    let mut rng = ChaCha8Rng::seed_from_u64(ts);
    rng.set_stream(1);
    let mut u = |[a, b]: [f64; 2]| if a < b { rng.random_range(a..b) } else { a };
    let alpha = u(cfg.alpha_range);
    let u_nom = u(cfg.u_nominal_range);
    (alpha, u_nom, recoverable)
}

fn run_trial_in(
    runner: &mut Runner,
    cfg: &ValidityConfig,
    seed: u64,
    i: u64,
    mut on_step: impl FnMut(&Simulator, &StepRecord),
) -> TrialStats {
    let (alpha, u_nom, recoverable) = setup_trial(runner, cfg, seed, i);
    let min0 = runner.sim.last().min_distance;
    let mut st = TrialStats {
        alpha_nominal: alpha,
        u_nominal: u_nom,
        ego_s0: runner.sim.ego().s,
        ego_v0: runner.sim.ego().v,
        d0: min0,
        recoverable,
        min_distance: min0,
        max_alpha: 0.0,
        ..TrialStats::default()
    };
    let r_safe = cfg.scenario.filter.r_safe;
    if min0 < r_safe {
        st.first_violation = Some(0);
    }
    for k in 1..=cfg.scenario.steps as u32 {
        let rec = runner.step(u_nom, Some(alpha));
        on_step(&runner.sim, &rec);
        st.steps = k;
        st.min_distance = st.min_distance.min(rec.min_distance);
        let f = &rec.filter;
        st.max_alpha = st.max_alpha.max(f.alpha);
        if !f.feasible {
            st.infeasible_steps += 1;
            st.first_infeasible.get_or_insert(k);
        }
        if f.alpha_dt_exceeds {
            st.alpha_dt_steps += 1;
            st.first_alpha_dt.get_or_insert(k);
        }
        st.active_steps += f.active as u32;
        if rec.violation {
            st.violation_steps += 1;
            st.first_violation.get_or_insert(k);
        }
        if rec.collision {
            st.collision_step = Some(k);
        }
        if runner.finished(&rec) {
            st.success = !rec.collision;
            break;
        }
    }
    let es = runner.sim.ego().s;
    st.ahead_of = runner.sim.others().iter().filter(|m| m.s < es).count() as u32;
    st.n_others = runner.sim.others().len() as u32;
    st
}

/// Runs trial `i` alone (the same numbers as inside [`run_validity`]).
pub fn validity_trial(cfg: &ValidityConfig, seed: u64, i: u64) -> Result<TrialStats> {
    cfg.validate()?;
    let mut runner = Runner::new(cfg.scenario.clone(), cfg.scenario.filter, cfg.fallback, 0)?;
    Ok(run_trial_in(&mut runner, cfg, seed, i, |_, _| {}))
}

/// Runs trials `0..trials`, in parallel. `progress(n)` is called after each chunk with the number
/// of trials it finished (from any worker thread); when it returns false, the remaining chunks
/// are skipped and the study returns [`Error::State`] ("interrupted").
pub fn run_validity(
    cfg: &ValidityConfig,
    seed: u64,
    trials: usize,
    progress: &(dyn Fn(usize) -> bool + Sync),
) -> Result<Vec<TrialStats>> {
    cfg.validate()?;
    // Build once to surface configuration errors before going parallel.
    let proto = Runner::new(cfg.scenario.clone(), cfg.scenario.filter, cfg.fallback, 0)?;
    let stop = std::sync::atomic::AtomicBool::new(false);
    let mut out = vec![TrialStats::default(); trials];
    out.par_chunks_mut(cfg.chunk)
        .enumerate()
        .for_each(|(c, rows)| {
            if stop.load(std::sync::atomic::Ordering::Relaxed) {
                return;
            }
            let mut runner = Runner {
                sim: proto.sim.clone(),
                outer: proto.outer.clone(),
                agents: Vec::new(),
            };
            let base = (c * cfg.chunk) as u64;
            for (j, row) in rows.iter_mut().enumerate() {
                *row = run_trial_in(&mut runner, cfg, seed, base + j as u64, |_, _| {});
            }
            if !progress(rows.len()) {
                stop.store(true, std::sync::atomic::Ordering::Relaxed);
            }
        });
    if stop.into_inner() {
        return Err(Error::State("validity study interrupted".into()));
    }
    Ok(out)
}

/// Totals over a validity study.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ValiditySummary {
    pub trials: usize,
    pub unrecoverable_starts: usize,
    pub collisions: usize,
    /// Collisions with the filter feasible at every step up to the collision.
    pub collisions_while_feasible: usize,
    /// Collisions after (or at) a step at which the constraint set was empty.
    pub collisions_after_infeasible: usize,
    /// Trials with a distance below R_safe at some step.
    pub violation_trials: usize,
    pub violations_while_feasible: usize,
    pub violations_after_infeasible: usize,
    /// Violations while feasible that followed a step with α·Δt > 1.
    pub violations_while_feasible_after_alpha_dt: usize,
    pub violation_steps: u64,
    pub trials_with_infeasible: usize,
    pub infeasible_steps: u64,
    pub trials_with_alpha_dt: usize,
    pub alpha_dt_steps: u64,
    pub steps: u64,
    pub successes: usize,
    /// Trials that end ahead of every other vehicle.
    pub ahead_of_all: usize,
    pub min_distance: f64,
    pub max_alpha: f64,
}

impl Fields for ValiditySummary {
    fn visit(&self, f: &mut impl FnMut(&'static str, Value)) {
        f("trials", self.trials.into());
        f("unrecoverable_starts", self.unrecoverable_starts.into());
        f("collisions", self.collisions.into());
        f(
            "collisions_while_feasible",
            self.collisions_while_feasible.into(),
        );
        f(
            "collisions_after_infeasible",
            self.collisions_after_infeasible.into(),
        );
        f("violation_trials", self.violation_trials.into());
        f(
            "violations_while_feasible",
            self.violations_while_feasible.into(),
        );
        f(
            "violations_after_infeasible",
            self.violations_after_infeasible.into(),
        );
        f(
            "violations_while_feasible_after_alpha_dt",
            self.violations_while_feasible_after_alpha_dt.into(),
        );
        f("violation_steps", self.violation_steps.into());
        f("trials_with_infeasible", self.trials_with_infeasible.into());
        f("infeasible_steps", self.infeasible_steps.into());
        f("trials_with_alpha_dt", self.trials_with_alpha_dt.into());
        f("alpha_dt_steps", self.alpha_dt_steps.into());
        f("steps", self.steps.into());
        f("successes", self.successes.into());
        f("ahead_of_all", self.ahead_of_all.into());
        f("min_distance", self.min_distance.into());
        f("max_alpha", self.max_alpha.into());
    }
}

pub fn summarize(stats: &[TrialStats]) -> ValiditySummary {
    let mut s = ValiditySummary {
        trials: stats.len(),
        min_distance: f64::INFINITY,
        ..Default::default()
    };
    for t in stats {
        s.unrecoverable_starts += !t.recoverable as usize;
        if let Some(after) = t.after_infeasible(t.collision_step) {
            s.collisions += 1;
            s.collisions_after_infeasible += after as usize;
            s.collisions_while_feasible += !after as usize;
        }
        if let Some(after) = t.after_infeasible(t.first_violation) {
            s.violation_trials += 1;
            s.violations_after_infeasible += after as usize;
            s.violations_while_feasible += !after as usize;
            if !after && t.after_alpha_dt(t.first_violation) == Some(true) {
                s.violations_while_feasible_after_alpha_dt += 1;
            }
        }
        s.violation_steps += t.violation_steps as u64;
        s.trials_with_infeasible += (t.infeasible_steps > 0) as usize;
        s.infeasible_steps += t.infeasible_steps as u64;
        s.trials_with_alpha_dt += (t.alpha_dt_steps > 0) as usize;
        s.alpha_dt_steps += t.alpha_dt_steps as u64;
        s.steps += t.steps as u64;
        s.successes += t.success as usize;
        s.ahead_of_all += (t.ahead_of == t.n_others) as usize;
        s.min_distance = s.min_distance.min(t.min_distance);
        s.max_alpha = s.max_alpha.max(t.max_alpha);
    }
    s
}

// ---------------------------------------------------------------------------------------------
// Recorded rollouts

/// One recorded rollout. Row 0 is the start (filter columns NaN / false); row k the state after
/// step k. Per-vehicle columns are row-major, rows × n_others.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Trace {
    pub n_others: usize,
    pub time: Vec<f64>,
    pub ego_s: Vec<f64>,
    pub ego_v: Vec<f64>,
    pub others_s: Vec<f64>,
    pub others_v: Vec<f64>,
    pub distances: Vec<f64>,
    pub u_nominal: Vec<f64>,
    pub u: Vec<f64>,
    pub alpha: Vec<f64>,
    pub alpha_min: Vec<f64>,
    pub feasible: Vec<bool>,
    pub active: Vec<bool>,
    pub alpha_dt_exceeds: Vec<bool>,
    pub violation: Vec<bool>,
    pub collision: Vec<bool>,
}

impl Trace {
    pub fn len(&self) -> usize {
        self.time.len()
    }
    pub fn is_empty(&self) -> bool {
        self.time.is_empty()
    }

    fn push(&mut self, sim: &Simulator, rec: Option<&StepRecord>) {
        self.time.push(sim.steps_done() as f64 * sim.dt());
        self.ego_s.push(sim.ego().s);
        self.ego_v.push(sim.ego().v);
        self.others_s.extend(sim.others().iter().map(|m| m.s));
        self.others_v.extend(sim.others().iter().map(|m| m.v));
        self.distances.extend_from_slice(sim.distances());
        let md = sim
            .distances()
            .iter()
            .copied()
            .fold(f64::INFINITY, f64::min);
        let f = rec.map(|r| r.filter);
        let nan = f64::NAN;
        self.u_nominal.push(rec.map_or(nan, |r| r.u_nominal));
        self.u.push(f.map_or(nan, |f| f.u));
        self.alpha.push(f.map_or(nan, |f| f.alpha));
        self.alpha_min.push(f.map_or(nan, |f| f.alpha_min));
        self.feasible.push(!matches!(f, Some(s) if !s.feasible));
        self.active.push(f.is_some_and(|f| f.active));
        self.alpha_dt_exceeds
            .push(f.is_some_and(|f| f.alpha_dt_exceeds));
        self.violation.push(md < sim.scenario().filter.r_safe);
        self.collision.push(md < sim.scenario().road.vehicle_length);
    }
}

/// What [`run_trace`] runs: a scenario's fixed start (or its randomized start for `seed`), the
/// filter `filter` (default: the scenario's), a constant ū (default: `ego.u_nominal`) and ᾱ
/// (default: `filter.alpha`).
#[derive(Debug, Clone)]
pub struct TraceConfig {
    pub scenario: Scenario,
    pub filter: Option<FilterConfig>,
    pub u_nominal: Option<f64>,
    pub alpha_nominal: Option<f64>,
    pub fallback: Fallback,
    /// Steps to run (default: `scenario.steps`).
    pub steps: Option<usize>,
    /// Stop when the ego passes `road.merge_end` or collides (else run all steps).
    pub stop_at_end: bool,
    /// Stop at a collision (default): what follows has vehicles passing through each other.
    pub stop_at_collision: bool,
    pub seed: u64,
}

impl TraceConfig {
    pub fn new(scenario: Scenario) -> Self {
        TraceConfig {
            scenario,
            filter: None,
            u_nominal: None,
            alpha_nominal: None,
            fallback: Fallback::LeastViolation,
            steps: None,
            stop_at_end: false,
            stop_at_collision: true,
            seed: 0,
        }
    }
}

pub fn run_trace(cfg: &TraceConfig) -> Result<Trace> {
    let filter = cfg.filter.unwrap_or(cfg.scenario.filter);
    let u_nom = cfg.u_nominal.unwrap_or(cfg.scenario.ego.u_nominal);
    crate::error::check_finite("u_nominal", u_nom)?;
    if let Some(a) = cfg.alpha_nominal {
        crate::error::check_finite("alpha_nominal", a)?;
        if a < 0.0 {
            return Err(Error::param("alpha_nominal", a, "alpha_nominal >= 0"));
        }
    }
    let mut runner = Runner::new(cfg.scenario.clone(), filter, cfg.fallback, cfg.seed)?;
    let mut tr = Trace {
        n_others: runner.sim.others().len(),
        ..Trace::default()
    };
    tr.push(&runner.sim, None);
    for _ in 0..cfg.steps.unwrap_or(cfg.scenario.steps) {
        let rec = runner.step(u_nom, cfg.alpha_nominal);
        tr.push(&runner.sim, Some(&rec));
        if (cfg.stop_at_end && runner.finished(&rec)) || (cfg.stop_at_collision && rec.collision) {
            break;
        }
    }
    Ok(tr)
}

/// Replays trial `i` of a validity study step by step.
pub fn validity_trace(cfg: &ValidityConfig, seed: u64, i: u64) -> Result<(TrialStats, Trace)> {
    cfg.validate()?;
    let mut runner = Runner::new(cfg.scenario.clone(), cfg.scenario.filter, cfg.fallback, 0)?;
    let mut tr = Trace::default();
    // Draw the start once to record row 0; `run_trial_in` draws the same start again.
    setup_trial(&mut runner, cfg, seed, i);
    tr.n_others = runner.sim.others().len();
    tr.push(&runner.sim, None);
    let stats = run_trial_in(&mut runner, cfg, seed, i, |sim, rec| {
        tr.push(sim, Some(rec))
    });
    Ok((stats, tr))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::RandomConfig;

    fn validity_scenario() -> Scenario {
        Scenario::named("validity").unwrap()
    }

    #[test]
    fn trial_seeds_are_distinct_and_deterministic() {
        let a: Vec<u64> = (0..1000).map(|i| trial_seed(7, i)).collect();
        let mut b = a.clone();
        b.sort_unstable();
        b.dedup();
        assert_eq!(b.len(), a.len());
        assert_eq!(trial_seed(7, 3), a[3]);
        assert_ne!(trial_seed(8, 2), trial_seed(7, 3));
    }

    #[test]
    fn study_is_independent_of_chunking_and_matches_single_trials() {
        let mut cfg = ValidityConfig::new(validity_scenario());
        cfg.chunk = 7;
        let a = run_validity(&cfg, 11, 40, &|_| true).unwrap();
        cfg.chunk = 40;
        let b = run_validity(&cfg, 11, 40, &|_| true).unwrap();
        assert_eq!(a, b);
        for i in [0, 13, 39] {
            assert_eq!(validity_trial(&cfg, 11, i).unwrap(), a[i as usize]);
        }
        let (st, tr) = validity_trace(&cfg, 11, 13).unwrap();
        assert_eq!(st, a[13]);
        assert_eq!(tr.len(), st.steps as usize + 1);
        let md = tr.distances.iter().copied().fold(f64::INFINITY, f64::min);
        assert_eq!(md, st.min_distance);
    }

    #[test]
    fn progress_is_reported_and_can_stop_the_study() {
        let cfg = ValidityConfig {
            chunk: 10,
            ..ValidityConfig::new(validity_scenario())
        };
        let done = std::sync::atomic::AtomicUsize::new(0);
        run_validity(&cfg, 0, 35, &|n| {
            done.fetch_add(n, std::sync::atomic::Ordering::Relaxed);
            true
        })
        .unwrap();
        assert_eq!(done.into_inner(), 35);
        assert!(matches!(
            run_validity(&cfg, 0, 100, &|_| false),
            Err(Error::State(_))
        ));
    }

    #[test]
    fn adaptive_filter_passes_a_short_validity_study() {
        let cfg = ValidityConfig::new(validity_scenario());
        let stats = run_validity(&cfg, 0, 300, &|_| true).unwrap();
        let s = summarize(&stats);
        assert_eq!(s.trials, 300);
        assert_eq!(s.collisions, 0, "{s:?}");
        assert_eq!(s.violation_trials, 0, "{s:?}");
        assert_eq!(s.unrecoverable_starts, 0);
        // ᾱ is drawn per trial within the range.
        assert!(stats.iter().all(|t| (0.1..1.0).contains(&t.alpha_nominal)));
        assert!(stats.iter().any(|t| t.alpha_nominal > 0.9));
        // Far above the range the claim fails, and only while the filter was feasible
        // (adaptive mode is infeasible only once some h <= 0).
        let wide = ValidityConfig {
            alpha_range: [5.0, 15.0],
            ..cfg.clone()
        };
        let s = summarize(&run_validity(&wide, 0, 300, &|_| true).unwrap());
        assert!(s.violation_trials > 0);
        assert_eq!(s.violations_after_infeasible, 0);
    }

    #[test]
    fn no_filter_collides_in_the_validity_scenario() {
        let mut scn = validity_scenario();
        scn.filter.mode = FilterMode::None;
        let s = summarize(&run_validity(&ValidityConfig::new(scn), 0, 300, &|_| true).unwrap());
        assert!(s.collisions > 0, "{s:?}");
        assert_eq!(
            s.collisions_after_infeasible + s.collisions_while_feasible,
            s.collisions
        );
    }

    #[test]
    fn summary_separates_events_before_and_after_infeasibility() {
        let t = TrialStats {
            first_infeasible: Some(5),
            collision_step: Some(9),
            first_violation: Some(3),
            first_alpha_dt: Some(1),
            ..TrialStats::default()
        };
        let s = summarize(&[t]);
        assert_eq!(s.collisions_after_infeasible, 1);
        assert_eq!(s.violations_while_feasible, 1);
        assert_eq!(s.violations_while_feasible_after_alpha_dt, 1);
    }

    #[test]
    fn config_errors_name_the_field() {
        let mut scn = validity_scenario();
        scn.random = None;
        let e = run_validity(&ValidityConfig::new(scn), 0, 1, &|_| true).unwrap_err();
        assert!(e.to_string().contains("scenario.random"), "{e}");
        let mut cfg = ValidityConfig::new(validity_scenario());
        cfg.alpha_range = [2.0, 1.0];
        assert!(run_validity(&cfg, 0, 1, &|_| true)
            .unwrap_err()
            .to_string()
            .contains("alpha_range"));
        let rc = RandomConfig::default();
        assert!(rc.n_merging[0] >= 1);
    }

    #[test]
    fn nominal_fallback_equals_library_filter_while_feasible() {
        let mut tc = TraceConfig::new(Scenario::named("fixed_vs_adaptive").unwrap());
        let mut f = tc.scenario.filter;
        f.mode = FilterMode::Fixed;
        tc.filter = Some(f);
        let lv = run_trace(&tc).unwrap();
        tc.fallback = Fallback::Nominal;
        let nom = run_trace(&tc).unwrap();
        let first_infeasible = lv.feasible.iter().position(|f| !f).unwrap();
        assert_eq!(
            lv.u[1..first_infeasible],
            nom.u[1..first_infeasible],
            "identical until the first infeasible step"
        );
    }

    #[test]
    fn fixed_alpha_with_one_vehicle_least_violation_matches_adaptive() {
        // With one vehicle, the set at α* is the single bound the least-violation action picks.
        let mut tc = TraceConfig::new(Scenario::named("fixed_vs_adaptive").unwrap());
        let mut f = tc.scenario.filter;
        f.mode = FilterMode::Fixed;
        tc.filter = Some(f);
        let fixed = run_trace(&tc).unwrap();
        f.mode = FilterMode::Adaptive;
        tc.filter = Some(f);
        let adaptive = run_trace(&tc).unwrap();
        assert!(fixed.feasible.iter().any(|f| !f));
        assert!(adaptive.feasible.iter().all(|f| *f));
        for (a, b) in fixed.u[1..].iter().zip(&adaptive.u[1..]) {
            assert!((a - b).abs() < 1e-6, "{a} vs {b}");
        }
    }
}
