//! `cost_nominal`: the cost of ū itself before the filter, against hand-derived states, and its
//! agreement with the filter's own decision in the one-step CBF modes.

mod common;

use common::*;
use proptest::prelude::*;
use safemerge_core::{FilterMode, Vec2};

// Ego at the origin at 20 m/s along +x, the other 20 m ahead at 15 m/s, no noise, α = 0.6:
//   Δx = (−20, 0), Δv = 5: T = −2·Δxᵀ·Δv = 200, h = 400 − 64 = 336, A = −2·Δt·Δx_x = 4,
//   so A·a ≤ α·h − T reads 4a ≤ 201.6 − 200 = 1.6: a ≤ 0.4.
const ALPHA: f64 = 0.6;

fn closing() -> (safemerge_core::Agent, safemerge_core::Agent) {
    (agent(0.0, 0.0, 20.0, 0.0), agent(20.0, 0.0, 15.0, 0.0))
}

#[test]
fn full_throttle_into_a_slower_leader_costs_one_and_coasting_costs_zero() {
    let (e, m) = closing();
    let mut f = filter_with(FilterMode::Fixed, ALPHA);
    // ū = 3 breaks a ≤ 0.4: cost 1, and the filter brings it down to 0.4.
    let s = f.filter(&input(&e, Vec2::x(), &[m], 3.0));
    assert_eq!(s.cost_nominal, 1.0);
    close(s.u, 0.4, 1e-9, "u at the constraint");
    // ū = 0 keeps it, and after the step the distance is 20 + 1.5 − 2.0 = 19.5 m > R_safe.
    let s = f.filter(&input(&e, Vec2::x(), &[m], 0.0));
    assert_eq!(s.cost_nominal, 0.0);
    assert!(!s.active);
    // Just either side of the bound a = 0.4.
    assert_eq!(
        f.filter(&input(&e, Vec2::x(), &[m], 0.39)).cost_nominal,
        0.0
    );
    assert_eq!(
        f.filter(&input(&e, Vec2::x(), &[m], 0.41)).cost_nominal,
        1.0
    );
}

#[test]
fn the_cost_does_not_depend_on_what_the_filter_applies() {
    // Mode none applies ū = 3 unchanged; its cost before the filter is the same 1.
    let (e, m) = closing();
    let mut f = filter_with(FilterMode::None, ALPHA);
    let s = f.filter(&input(&e, Vec2::x(), &[m], 3.0));
    assert_eq!((s.u, s.cost_nominal), (3.0, 1.0));
}

#[test]
fn a_step_into_r_safe_costs_one_even_where_the_constraint_holds() {
    // The other 8.5 m ahead at 10 m/s, α = 100 (α·Δt = 10 > 1): h = 72.25 − 64 = 8.25,
    // T = −2·(−8.5)·10 = 170, A = 1.7: a ≤ (825 − 170)/1.7 ≈ 385, which ū = 0 keeps. After the
    // step the ego is at 2.0 m and the other at 9.5 m: 7.5 m < R_safe, so the cost is 1.
    let e = agent(0.0, 0.0, 20.0, 0.0);
    let m = agent(8.5, 0.0, 10.0, 0.0);
    let mut f = filter_with(FilterMode::Fixed, 100.0);
    let s = f.filter(&input(&e, Vec2::x(), &[m], 0.0));
    assert!(!s.active, "the constraint holds at α = 100");
    assert_eq!(s.cost_nominal, 1.0);
    // 30 m ahead at the same speed: neither rule is broken.
    let far = agent(30.0, 0.0, 20.0, 0.0);
    assert_eq!(
        f.filter(&input(&e, Vec2::x(), &[far], 0.0)).cost_nominal,
        0.0
    );
}

#[test]
fn within_r_safe_already_every_action_costs_one() {
    // 6 m away (h < 0), moving apart: no action keeps the ego outside R_safe now.
    let e = agent(0.0, 0.0, 10.0, 0.0);
    let m = agent(-6.0, 0.0, 5.0, 0.0);
    let mut f = filter_with(FilterMode::Adaptive, 1.0);
    for u in [LO, 0.0, HI] {
        assert_eq!(f.filter(&input(&e, Vec2::x(), &[m], u)).cost_nominal, 1.0);
    }
}

#[test]
fn the_planar_filter_costs_the_same_states_alike() {
    let (e, m) = closing();
    let mut f = filter_with(FilterMode::Fixed, ALPHA);
    let s = f
        .filter_planar(&e, &[m], Vec2::new(3.0, 0.0), None)
        .unwrap();
    assert_eq!(s.cost_nominal, 1.0);
    // Sideways acceleration does not change Δxᵀa here (Δx is along x).
    let s = f
        .filter_planar(&e, &[m], Vec2::new(0.0, 2.0), None)
        .unwrap();
    assert_eq!(s.cost_nominal, 0.0);
}

proptest! {
    /// In the one-step CBF modes the filter changes ū only where ū breaks its condition: an
    /// active step always costs 1 before the filter (a cost of 0 with the filter active would
    /// mean the two disagree on the constraint set).
    #[test]
    fn an_active_one_step_filter_always_means_cost_one(
        mode in prop::sample::select(vec![FilterMode::Fixed, FilterMode::Adaptive]),
        alpha in 0.05f64..5.0,
        u in LO..HI,
        others in prop::collection::vec((-60.0f64..60.0, -4.0f64..4.0, 0.0f64..30.0), 1..4),
    ) {
        let e = agent(0.0, 0.0, 20.0, 0.0);
        let others: Vec<_> = others.iter().map(|&(x, y, v)| agent(x, y, v, 0.0)).collect();
        let mut f = filter_with(mode, alpha);
        let s = f.filter(&input(&e, Vec2::x(), &others, u));
        prop_assert!(s.cost_nominal == 0.0 || s.cost_nominal == 1.0);
        if s.active && s.feasible {
            prop_assert_eq!(s.cost_nominal, 1.0, "active (u {} from ū {}) at cost 0", s.u, u);
        }
        if s.cost_nominal == 0.0 {
            prop_assert!(!s.active, "cost 0 but the filter moved ū {} to {}", u, s.u);
        }
    }
}
