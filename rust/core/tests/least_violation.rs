//! The least-violation action on hand-made infeasible cases: the minimax point, and flat maxima set aside.

mod common;

use common::*;
use safemerge_core::filter::cbf::pair_term;
use safemerge_core::filter::qp::{feasible_interval, least_violation};
use safemerge_core::{Agent, FilterInput, FilterMode, PairTerm, SafetyFilter, Vec2};

// ---------------------------------------------------------------------------------------------
// Least violation on a hand-made infeasible case.
// ---------------------------------------------------------------------------------------------

#[test]
fn least_violation_is_the_minimax_point() {
    // Ego at the origin at 20 m/s along +x, no noise.
    // Ahead-left at (8, 6) at (17.35, 0): Δx = (−8, −6), dist 10, h₁ = 36, A₁ = −0.2·(−8) = 1.6,
    //   Δv = (2.65, 0), T₁ = −2·(−8·2.65) = 42.4; at α = 1: b₁ = 36 − 42.4 = −6.4 ⇒ a ≤ −4.
    // Behind at (−20, 0) at 28.6: Δx = (20, 0), dist 20, h₂ = 336, A₂ = −4, Δv = (−8.6, 0),
    //   T₂ = −2·20·(−8.6) = 344; b₂ = 336 − 344 = −8 ⇒ a ≥ 2.  Empty.
    // Normalized violations (w = 2·0.1·dist: w₁ = 2, w₂ = 4):
    //   g₁(a) = (1.6a + 6.4)/2 = 0.8a + 3.2,  g₂(a) = (−4a + 8)/4 = −a + 2.
    //   Equal at 1.8a = −1.2: a = −2/3 (value 2.6667), not the interval midpoint (2 − 4)/2 = −1.
    let e = agent(0.0, 0.0, 20.0, 0.0);
    let others = [agent(8.0, 6.0, 17.35, 0.0), agent(-20.0, 0.0, 28.6, 0.0)];
    let terms: Vec<PairTerm> = others
        .iter()
        .map(|m| pair_term(&e, &Vec2::x(), m, DT, R, 2.0 * z99()))
        .collect();
    close(terms[0].a, 1.6, 1e-12, "A₁");
    close(terms[0].t, 42.4, 1e-12, "T₁");
    close(terms[1].a, -4.0, 1e-12, "A₂");
    close(terms[1].t, 344.0, 1e-12, "T₂");
    assert!(!feasible_interval(&terms, 1.0, LO, HI).is_nonempty());
    for u_nom in [-1e9, -5.0, 0.0, 2.5, 1e9] {
        // least_violation keeps every point within 1e-9·(1 + max violation) of the minimum and
        // then takes the one nearest ū: an error of ~(1e-9·3.7)/slope ≈ 4e-9 is by design.
        close(
            least_violation(&terms, 1.0, DT, LO, HI, u_nom),
            -2.0 / 3.0,
            1e-8,
            "minimax point",
        );
    }
    // On [0.5, 3] the crossing is outside; max(g₁, g₂) = g₁ is rising there: the left end.
    // (Same 1e-9·(1 + g)/slope allowance as above: g(0.5) = 3.6, slope 0.8: 5.75e-9.)
    close(
        least_violation(&terms, 1.0, DT, 0.5, HI, 1.0),
        0.5,
        1e-8,
        "left end",
    );
    // On [−5, −1] it is g₂ that dominates (falling): the right end.
    close(
        least_violation(&terms, 1.0, DT, LO, -1.0, -3.0),
        -1.0,
        1e-8,
        "right end",
    );
    // Through the filter at α = 1 (fixed): infeasible, least violation applied.
    let mut f = filter_with(FilterMode::Fixed, 1.0);
    let s = f.filter(&FilterInput {
        ego: &e,
        dir: Vec2::x(),
        others: &others,
        u_nominal: 1.0,
        alpha_nominal: None,
        routes: None,
        others_bounds: None,
        others_id: safemerge_core::Ids::Unknown,
    });
    assert!(!s.feasible);
    close(s.u, -2.0 / 3.0, 1e-8, "filter least violation");
    // No terms: ū clipped.
    assert_eq!(least_violation(&[], 1.0, DT, LO, HI, 7.0), HI);
}

