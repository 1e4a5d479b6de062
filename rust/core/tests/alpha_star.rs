//! The exact α* over all vehicles together: on random multi-vehicle states (proptest, against an independent bisection), where the paper's per-vehicle rule fails, and at the edges (a huge chance term, no α at all).

mod common;

use common::*;
use proptest::prelude::*;
use safemerge_core::filter::cbf::pair_term;
use safemerge_core::filter::qp::{alpha_min, feasible_interval, least_violation};
use safemerge_core::{Agent, FilterInput, FilterMode, Mat2, PairTerm, Vec2};

// ---------------------------------------------------------------------------------------------
// α* on random multi-vehicle states (proptest), with an independent bisection.
// ---------------------------------------------------------------------------------------------

#[derive(Debug, Clone)]
struct OtherSpec {
    r: f64,
    theta: f64,
    abreast: bool,
    above: bool,
    vel: (f64, f64),
    mean: (f64, f64),
    chol: (f64, f64, f64),
    acc: (f64, f64),
}

prop_compose! {
    fn arb_other()(
        r in 8.5f64..80.0, theta in 0.0f64..std::f64::consts::TAU,
        abreast in prop::bool::weighted(0.15), above in any::<bool>(),
        vx in -35.0f64..35.0, vy in -5.0f64..5.0,
        mx in -1.0f64..1.0, my in -1.0f64..1.0,
        l11 in 0.0f64..1.5, l21 in -1.0f64..1.0, l22 in 0.0f64..1.5,
        ax in -3.0f64..3.0, ay in -1.0f64..1.0,
    ) -> OtherSpec {
        OtherSpec { r, theta, abreast, above, vel: (vx, vy), mean: (mx, my), chol: (l11, l21, l22), acc: (ax, ay) }
    }
}

#[derive(Debug, Clone)]
struct StateSpec {
    ego_pos: (f64, f64),
    ego_vel: (f64, f64),
    axis_dir: bool,
    phi: f64,
    lo: f64,
    width: f64,
    kz: f64,
    others: Vec<OtherSpec>,
}

prop_compose! {
    fn arb_state()(
        px in -100.0f64..100.0, py in -10.0f64..10.0,
        vx in 0.0f64..35.0, vy in -3.0f64..3.0,
        axis_dir in prop::bool::weighted(0.3), phi in -0.5f64..0.5,
        lo in -10.0f64..0.0, width in 0.0f64..15.0,
        k in prop::sample::select(vec![0.0, 1.0, 2.0]),
        others in prop::collection::vec(arb_other(), 1..=6),
    ) -> StateSpec {
        StateSpec { ego_pos: (px, py), ego_vel: (vx, vy), axis_dir, phi, lo, width, kz: k * 2.326_347_874_040_841, others }
    }
}

/// Builds the terms; every other vehicle is at distance ≥ 8.5 > R, so h > 0.
fn build_terms(s: &StateSpec) -> (Vec<PairTerm>, f64, f64) {
    let dir = if s.axis_dir {
        Vec2::x()
    } else {
        Vec2::new(s.phi.cos(), s.phi.sin())
    };
    let mut e = agent(s.ego_pos.0, s.ego_pos.1, s.ego_vel.0, s.ego_vel.1);
    e.noise_cov = Mat2::new(0.1, 0.02, 0.02, 0.05);
    let terms = s
        .others
        .iter()
        .map(|o| {
            let pos = if s.axis_dir && o.abreast {
                // Exactly beside the ego: Δx = (0, ∓r) ⟂ dir = x̂, so A = 0.
                Vec2::new(e.pos.x, e.pos.y + if o.above { o.r } else { -o.r })
            } else {
                e.pos + o.r * Vec2::new(o.theta.cos(), o.theta.sin())
            };
            let mut m = Agent::new(pos, Vec2::new(o.vel.0, o.vel.1));
            m.noise_mean = Vec2::new(o.mean.0, o.mean.1);
            let l = Mat2::new(o.chol.0, 0.0, o.chol.1, o.chol.2);
            m.noise_cov = l * l.transpose();
            m.acc = Vec2::new(o.acc.0, o.acc.1);
            pair_term(&e, &dir, &m, DT, R, s.kz)
        })
        .collect();
    (terms, s.lo, s.lo + s.width)
}

