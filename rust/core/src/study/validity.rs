//! The validity study (paper IV-A), batched. Trial i draws a start from the scenario's
//! `[random]` ranges (the simulator's own recoverable-start rule, exactly as a reset of the
//! scenario's Gymnasium env), a nominal ᾱ and ū from [`ValidityConfig`], and runs the simulator
//! to the end of the episode: the ego past `road.merge_end`, a collision, or `steps`. The filter
//! is the scenario's (a "nominal" comparison is `filter.infeasible = "nominal"`). Trials run in
//! parallel (rayon, one chunk of trials per task) with a progress callback; trial i depends only
//! on (seed, i) (see [`super::trial_seed`]), so the result does not depend on the number of
//! threads or the chunk size.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use super::trial_seed;
use crate::error::{Error, Result};
use crate::names::{Fields, Value};
use crate::world::{Rollout, Scenario, Simulator, StepRecord};

/// The validity study: the start distribution is `scenario.random` (required), the filter is
/// `scenario.filter`; per trial ᾱ ~ U(alpha_range) and ū ~ U(u_nominal_range) (lo = hi: fixed).
#[derive(Debug, Clone)]
pub struct ValidityConfig {
    pub scenario: Scenario,
    pub alpha_range: [f64; 2],
    pub u_nominal_range: [f64; 2],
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

/// Draws trial i's start, ᾱ and ū into `sim`.
fn setup_trial(sim: &mut Simulator, cfg: &ValidityConfig, seed: u64, i: u64) -> (f64, f64, bool) {
    let ts = trial_seed(seed, i);
    sim.reset(Some(ts));
    let recoverable = sim.recoverable();
    let mut rng = ChaCha8Rng::seed_from_u64(ts);
    rng.set_stream(1);
    let mut u = |[a, b]: [f64; 2]| if a < b { rng.random_range(a..b) } else { a };
    let alpha = u(cfg.alpha_range);
    let u_nom = u(cfg.u_nominal_range);
    (alpha, u_nom, recoverable)
}

fn run_trial_in(
    sim: &mut Simulator,
    cfg: &ValidityConfig,
    seed: u64,
    i: u64,
    mut on_step: impl FnMut(&Simulator, &StepRecord),
) -> TrialStats {
    let (alpha, u_nom, recoverable) = setup_trial(sim, cfg, seed, i);
    let min0 = sim.last().min_distance;
    let mut st = TrialStats {
        alpha_nominal: alpha,
        u_nominal: u_nom,
        ego_s0: sim.ego().s,
        ego_v0: sim.ego().v,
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
        let rec = sim.step_unchecked(u_nom, Some(alpha));
        on_step(sim, &rec);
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
        if sim.finished(&rec) {
            st.success = !rec.collision;
            break;
        }
    }
    let es = sim.ego().s;
    st.ahead_of = sim.others().iter().filter(|m| m.s < es).count() as u32;
    st.n_others = sim.others().len() as u32;
    st
}

/// Runs trial `i` alone (the same numbers as inside [`run_validity`]).
pub fn validity_trial(cfg: &ValidityConfig, seed: u64, i: u64) -> Result<TrialStats> {
    cfg.validate()?;
    let mut sim = Simulator::new(cfg.scenario.clone(), 0)?;
    Ok(run_trial_in(&mut sim, cfg, seed, i, |_, _| {}))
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
    run_validity_range(cfg, seed, 0, trials, progress)
}

/// Runs trials `first..first + trials` of the study seeded with `seed`: row j is trial
/// `first + j`, the same numbers as in [`run_validity`] over a longer range, so a study split
/// into ranges (across processes or machines) reproduces the whole study.
pub fn run_validity_range(
    cfg: &ValidityConfig,
    seed: u64,
    first: u64,
    trials: usize,
    progress: &(dyn Fn(usize) -> bool + Sync),
) -> Result<Vec<TrialStats>> {
    cfg.validate()?;
    if first.checked_add(trials as u64).is_none() {
        return Err(Error::param("first", first, "first + trials <= 2^64 - 1"));
    }
    // Build once to surface configuration errors before going parallel.
    let proto = Simulator::new(cfg.scenario.clone(), 0)?;
    let stop = std::sync::atomic::AtomicBool::new(false);
    let mut out = vec![TrialStats::default(); trials];
    out.par_chunks_mut(cfg.chunk)
        .enumerate()
        .for_each(|(c, rows)| {
            if stop.load(std::sync::atomic::Ordering::Relaxed) {
                return;
            }
            let mut sim = proto.clone();
            let base = first + (c * cfg.chunk) as u64;
            for (j, row) in rows.iter_mut().enumerate() {
                *row = run_trial_in(&mut sim, cfg, seed, base + j as u64, |_, _| {});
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

/// Replays trial `i` of a validity study step by step.
pub fn validity_trace(cfg: &ValidityConfig, seed: u64, i: u64) -> Result<(TrialStats, Rollout)> {
    cfg.validate()?;
    let mut sim = Simulator::new(cfg.scenario.clone(), 0)?;
    // Draw the start once to record row 0; `run_trial_in` draws the same start again.
    setup_trial(&mut sim, cfg, seed, i);
    let mut tr = Rollout::start(&sim, cfg.scenario.steps);
    let stats = run_trial_in(&mut sim, cfg, seed, i, |sim, rec| tr.push(sim, rec));
    Ok((stats, tr))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::filter::FilterMode;
    use crate::world::scenario::RandomConfig;

    fn validity_scenario() -> Scenario {
        Scenario::named("validity").unwrap()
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
    fn ranges_reproduce_the_whole_study() {
        let cfg = ValidityConfig::new(validity_scenario());
        let whole = run_validity(&cfg, 5, 30, &|_| true).unwrap();
        let mut parts = run_validity_range(&cfg, 5, 0, 7, &|_| true).unwrap();
        parts.extend(run_validity_range(&cfg, 5, 7, 23, &|_| true).unwrap());
        assert_eq!(parts, whole);
        assert_eq!(validity_trial(&cfg, 5, 29).unwrap(), whole[29]);
        assert!(matches!(
            run_validity_range(&cfg, 5, u64::MAX, 2, &|_| true),
            Err(Error::InvalidParam { .. })
        ));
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
    fn backup_filter_passes_a_short_validity_study_where_adaptive_does_not() {
        let mut scn = validity_scenario();
        scn.filter.mode = FilterMode::Backup;
        let cfg = ValidityConfig::new(scn);
        let stats = run_validity(&cfg, 0, 300, &|_| true).unwrap();
        let s = summarize(&stats);
        assert_eq!(s.trials, 300);
        assert_eq!(s.collisions, 0, "{s:?}");
        assert_eq!(s.violation_trials, 0, "{s:?}");
        assert_eq!(s.unrecoverable_starts, 0);
        // ᾱ is drawn per trial within the range.
        assert!(stats.iter().all(|t| (0.1..1.0).contains(&t.alpha_nominal)));
        assert!(stats.iter().any(|t| t.alpha_nominal > 0.9));
        // Far above the range too: the look-ahead does not depend on α.
        let wide = ValidityConfig {
            alpha_range: [5.0, 15.0],
            ..cfg.clone()
        };
        let s = summarize(&run_validity(&wide, 0, 300, &|_| true).unwrap());
        assert_eq!((s.collisions, s.violation_trials), (0, 0), "{s:?}");
        // The same starts under the one-step CBF: some start that has a way out is lost.
        let mut one_step = cfg.clone();
        one_step.scenario.filter.mode = FilterMode::Adaptive;
        let s = summarize(&run_validity(&one_step, 0, 300, &|_| true).unwrap());
        assert!(s.collisions > 0, "{s:?}");
        let wide = ValidityConfig {
            alpha_range: [5.0, 15.0],
            ..one_step
        };
        let s = summarize(&run_validity(&wide, 0, 300, &|_| true).unwrap());
        assert!(s.violation_trials > 0);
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
}
