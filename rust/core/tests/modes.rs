//! The rules of the modes: paper mode (Algorithm 1), the speed-limit bounds, α·Δt.

mod common;

use common::*;
use safemerge_core::filter::cbf::pair_term;
use safemerge_core::filter::modes::{Adaptive, Paper};
use safemerge_core::{
    Agent, Context, FilterConfig, FilterInput, FilterMode, FilterStep, InfeasibleMode, Route, Rule,
    SafetyFilter, Vec2,
};

// ---------------------------------------------------------------------------------------------
// Paper mode (Algorithm 1), the speed-limit bounds, α·Δt.
// ---------------------------------------------------------------------------------------------

#[test]
fn paper_mode_applies_the_alpha_feasible_predicted_at_the_previous_step() {
    // Ego at the origin at 39.8 m/s along +x (v_max = 40: hi = 2); the other 20 m behind at
    // 41 m/s, accelerating at 0.5 m/s² (known); ᾱ = 0.126, ū = 2. Step 1 at α = ᾱ:
    //   Δv = −1.2 − 0.05 = −1.25, T = 50, h = 336, A = −4: a ≥ (50 − 0.126·336)/4 = 1.916, so
    //   u₁ = ū = 2 (α_feasible there, (−4·2 + 50)/336 = 0.125, is just below ᾱ).
    // The prediction (ego at v_max, so hi = 0; the gap closing) has α_feasible ≈ 0.132 > ᾱ.
    let e = agent(0.0, 0.0, 39.8, 0.0);
    let mut m = agent(-20.0, 0.0, 41.0, 0.0);
    m.acc = Vec2::new(0.5, 0.0);
    let mut f = filter_with(FilterMode::Paper, 0.126);
    fn inp<'a>(ego: &'a Agent, others: &'a [Agent], alpha_nominal: Option<f64>) -> FilterInput<'a> {
        FilterInput {
            ego,
            dir: Vec2::x(),
            others,
            u_nominal: 2.0,
            alpha_nominal,
            routes: None,
            others_bounds: None,
            others_id: safemerge_core::Ids::Unknown,
        }
    }
    // Step 1: no prediction yet, so α = ᾱ.
    let s1 = f.filter(&inp(&e, &[m], None));
    assert_eq!(s1.alpha, 0.126);
    assert!(s1.feasible && !s1.active);
    close(s1.u, 2.0, 1e-12, "u₁");
    // Forward kinematics with the applied u₁ (ego) and the known acceleration (other), no noise:
    let v_e = 39.8 + s1.u * DT;
    let e_pred = agent(v_e * DT, 0.0, v_e, 0.0);
    let mut m_pred = agent(-20.0 + 41.05 * DT, 0.0, 41.05, 0.0);
    m_pred.acc = m.acc;
    let term = pair_term(&e_pred, &Vec2::x(), &m_pred, DT, R, 2.0 * z99());
    // The effective upper bound at the predicted speed: (40 − v_e)/Δt = 0 < U_max.
    let hi_pred = ((40.0 - v_e) / DT).max(LO);
    close(hi_pred, 0.0, 1e-9, "hi at the predicted speed");
    let (fea, act) = term.boundary_alphas(LO, hi_pred);
    let (fea_raw, _) = term.boundary_alphas(LO, HI);
    close(fea, 43.769 / 331.811_025, 1e-3, "α_feasible by hand");
    assert!(fea > 0.126 && (fea - fea_raw).abs() > 0.01 && (fea - act).abs() > 0.01);
    // Step 2 (any state; the α comes from the prediction) with a smaller ᾱ of its own.
    let s2 = f.filter(&inp(&e, &[m], Some(0.01)));
    close(s2.alpha, fea, 1e-12, "α at step 2 = predicted α_feasible");
    // A larger ᾱ at step 3 wins over the prediction; reset() forgets the prediction.
    assert_eq!(f.filter(&inp(&e, &[m], Some(50.0))).alpha, 50.0);
    f.reset();
    assert_eq!(f.filter(&inp(&e, &[m], Some(0.01))).alpha, 0.01);
}

#[test]
fn speed_limits_bound_the_acceleration_over_the_step() {
    // v + a·Δt ∈ [0, 40] with Δt = 0.1: hi = (40 − v)/0.1, lo = (0 − v)/0.1, inside [−5, 3].
    let f = filter_with(FilterMode::Adaptive, 1.0);
    let cases = [
        (20.0, (LO, HI)),
        (39.8, (LO, 2.0)),
        (0.2, (-2.0, HI)),
        (40.0, (LO, 0.0)),
        (0.0, (0.0, HI)),
        // Outside the limits: the bound that brings the speed back fastest, never empty.
        (45.0, (LO, LO)),
        (-1.0, (HI, HI)),
    ];
    for (v, (lo, hi)) in cases {
        let (l, h) = f.effective_bounds(v);
        close(l, lo, 1e-12, &format!("lo at v = {v}"));
        close(h, hi, 1e-12, &format!("hi at v = {v}"));
    }
    // Through the filter: a large ū at 39.8 m/s is clipped to 2, not 3.
    let mut f = filter_with(FilterMode::Adaptive, 1.0);
    let s = f.filter(&FilterInput {
        ego: &agent(0.0, 0.0, 39.8, 0.0),
        dir: Vec2::x(),
        others: &[],
        u_nominal: 10.0,
        alpha_nominal: None,
        routes: None,
        others_bounds: None,
        others_id: safemerge_core::Ids::Unknown,
    });
    close(s.u, 2.0, 1e-12, "clipped at the speed limit");
    assert!(!s.active, "clipping to the bounds is not an intervention");
}