/// Independent α*: bisection on the monotone predicate "the interval is non-empty".
fn bisect(terms: &[PairTerm], lo: f64, hi: f64) -> f64 {
    let ok = |a: f64| feasible_interval(terms, a, lo, hi).is_nonempty();
    if ok(0.0) {
        return 0.0;
    }
    let mut up = 1.0;
    while !ok(up) {
        up *= 2.0;
        assert!(up < 1e15, "no feasible α found by doubling");
    }
    let mut down = 0.0;
    for _ in 0..200 {
        let mid = 0.5 * (down + up);
        if mid <= down || mid >= up {
            break;
        }
        if ok(mid) {
            up = mid;
        } else {
            down = mid;
        }
    }
    up
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    #[test]
    fn least_violation_is_no_worse_than_any_point_of_a_fine_grid(s in arb_state(), alpha in 0.0f64..3.0, u_nom in -10.0f64..10.0) {
        // Independent check of the minimax: the largest normalized violation at the returned
        // action is within rounding of the smallest over 4001 points of [lo, hi].
        let (terms, lo, hi) = build_terms(&s);
        let worst = |a: f64| {
            terms
                .iter()
                .map(|c| (c.a * a - c.b(alpha)) / (2.0 * DT * c.dist))
                .fold(f64::NEG_INFINITY, f64::max)
        };
        let u = least_violation(&terms, alpha, DT, lo, hi, u_nom);
        prop_assert!(u >= lo && u <= hi, "u = {u} outside [{lo}, {hi}]");
        let grid_min = (0..=4000)
            .map(|k| worst(lo + (hi - lo) * k as f64 / 4000.0))
            .fold(f64::INFINITY, f64::min);
        let w = worst(u);
        prop_assert!(w <= grid_min + 1e-7 * (1.0 + grid_min.abs()), "worst(u) = {w} > grid minimum {grid_min}");
    }

    #[test]
    fn alpha_min_is_the_exact_smallest_feasible_alpha(s in arb_state()) {
        let (terms, lo, hi) = build_terms(&s);
        prop_assert!(terms.iter().all(|t| t.h > 0.0));
        let a = alpha_min(&terms, lo, hi);
        prop_assert!(a.is_finite() && a >= 0.0, "α* = {a}");
        let at = feasible_interval(&terms, a, lo, hi);
        prop_assert!(at.is_nonempty(), "empty at α* = {a}: {at:?}");
        if a > 1e-5 {
            let below = a * (1.0 - 1e-6) - 1e-6;
            let iv = feasible_interval(&terms, below, lo, hi);
            prop_assert!(iv.lo > iv.hi || !iv.zero_slope_ok, "non-empty below α* = {a}: {iv:?}");
            prop_assert!(!iv.is_nonempty());
        }
        // Monotone in α: non-empty at every α above α*.
        for f in [1.0 + 1e-6, 1.5, 10.0] {
            prop_assert!(feasible_interval(&terms, a * f + 1e-9, lo, hi).is_nonempty());
        }
        let b = bisect(&terms, lo, hi);
        // Relative 1e-6 (with a floor of 1 on the scale, as is_nonempty itself has an absolute
        // tolerance of ~1e-8 in a and the slopes h/|A| are ≥ 0.5 here).
        prop_assert!((a - b).abs() <= 1e-6 * a.max(1.0), "α* = {a}, bisection = {b}");
    }
}

// ---------------------------------------------------------------------------------------------
// One vehicle ahead, one behind: the per-vehicle rule fails, α* does not.
// ---------------------------------------------------------------------------------------------

/// Ego at the origin at 20 m/s along +x; one vehicle 10 m ahead at 10 m/s, one 10 m behind at
/// 30 m/s (both closing at 10 m/s), no noise.
fn squeeze() -> (Agent, [Agent; 2]) {
    (
        agent(0.0, 0.0, 20.0, 0.0),
        [agent(10.0, 0.0, 10.0, 0.0), agent(-10.0, 0.0, 30.0, 0.0)],
    )
}