#[test]
fn least_violation_sets_a_flat_maximum_aside_and_minimizes_the_rest() {
    // An abreast vehicle adds a constant violation c that dominates the two sloped lines
    // over the whole interval: no action changes it, so it is set aside and the minimax of the
    // other two decides (lexicographic minimax), whatever ū is.
    // Abreast at (0, 10) closing laterally at 5 m/s: Δx = (0, −10), Δv = (0, 5) ⇒ A = 0,
    //   T = −2·(−10·5) = 100, h = 36, w = 2; at α = 1: b = −64, g₀ = 64/2 = 32 everywhere.
    // With the two vehicles above, max(g₁, g₂) ≤ 32 ⟺ 0.8a + 3.2 ≤ 32 and −a + 2 ≤ 32
    //   ⟺ a ∈ [−30, 36]: all of [−5, 3]. The second stage is the minimax of g₁, g₂: −2/3.
    let e = agent(0.0, 0.0, 20.0, 0.0);
    let others = [
        agent(8.0, 6.0, 17.35, 0.0),
        agent(-20.0, 0.0, 28.6, 0.0),
        agent(0.0, 10.0, 20.0, -5.0),
    ];
    let terms: Vec<PairTerm> = others
        .iter()
        .map(|m| pair_term(&e, &Vec2::x(), m, DT, R, 2.0 * z99()))
        .collect();
    assert_eq!(terms[2].a, 0.0);
    close(terms[2].t, 100.0, 1e-12, "T₀");
    for u_nom in [1.5, -7.0, 9.0] {
        close(
            least_violation(&terms, 1.0, DT, LO, HI, u_nom),
            -2.0 / 3.0,
            1e-8,
            "second stage",
        );
    }
    // Only the flat line: every action is as good, ū clipped wins.
    for (u_nom, want) in [(1.5, 1.5), (-7.0, LO), (9.0, HI)] {
        close(
            least_violation(&terms[2..], 1.0, DT, LO, HI, u_nom),
            want,
            1e-12,
            "flat only",
        );
    }
}

#[test]
fn a_vehicle_alongside_inside_r_safe_does_not_hide_the_vehicle_ahead() {
    // Ego at the origin at 20 m/s; one vehicle beside it at (0, −5) at the same speed (h = −39,
    // A = 0: infeasible for every α, and no action changes its violation); one ahead at (15, 0)
    // at 14 m/s. Alone, the vehicle ahead makes the filter brake hard; alongside the other, the
    // least-violation action must still brake, not apply ū = 3 into the vehicle ahead.
    let e = agent(0.0, 0.0, 20.0, 0.0);
    let ahead = agent(15.0, 0.0, 14.0, 0.0);
    let beside = agent(0.0, -5.0, 20.0, 0.0);
    let mut f = filter_with(FilterMode::Adaptive, 1.0);
    let run = |f: &mut SafetyFilter, others: &[Agent]| {
        f.filter(&FilterInput {
            ego: &e,
            dir: Vec2::x(),
            others,
            u_nominal: 3.0,
            alpha_nominal: None,
            routes: None,
            others_bounds: None,
            others_id: safemerge_core::Ids::Unknown,
        })
    };
    let alone = run(&mut f, &[ahead]);
    assert!(alone.feasible);
    close(alone.u, LO, 1e-9, "ahead alone: brake");
    let both = run(&mut f, &[ahead, beside]);
    assert!(!both.feasible && both.alpha_min.is_infinite());
    close(both.u, LO, 1e-9, "ahead and beside: still brake");
}
