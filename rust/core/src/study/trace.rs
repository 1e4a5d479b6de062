//! Recorded runs: a scenario's start (its fixed one, or its randomized one for `seed`) under its
//! filter with a constant ū and ᾱ, recorded step by step: the simulator's own rollout.

use crate::error::{check_finite, Result};
use crate::filter::check_alpha_nominal;
use crate::world::{Rollout, RolloutConfig, Scenario, Simulator};

/// What [`run_trace`] runs: the scenario (its `filter` is the filter), a constant ū (default:
/// `ego.u_nominal`) and ᾱ (default: `filter.alpha`).
#[derive(Debug, Clone)]
pub struct TraceConfig {
    pub scenario: Scenario,
    pub u_nominal: Option<f64>,
    pub alpha_nominal: Option<f64>,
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
            u_nominal: None,
            alpha_nominal: None,
            steps: None,
            stop_at_end: false,
            stop_at_collision: true,
            seed: 0,
        }
    }
}

/// Runs a [`TraceConfig`]: a simulator seeded `cfg.seed`, rolled out with the constant ū.
pub fn run_trace(cfg: &TraceConfig) -> Result<Rollout> {
    let u_nom = cfg.u_nominal.unwrap_or(cfg.scenario.ego.u_nominal);
    check_finite("u_nominal", u_nom)?;
    check_alpha_nominal(cfg.alpha_nominal)?;
    let mut sim = Simulator::new(cfg.scenario.clone(), cfg.seed)?;
    sim.rollout(
        |_| Ok::<_, crate::Error>(u_nom),
        &RolloutConfig {
            steps: cfg.steps.unwrap_or(cfg.scenario.steps),
            alpha_nominal: cfg.alpha_nominal,
            stop_at_end: cfg.stop_at_end,
            stop_at_collision: cfg.stop_at_collision,
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::filter::{FilterMode, InfeasibleMode};

    fn run(mode: FilterMode, infeasible: InfeasibleMode) -> Rollout {
        let mut tc = TraceConfig::new(Scenario::named("fixed_vs_adaptive").unwrap());
        tc.scenario.filter.mode = mode;
        tc.scenario.filter.infeasible = infeasible;
        run_trace(&tc).unwrap()
    }

    fn u(tr: &Rollout) -> Vec<f64> {
        tr.filter().map(|f| f.u).collect()
    }

    #[test]
    fn nominal_infeasible_action_equals_least_violation_while_feasible() {
        let lv = run(FilterMode::Fixed, InfeasibleMode::LeastViolation);
        let nom = run(FilterMode::Fixed, InfeasibleMode::Nominal);
        let k = lv.filter().position(|f| !f.feasible).unwrap();
        assert_eq!(
            u(&lv)[1..k],
            u(&nom)[1..k],
            "identical until the first infeasible step"
        );
        // There, the nominal filter hands ū through (clipped), and is not `active`.
        let (rec, u_nom) = (&nom.records[k], nom.records[k].u_nominal);
        assert!(!rec.filter.feasible && !rec.filter.active);
        assert_eq!(rec.filter.u, u_nom.clamp(-5.0, 3.0));
        assert_ne!(lv.records[k].filter.u, rec.filter.u);
    }

    #[test]
    fn fixed_alpha_with_one_vehicle_least_violation_matches_adaptive() {
        // With one vehicle, the set at α* is the single bound the least-violation action picks.
        let fixed = run(FilterMode::Fixed, InfeasibleMode::LeastViolation);
        let adaptive = run(FilterMode::Adaptive, InfeasibleMode::LeastViolation);
        assert!(fixed.filter().any(|f| !f.feasible));
        assert!(adaptive.filter().all(|f| f.feasible));
        for (a, b) in u(&fixed)[1..].iter().zip(&u(&adaptive)[1..]) {
            assert!((a - b).abs() < 1e-6, "{a} vs {b}");
        }
    }

    #[test]
    fn a_trace_is_the_simulators_rollout() {
        let mut tc = TraceConfig::new(Scenario::named("alpha_behind").unwrap());
        tc.alpha_nominal = Some(2.0);
        tc.seed = 3;
        tc.stop_at_end = true;
        let tr = run_trace(&tc).unwrap();
        let mut sim = Simulator::new(tc.scenario.clone(), 3).unwrap();
        let cfg = RolloutConfig {
            alpha_nominal: Some(2.0),
            stop_at_end: true,
            stop_at_collision: true,
            ..RolloutConfig::steps(tc.scenario.steps)
        };
        let u = tc.scenario.ego.u_nominal;
        let again = sim.rollout(|_| Ok::<_, crate::Error>(u), &cfg).unwrap();
        assert_eq!(format!("{tr:?}"), format!("{again:?}"));
        assert!(tr
            .records
            .iter()
            .all(|r| r.filter.alpha.is_nan() || r.filter.alpha >= 2.0));
    }
}