#[test]
fn per_vehicle_rule_fails_where_alpha_star_works() {
    // Ahead: Δx = (−10, 0), Δv = (10, 0): A₁ = 2, T₁ = −2·(−100) = 200, h₁ = 36.
    // Behind: Δx = (10, 0), Δv = (−10, 0): A₂ = −2, T₂ = −2·(−100) = 200, h₂ = 36.
    // Paper's values: α_f,1 = (2·(−5) + 200)/36 = 190/36, α_f,2 = (−2·3 + 200)/36 = 194/36.
    // At α_p = 194/36: b = 194 − 200 = −6 for both: a ≤ −6/2 = −3 and a ≥ −6/−2 = 3: empty.
    // Together: (36α − 200)/2 ≥ (36α − 200)/(−2) ⟺ 36α ≥ 200: α* = 200/36, where a = 0.
    let (e, others) = squeeze();
    let terms: Vec<PairTerm> = others
        .iter()
        .map(|m| pair_term(&e, &Vec2::x(), m, DT, R, 2.0 * z99()))
        .collect();
    close(terms[0].a, 2.0, 1e-12, "A₁");
    close(terms[1].a, -2.0, 1e-12, "A₂");
    close(terms[0].t, 200.0, 1e-12, "T₁");
    close(terms[1].t, 200.0, 1e-12, "T₂");
    let per_vehicle = terms
        .iter()
        .map(|t| t.boundary_alphas(LO, HI).0)
        .fold(f64::NEG_INFINITY, f64::max);
    close(per_vehicle, 194.0 / 36.0, 1e-12, "per-vehicle α");
    let iv = feasible_interval(&terms, per_vehicle, LO, HI);
    assert!(!iv.is_nonempty(), "{iv:?}");
    close(iv.lo, 3.0, 1e-9, "interval lo at α_p");
    close(iv.hi, -3.0, 1e-9, "interval hi at α_p");
    let a_star = alpha_min(&terms, LO, HI);
    close(a_star, 200.0 / 36.0, 1e-12, "α*");
    assert!(a_star > per_vehicle);
    assert!(feasible_interval(&terms, a_star, LO, HI).is_nonempty());

    // Through the filter. The ego's speed 20 keeps the effective bounds at [−5, 3].
    let inp = |u| FilterInput {
        ego: &e,
        dir: Vec2::x(),
        others: &others,
        u_nominal: u,
        alpha_nominal: None,
        routes: None,
        others_bounds: None,
        others_id: safemerge_core::Ids::Unknown,
    };
    let mut fixed = filter_with(FilterMode::Fixed, per_vehicle);
    let s = fixed.filter(&inp(1.0));
    assert_eq!(fixed.bounds(), (LO, HI));
    assert!(
        !s.feasible,
        "fixed at the per-vehicle α must be infeasible: {s:?}"
    );
    assert_eq!(s.alpha, per_vehicle);
    let mut adaptive = filter_with(FilterMode::Adaptive, 1.0);
    let s = adaptive.filter(&inp(1.0));
    assert!(s.feasible, "{s:?}");
    assert!(s.alpha >= per_vehicle);
    close(s.alpha, 200.0 / 36.0, 1e-12, "adaptive α");
    close(s.alpha_min, 200.0 / 36.0, 1e-12, "adaptive α*");
    close(s.u, 0.0, 1e-9, "adaptive u (the single feasible point)");
    assert!(s.active);
}