#[test]
fn alpha_dt_exceeds_flags_alpha_above_one_over_dt() {
    let mut f = filter_with(FilterMode::Fixed, 1.0);
    for (alpha, exceeds) in [(9.99, false), (10.0, false), (10.01, true)] {
        let s = f.filter(&FilterInput {
            ego: &agent(0.0, 0.0, 20.0, 0.0),
            dir: Vec2::x(),
            others: &[],
            u_nominal: 0.0,
            alpha_nominal: Some(alpha),
            routes: None,
            others_bounds: None,
            others_id: safemerge_core::Ids::Unknown,
        });
        assert_eq!(s.alpha_dt_exceeds, exceeds, "α = {alpha}");
    }
}

// The seam: rules written against the context, composed, stateful; the infeasible setting.

/// No action satisfies both (one vehicle ahead, one behind) at a fixed α = 1 (the bench's case).
fn squeeze() -> (Agent, [Agent; 3]) {
    (
        agent(0.0, 0.0, 20.0, 0.0),
        [
            agent(8.0, 6.0, 17.35, 0.0),
            agent(-20.0, 0.0, 28.6, 0.0),
            agent(60.0, -3.0, 20.0, 0.0),
        ],
    )
}

#[test]
fn the_nominal_infeasible_action_hands_u_nominal_through() {
    let (e, others) = squeeze();
    let inp = input(&e, Vec2::x(), &others, 2.5);
    let run = |infeasible| {
        let mut f = SafetyFilter::new(FilterConfig {
            mode: FilterMode::Fixed,
            infeasible,
            ..Default::default()
        })
        .unwrap();
        f.filter(&inp)
    };
    let lv = run(InfeasibleMode::LeastViolation);
    let nominal = run(InfeasibleMode::Nominal);
    assert!(!lv.feasible && !nominal.feasible);
    assert!(lv.active && lv.u != 2.5, "{lv:?}");
    // A CBF-QP that fails: ū (within the bounds here) applied, the filter not active.
    assert_eq!((nominal.u, nominal.active), (2.5, false));
    assert_eq!((nominal.alpha, nominal.alpha_min), (lv.alpha, lv.alpha_min));
    // Where the set is non-empty the setting changes nothing.
    let far = [agent(-80.0, 0.0, 20.0, 0.0)];
    let inp = input(&e, Vec2::x(), &far, 2.5);
    for infeasible in InfeasibleMode::ALL {
        let mut f = SafetyFilter::new(FilterConfig {
            mode: FilterMode::Fixed,
            infeasible: *infeasible,
            ..Default::default()
        })
        .unwrap();
        let s = f.filter(&inp);
        assert!(s.feasible && s.u == 2.5 && !s.active, "{s:?}");
    }
}

/// A composite rule, as `backup` is: the adaptive action as its first stage, then its own
/// decision (here: at most 1 m/s²), with state.
#[derive(Debug, Clone, Default)]
struct Capped {
    calls: usize,
    routes: Vec<Route>,
}

impl Rule for Capped {
    fn decide(&mut self, ctx: &Context<'_>) -> FilterStep {
        self.calls += 1;
        self.routes = (0..ctx.input.others.len())
            .map(|i| ctx.other_route(i))
            .chain([ctx.ego_route()])
            .collect();
        let first = Adaptive.decide(ctx);
        let u = first.u.min(1.0);
        ctx.step(u, first.alpha, first.feasible)
    }
}

#[test]
fn a_rule_runs_another_rule_on_the_same_context() {
    let e = agent(0.0, 0.0, 20.0, 0.0);
    let others = [agent(-30.0, 0.0, 24.0, 0.0), agent(40.0, -6.0, 0.0, 0.0)];
    let inp = input(&e, Vec2::x(), &others, 2.5);
    let mut adaptive = filter_with(FilterMode::Adaptive, 1.0);
    let first = adaptive.filter(&inp);
    let mut flt = filter_with(FilterMode::Fixed, 1.0);
    let mut rule = Capped::default();
    let s = flt.filter_with(&mut rule, &inp);
    assert_eq!(rule.calls, 1);
    assert_eq!((s.alpha, s.alpha_min), (first.alpha, first.alpha_min));
    assert_eq!(s.u, first.u.min(1.0));
    assert!(s.active, "capped below ū: {s:?}");
    // Without a simulator the routes are straight lines: along the velocity, or along the
    // ego's direction for a vehicle at rest.
    assert_eq!(rule.routes[0], Route::straight(others[0].pos, Vec2::x()));
    assert_eq!(rule.routes[1], Route::straight(others[1].pos, Vec2::x()));
    assert_eq!(rule.routes[2], Route::straight(e.pos, Vec2::x()));
    rule.reset();
    assert_eq!(rule.calls, 0);
}

#[test]
fn reset_forgets_the_rule_state() {
    // Paper mode carries its prediction into the next call; after reset it is a fresh filter.
    let e = agent(0.0, 0.0, 39.8, 0.0);
    let mut m = agent(-20.0, 0.0, 41.0, 0.0);
    m.acc = Vec2::new(0.5, 0.0);
    let others = [m];
    let inp = FilterInput {
        alpha_nominal: Some(0.126),
        ..input(&e, Vec2::x(), &others, 2.0)
    };
    let mut f = filter_with(FilterMode::Paper, 1.0);
    let first = f.filter(&inp);
    let second = f.filter(&inp);
    assert_ne!(first.alpha, second.alpha, "the prediction was applied");
    f.reset();
    assert_eq!(f.filter(&inp), first);
    // The same with the rule run by hand.
    let mut rule = Paper::default();
    let mut g = filter_with(FilterMode::Fixed, 1.0);
    assert_eq!(g.filter_with(&mut rule, &inp), first);
    assert_eq!(g.filter_with(&mut rule, &inp), second);
}