#[test]
fn feasible_at_alpha_star_when_the_chance_term_is_large() {
    // Regression (found by the robustness test): with Σ_m = 1e12·I the chance term is
    // 2z·√(ΔxᵀSΔx) ≈ 4.65e6·‖Δx‖, so T ≈ 1e8 and b(α*) = α*·h − T cancels 8 digits; divided
    // by a small A (a vehicle nearly abreast) the rounding of the bound b/A is ~1e-8, more than
    // the old tolerance 1e-9·(1 + |lo| + |hi|), which called the set at α* empty.
    // Case 1: one vehicle at (2, 29), ego heading φ = 0.054: A = −0.2·Δxᵀdir ≈ 0.71.
    // Case 2: two vehicles, (−7, −11) and (−31, −9), ego heading φ = −0.408.
    // (ego heading, [(other position, other speed)])
    type Case<'a> = (f64, &'a [((f64, f64), f64)]);
    let cases: [Case; 2] = [
        (0.05399477372855599, &[((2.0, 29.0), 16.0)]),
        (
            -0.40811978444972463,
            &[((-7.0, -11.0), 36.0), ((-31.0, -9.0), 14.0)],
        ),
    ];
    for (i, (phi, spec)) in cases.into_iter().enumerate() {
        let dir = Vec2::new(phi.cos(), phi.sin());
        let e = Agent::new(Vec2::zeros(), dir * 20.0);
        let others: Vec<Agent> = spec
            .iter()
            .map(|&((x, y), v)| {
                let mut m = agent(x, y, v, 0.0);
                m.noise_cov = Mat2::identity() * 1e12;
                m
            })
            .collect();
        let terms: Vec<PairTerm> = others
            .iter()
            .map(|m| pair_term(&e, &dir, m, DT, R, 2.0 * z99()))
            .collect();
        assert!(
            terms.iter().all(|t| t.t > 4e7 && t.h > 0.0),
            "case {i}: {terms:?}"
        );
        let a = alpha_min(&terms, LO, HI);
        assert!(a.is_finite() && a > 1e4, "case {i}: α* = {a}");
        assert!(
            feasible_interval(&terms, a, LO, HI).is_nonempty(),
            "case {i}: {:?}",
            feasible_interval(&terms, a, LO, HI)
        );
        assert!(
            !feasible_interval(&terms, a * (1.0 - 1e-6), LO, HI).is_nonempty(),
            "case {i}"
        );
        let mut f = filter_with(FilterMode::Adaptive, 1.0);
        let s = f.filter(&FilterInput {
            ego: &e,
            dir,
            others: &others,
            u_nominal: 1.0,
            alpha_nominal: None,
            routes: None,
            others_bounds: None,
            others_id: safemerge_core::Ids::Unknown,
        });
        assert!(s.feasible && s.alpha == a, "case {i}: {s:?}");
    }
}

#[test]
fn adaptive_flags_infeasible_when_no_alpha_exists() {
    // Other at (5, 0), 5 m < R = 8 (h = 25 − 64 = −39), moving away at 30 m/s relative:
    // Δx = (−5, 0), Δv = (−30, 0): T = −2·(−5)(−30) = −300, A = −0.2·(−5) = 1, and at ᾱ = 1
    // b = −39 + 300 = 261: the set at ᾱ is all of [−5, 3], but α* = ∞ (h < 0): docs/design.md
    // asks for least violation and an infeasible flag. Least violation with one rising line
    // g(a) = (a − 261)/1 (w = 2·0.1·5 = 1) is minimized at the left end, −5.
    let e = agent(0.0, 0.0, 0.0, 0.0);
    let others = [agent(5.0, 0.0, 30.0, 0.0)];
    let mut f = filter_with(FilterMode::Adaptive, 1.0);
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
    // The ego at rest: lo = max(−5, (0 − 0)/0.1) = 0, hi = min(3, 40/0.1) = 3.
    assert_eq!(f.bounds(), (0.0, HI));
    assert_eq!(s.alpha_min, f64::INFINITY);
    assert!(!s.feasible, "{s:?}");
    assert_eq!(s.alpha, 1.0);
    // least_violation keeps all points within 1e-9·(1 + |g_min|) = 1e-9·262 of the minimum
    // g(0) = −261 and takes the one nearest ū = 1: 2.6e-7 above the end by design.
    assert!(
        s.u >= 0.0 && s.u <= 3e-7,
        "least violation at the left end of [0, 3]: {s:?}"
    );
    // Fixed mode reports the set at ᾱ, which is non-empty: ū = 1 is kept.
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
    assert!(s.feasible && s.u == 1.0, "{s:?}");
}
