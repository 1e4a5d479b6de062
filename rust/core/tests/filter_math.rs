//! Tests of the safety filter's math (DESIGN.md, "The filter"): the pairwise terms, the chance
//! constraint's coverage, the exact α*, the per-vehicle rule's failure, the 1-D QP against
//! Clarabel, robustness of `SafetyFilter::filter`, least violation and the planar form.
//!
//! Expected numbers are derived by hand in the comments; nothing here re-implements the code
//! under test (the only "model" computations are the event of the chance constraint itself,
//! sampled by Monte Carlo, and an independent bisection on the public feasibility predicate).

use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use safemerge_core::cbf::pair_term;
use safemerge_core::qp::{
    self, alpha_min, feasible_interval, least_violation, solve_clarabel, QpOutcome, QpProblem,
};
use safemerge_core::{
    Agent, ChanceMode, FilterConfig, FilterInput, FilterMode, Mat2, PairTerm, SafetyFilter, Vec2,
};
use statrs::distribution::{ContinuousCDF, Normal};

const DT: f64 = 0.1;
const R: f64 = 8.0;
const LO: f64 = -5.0;
const HI: f64 = 3.0;

fn z99() -> f64 {
    Normal::standard().inverse_cdf(0.99)
}

fn agent(px: f64, py: f64, vx: f64, vy: f64) -> Agent {
    Agent::new(Vec2::new(px, py), Vec2::new(vx, vy))
}

#[track_caller]
fn close(got: f64, want: f64, rel: f64, what: &str) {
    let tol = rel * (1.0 + want.abs());
    assert!(
        (got - want).abs() <= tol,
        "{what}: got {got}, want {want} (tol {tol})"
    );
}

#[track_caller]
fn close_pair(got: (f64, f64), want: (f64, f64), what: &str) {
    close(got.0, want.0, 1e-12, &format!("{what} (α_feasible)"));
    close(got.1, want.1, 1e-12, &format!("{what} (α_active)"));
}

fn filter_with(mode: FilterMode, alpha: f64) -> SafetyFilter {
    SafetyFilter::new(FilterConfig {
        mode,
        alpha,
        ..Default::default()
    })
    .unwrap()
}

// ---------------------------------------------------------------------------------------------
// 1. Pairwise terms and boundary values against hand-derived numbers.
// ---------------------------------------------------------------------------------------------

#[test]
fn z_is_the_99_percent_quantile() {
    // Φ⁻¹(0.99) = 2.326347874040841 (tables).
    close(z99(), 2.326_347_874_040_841, 1e-12, "z");
}

#[test]
fn pair_term_ego_behind() {
    // Ego at the origin at 20 m/s along +x; the other 20 m ahead at 15 m/s, no noise.
    // Δx = (−20, 0), Δv = (5, 0), μ = 0, S = 0.
    // A = −2·0.1·(−20) = 4;  T = −2·(−20·5) = 200;  h = 400 − 64 = 336;  dist = 20.
    // A ≥ 0: α_feasible = (4·(−5) + 200)/336 = 180/336, α_active = (4·3 + 200)/336 = 212/336.
    let e = agent(0.0, 0.0, 20.0, 0.0);
    let m = agent(20.0, 0.0, 15.0, 0.0);
    let p = pair_term(&e, &Vec2::x(), &m, DT, R, 2.0 * z99());
    close(p.a, 4.0, 1e-12, "A");
    close(p.t, 200.0, 1e-12, "T");
    close(p.h, 336.0, 1e-12, "h");
    close(p.dist, 20.0, 1e-12, "dist");
    close(p.b(1.5), 1.5 * 336.0 - 200.0, 1e-12, "b(1.5)");
    close_pair(
        p.boundary_alphas(LO, HI),
        (180.0 / 336.0, 212.0 / 336.0),
        "behind",
    );
}

#[test]
fn pair_term_ego_ahead_with_other_acceleration() {
    // Ego at (30, 0) at 20 m/s; the other behind at the origin at 25 m/s, accelerating 1 m/s².
    // Δx = (30, 0), Δv = 20 − 25 − 1·0.1 = −5.1 (x only).
    // A = −2·0.1·30 = −6;  T = −2·30·(−5.1) = 306;  h = 900 − 64 = 836.
    // A < 0: α_feasible = (−6·3 + 306)/836 = 288/836, α_active = (−6·(−5) + 306)/836 = 336/836.
    let e = agent(30.0, 0.0, 20.0, 0.0);
    let mut m = agent(0.0, 0.0, 25.0, 0.0);
    m.acc = Vec2::new(1.0, 0.0);
    let p = pair_term(&e, &Vec2::x(), &m, DT, R, 2.0 * z99());
    close(p.a, -6.0, 1e-12, "A");
    close(p.t, 306.0, 1e-12, "T");
    close(p.h, 836.0, 1e-12, "h");
    close_pair(
        p.boundary_alphas(LO, HI),
        (288.0 / 836.0, 336.0 / 836.0),
        "ahead",
    );
    // The ego's own acceleration field must be ignored (it is the decision variable).
    let mut e2 = e;
    e2.acc = Vec2::new(-4.0, 2.0);
    assert_eq!(pair_term(&e2, &Vec2::x(), &m, DT, R, 2.0 * z99()), p);
}

#[test]
fn pair_term_abreast_has_zero_slope() {
    // Other exactly beside the ego: Δx = (0, −10) ⟂ dir = (1, 0), so A = 0 exactly.
    // Δv = (20 − 20, 0 − 1) = (0, −1): T = −2·((0)(0) + (−10)(−1)) = −20;  h = 100 − 64 = 36.
    // M = 0: both boundary values are N = −20/36.
    let e = agent(0.0, 0.0, 20.0, 0.0);
    let m = agent(0.0, 10.0, 20.0, 1.0);
    let p = pair_term(&e, &Vec2::x(), &m, DT, R, 2.0 * z99());
    assert_eq!(p.a, 0.0, "A must be exactly zero abreast");
    close(p.t, -20.0, 1e-12, "T");
    close(p.h, 36.0, 1e-12, "h");
    close_pair(
        p.boundary_alphas(LO, HI),
        (-20.0 / 36.0, -20.0 / 36.0),
        "abreast",
    );
    // A = 0 is a constraint 0 ≤ α·h − T, i.e. α ≥ T/h; here T < 0 so every α ≥ 0 works.
    assert!(feasible_interval(&[p], 0.0, LO, HI).is_nonempty());
    // With the other closing laterally (v_m,y = −1 ⇒ Δv = (0, 1)): T = −2·(−10·1) = 20,
    // so α ≥ 20/36 is needed, and below it the zero-slope constraint is violated.
    let m2 = agent(0.0, 10.0, 20.0, -1.0);
    let p2 = pair_term(&e, &Vec2::x(), &m2, DT, R, 2.0 * z99());
    close(p2.t, 20.0, 1e-12, "T closing");
    close(alpha_min(&[p2], LO, HI), 20.0 / 36.0, 1e-12, "α* abreast");
    let below = feasible_interval(&[p2], 0.5, LO, HI);
    assert!(!below.zero_slope_ok && !below.is_nonempty());
    assert!(feasible_interval(&[p2], 0.56, LO, HI).is_nonempty());
}

#[test]
fn pair_term_nonzero_noise_mean_and_oblique_direction() {
    // Ego at the origin, v = (20, 0), ε̂_e = (0.5, 0.2); other at (15, 5), v = (18, 1),
    // ε̂_m = (−0.5, 0.3); the ego heads along dir = (0.6, 0.8).
    // Δx = (−15, −5), Δv = (2, −1), μ = (1.0, −0.1), Δv + μ = (3, −1.1).
    // Δxᵀ(Δv + μ) = −45 + 5.5 = −39.5  ⇒  T = 79 (S = 0).
    // Δxᵀdir = −9 − 4 = −13  ⇒  A = −2·0.1·(−13) = 2.6;  h = 225 + 25 − 64 = 186.
    // A ≥ 0: α_feasible = (2.6·(−5) + 79)/186 = 66/186, α_active = (2.6·3 + 79)/186 = 86.8/186.
    let mut e = agent(0.0, 0.0, 20.0, 0.0);
    e.noise_mean = Vec2::new(0.5, 0.2);
    let mut m = agent(15.0, 5.0, 18.0, 1.0);
    m.noise_mean = Vec2::new(-0.5, 0.3);
    let p = pair_term(&e, &Vec2::new(0.6, 0.8), &m, DT, R, 2.0 * z99());
    close(p.a, 2.6, 1e-12, "A");
    close(p.t, 79.0, 1e-12, "T");
    close(p.h, 186.0, 1e-12, "h");
    close_pair(
        p.boundary_alphas(LO, HI),
        (66.0 / 186.0, 86.8 / 186.0),
        "noise mean",
    );
}

/// Ego at the origin, Σ_e = [[1, 0.5], [0.5, 2]]; other at (−12, 9) (behind, to the left) at
/// (22, 0), Σ_m = [[0.5, −0.2], [−0.2, 1]].
fn correlated_pair() -> (Agent, Agent) {
    let mut e = agent(0.0, 0.0, 20.0, 0.0);
    e.noise_cov = Mat2::new(1.0, 0.5, 0.5, 2.0);
    let mut m = agent(-12.0, 9.0, 22.0, 0.0);
    m.noise_cov = Mat2::new(0.5, -0.2, -0.2, 1.0);
    (e, m)
}

#[test]
fn pair_term_correlated_covariance_exact_and_paper() {
    // S = [[1.5, 0.3], [0.3, 3]], Δx = (12, −9), dist = 15, h = 225 − 64 = 161.
    // ΔxᵀSΔx = 1.5·144 + 2·0.3·12·(−9) + 3·81 = 216 − 64.8 + 243 = 394.2
    // (without the off-diagonal it would be 459: the −64.8 is the correlation).
    // Δv = (−2, 0): Δxᵀ Δv = −24 ⇒ T = 48 + k·z·√394.2.  A = −2·0.1·12 = −2.4.
    // A < 0: α_feasible = (−2.4·3 + T)/161 = (T − 7.2)/161, α_active = (T + 12)/161.
    let (e, m) = correlated_pair();
    let z = z99();
    let sq = 394.2_f64.sqrt();
    for (k, name) in [(2.0, "exact"), (1.0, "paper")] {
        let p = pair_term(&e, &Vec2::x(), &m, DT, R, k * z);
        let t = 48.0 + k * z * sq;
        close(p.a, -2.4, 1e-12, "A");
        close(p.h, 161.0, 1e-12, "h");
        close(p.dist, 15.0, 1e-12, "dist");
        close(p.t, t, 1e-12, &format!("T ({name})"));
        close_pair(
            p.boundary_alphas(LO, HI),
            ((t - 7.2) / 161.0, (t + 12.0) / 161.0),
            name,
        );
    }
    // The same through the filter: ChanceMode::Exact must use k = 2 and Paper k = 1.
    for (chance, k) in [(ChanceMode::Exact, 2.0), (ChanceMode::Paper, 1.0)] {
        let mut f = SafetyFilter::new(FilterConfig {
            chance,
            ..Default::default()
        })
        .unwrap();
        let others = [m];
        f.filter(&FilterInput {
            ego: &e,
            dir: Vec2::x(),
            others: &others,
            u_nominal: 0.0,
            alpha_nominal: None,
        });
        close(
            f.terms()[0].t,
            48.0 + k * z * sq,
            1e-12,
            &format!("filter T ({chance:?})"),
        );
        close(f.terms()[0].a, -2.4, 1e-12, "filter A");
    }
    assert_eq!(ChanceMode::Exact.factor(), 2.0);
    assert_eq!(ChanceMode::Paper.factor(), 1.0);
    assert_eq!(ChanceMode::default(), ChanceMode::Exact);
}

#[test]
fn boundary_alphas_nan_when_h_nonpositive() {
    // Other at distance 5 < R = 8: h = 25 − 64 = −39; no boundary value exists.
    let e = agent(0.0, 0.0, 20.0, 0.0);
    let m = agent(5.0, 0.0, 20.0, 0.0);
    let p = pair_term(&e, &Vec2::x(), &m, DT, R, 2.0 * z99());
    close(p.h, -39.0, 1e-12, "h");
    let (f, a) = p.boundary_alphas(LO, HI);
    assert!(f.is_nan() && a.is_nan());
    assert_eq!(alpha_min(&[p], LO, HI), f64::INFINITY);
}

// ---------------------------------------------------------------------------------------------
// 2. Monte Carlo coverage of the chance constraint at a tight state.
// ---------------------------------------------------------------------------------------------

/// Fraction of n draws Δε ~ N(μ, S) for which 2Δxᵀ(Δv + a·dir·Δt + Δε) + α·h ≥ 0 holds at the
/// tight acceleration a = b(α)/A of the term computed with factor k.
fn coverage(k: f64, n: usize, seed: u64) -> f64 {
    let mut e = agent(0.0, 0.0, 20.0, 1.0);
    e.noise_mean = Vec2::new(0.3, -0.1);
    e.noise_cov = Mat2::new(0.8, 0.3, 0.3, 0.5);
    let mut m = agent(14.0, -6.0, 17.0, 0.5);
    m.noise_mean = Vec2::new(-0.2, 0.1);
    m.noise_cov = Mat2::new(0.6, -0.1, -0.1, 0.9);
    let dir = Vec2::new(0.1_f64.cos(), 0.1_f64.sin());
    let alpha = 1.0;
    let p = pair_term(&e, &dir, &m, DT, R, k * z99());
    assert!(p.a.abs() > 1.0 && p.h > 0.0);
    let a = p.b(alpha) / p.a; // the constraint A·a ≤ b(α) holds with equality
    let dx = e.pos - m.pos;
    let dv = e.vel - m.vel;
    let mu = e.noise_mean - m.noise_mean;
    let s = e.noise_cov + m.noise_cov;
    // S = [[1.4, 0.2], [0.2, 1.4]], correlated. Sample Δε = μ + L·ξ with S = L·Lᵀ.
    let l = s.cholesky().expect("S is positive definite").l();
    let h = dx.norm_squared() - R * R;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut hits = 0usize;
    for _ in 0..n {
        let xi = Vec2::new(rng.sample(StandardNormal), rng.sample(StandardNormal));
        let eps = mu + l * xi;
        if 2.0 * dx.dot(&(dv + dir * (a * DT) + eps)) + alpha * h >= 0.0 {
            hits += 1;
        }
    }
    hits as f64 / n as f64
}

#[test]
fn monte_carlo_chance_constraint_coverage() {
    let n = 200_000;
    let eta = 0.99;
    // k = 2: at a tight state the mean of 2Δxᵀ(…) + αh is k·z·√q and its sd 2√q, so the
    // probability is Φ(k·z/2) = η for k = 2 and Φ(z/2) ≈ 0.8776 for the paper's k = 1.
    let cases = [
        (2.0, eta, 11_u64),
        (1.0, Normal::standard().cdf(z99() / 2.0), 12),
    ];
    close(cases[1].1, 0.8776, 1e-3, "Φ(z/2)");
    for (k, want, seed) in cases {
        let got = coverage(k, n, seed);
        let sigma = (want * (1.0 - want) / n as f64).sqrt();
        assert!(
            (got - want).abs() <= 3.0 * sigma,
            "k = {k}: coverage {got}, want {want} ± {}",
            3.0 * sigma
        );
    }
}

// ---------------------------------------------------------------------------------------------
// 3. α* on random multi-vehicle states (proptest), with an independent bisection.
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
// 4. One vehicle ahead, one behind: the per-vehicle rule fails, α* does not.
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
    };
    let mut fixed = filter_with(FilterMode::Fixed, per_vehicle);
    let s = fixed.filter(&inp(1.0));
    assert_eq!((s.lo, s.hi), (LO, HI));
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

// ---------------------------------------------------------------------------------------------
// 5. The exact 1-D QP against Clarabel.
// ---------------------------------------------------------------------------------------------

fn random_instance(rng: &mut ChaCha8Rng) -> (Vec<PairTerm>, f64, f64, f64, f64) {
    let axis = rng.random_bool(0.2);
    let dir = if axis {
        Vec2::x()
    } else {
        let phi: f64 = rng.random_range(-0.5..0.5);
        Vec2::new(phi.cos(), phi.sin())
    };
    let e = agent(
        0.0,
        0.0,
        rng.random_range(0.0..35.0),
        rng.random_range(-2.0..2.0),
    );
    let n = rng.random_range(1..=6);
    let kz = 2.0 * z99();
    let terms: Vec<PairTerm> = (0..n)
        .map(|_| {
            let r: f64 = rng.random_range(8.5..80.0);
            let pos = if axis && rng.random_bool(0.1) {
                Vec2::new(0.0, if rng.random_bool(0.5) { r } else { -r })
            } else {
                let th: f64 = rng.random_range(0.0..std::f64::consts::TAU);
                r * Vec2::new(th.cos(), th.sin())
            };
            let mut m = Agent::new(
                pos,
                Vec2::new(rng.random_range(-35.0..35.0), rng.random_range(-5.0..5.0)),
            );
            let l = Mat2::new(
                rng.random_range(0.0..1.5),
                0.0,
                rng.random_range(-1.0..1.0),
                rng.random_range(0.0..1.5),
            );
            m.noise_cov = l * l.transpose();
            m.noise_mean = Vec2::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
            pair_term(&e, &dir, &m, DT, R, kz)
        })
        .collect();
    let lo: f64 = rng.random_range(-10.0..0.0);
    let hi = lo + rng.random_range(0.0..15.0);
    let a_star = alpha_min(&terms, lo, hi);
    // Around α* so that about half of the instances are infeasible.
    let alpha = if rng.random_bool(0.1) {
        rng.random_range(0.0..5.0)
    } else {
        a_star * rng.random_range(0.0..2.0)
    };
    let u_nom = rng.random_range(-10.0..10.0);
    (terms, alpha, lo, hi, u_nom)
}

#[test]
fn exact_1d_qp_matches_clarabel() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let total = 10_000;
    let (mut skipped, mut feasible, mut infeasible) = (0, 0, 0);
    for i in 0..total {
        let (terms, alpha, lo, hi, u_nom) = random_instance(&mut rng);
        let iv = feasible_interval(&terms, alpha, lo, hi);
        if (iv.hi - iv.lo).abs() < 1e-6 {
            skipped += 1;
            continue;
        }
        let p = QpProblem {
            x_nom: vec![u_nom],
            lo: vec![lo],
            hi: vec![hi],
            g_rows: terms.iter().map(|t| vec![t.a]).collect(),
            g: terms.iter().map(|t| t.b(alpha)).collect(),
        };
        let out = solve_clarabel(&p);
        match (iv.is_nonempty(), &out) {
            (true, QpOutcome::Solved(x)) => {
                feasible += 1;
                let exact = iv.project(u_nom);
                assert!((x[0] - exact).abs() <= 1e-6, "instance {i}: clarabel {} vs exact {exact}; {iv:?}", x[0]);
            }
            (false, QpOutcome::Infeasible) => infeasible += 1,
            _ => panic!("instance {i}: exact {iv:?} (non-empty: {}), clarabel {out:?}, terms {terms:?}, α {alpha}", iv.is_nonempty()),
        }
    }
    assert!(
        (skipped as f64) < 0.05 * total as f64,
        "skipped {skipped} of {total}"
    );
    // The sample must exercise both verdicts.
    assert!(
        feasible > total / 5 && infeasible > total / 5,
        "feasible {feasible}, infeasible {infeasible}"
    );
}

// ---------------------------------------------------------------------------------------------
// 6. SafetyFilter::filter is finite and within bounds on random and adversarial inputs.
// ---------------------------------------------------------------------------------------------

fn adversarial_other(rng: &mut ChaCha8Rng, ego: &Agent) -> Agent {
    let pos = match rng.random_range(0..6) {
        0 => ego.pos,                                               // Δx = 0
        1 => ego.pos + Vec2::new(rng.random_range(-7.9..7.9), 0.0), // h < 0
        2 => ego.pos + Vec2::new(R, 0.0),                           // h = 0 exactly
        3 => ego.pos + Vec2::new(0.0, rng.random_range(9.0..20.0)), // abreast
        _ => {
            ego.pos
                + Vec2::new(
                    rng.random_range(-100.0..100.0),
                    rng.random_range(-10.0..10.0),
                )
        }
    };
    let vel = match rng.random_range(0..5) {
        0 => Vec2::new(
            1e6 * if rng.random_bool(0.5) { 1.0 } else { -1.0 },
            rng.random_range(-1e6..1e6),
        ),
        _ => Vec2::new(rng.random_range(-40.0..40.0), rng.random_range(-5.0..5.0)),
    };
    let mut m = Agent::new(pos, vel);
    m.noise_cov = match rng.random_range(0..5) {
        0 => Mat2::zeros(),
        1 => Mat2::identity() * 1e12,
        2 => Mat2::identity() * 1e300,
        _ => {
            let l = Mat2::new(
                rng.random_range(0.0..2.0),
                0.0,
                rng.random_range(-1.0..1.0),
                rng.random_range(0.0..2.0),
            );
            l * l.transpose()
        }
    };
    m.noise_mean = if rng.random_bool(0.1) {
        Vec2::new(1e6, -1e6)
    } else {
        Vec2::new(rng.random_range(-1.0..1.0), 0.0)
    };
    m.acc = Vec2::new(rng.random_range(-5.0..5.0), 0.0);
    m
}

#[test]
fn filter_output_finite_and_within_bounds() {
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let base = FilterConfig::default();
    let mut paper_seq = filter_with(FilterMode::Paper, 1.0); // stateful across cases
    let mut inf_cases = 0;
    for case in 0..5_000 {
        let speed = match rng.random_range(0..5) {
            0 => 1e6,
            1 => rng.random_range(-30.0..0.0), // below v_min = 0
            2 => rng.random_range(40.0..80.0), // above v_max = 40
            _ => rng.random_range(0.0..40.0),
        };
        let phi: f64 = if rng.random_bool(0.5) {
            0.0
        } else {
            rng.random_range(-0.5..0.5)
        };
        let dir = Vec2::new(phi.cos(), phi.sin());
        let mut ego = Agent::new(Vec2::new(rng.random_range(-50.0..50.0), 0.0), dir * speed);
        if rng.random_bool(0.3) {
            ego.noise_cov = Mat2::identity() * if rng.random_bool(0.5) { 1e300 } else { 0.5 };
        }
        let n = rng.random_range(0..=8);
        let others: Vec<Agent> = (0..n).map(|_| adversarial_other(&mut rng, &ego)).collect();
        let u_nominal = match rng.random_range(0..4) {
            0 => 1e9,
            1 => -1e9,
            _ => rng.random_range(-10.0..10.0),
        };
        let alpha_nominal = if rng.random_bool(0.3) {
            Some(rng.random_range(0.0..5.0))
        } else {
            None
        };
        let inp = FilterInput {
            ego: &ego,
            dir,
            others: &others,
            u_nominal,
            alpha_nominal,
        };
        let alpha_bar = alpha_nominal.unwrap_or(base.alpha);
        for &mode in FilterMode::ALL {
            let mut fresh = filter_with(mode, base.alpha);
            let s = fresh.filter(&inp);
            let ctx = format!(
                "case {case}, mode {mode:?}: {s:?}, ego {ego:?}, others {others:?}, ū {u_nominal}"
            );
            assert!(s.u.is_finite(), "{ctx}");
            assert!(
                s.lo >= base.u_min && s.lo <= s.hi && s.hi <= base.u_max,
                "bounds {ctx}"
            );
            assert!(s.u >= s.lo && s.u <= s.hi, "u out of bounds {ctx}");
            assert!(!s.alpha.is_nan() && !s.alpha_min.is_nan(), "{ctx}");
            assert_eq!(fresh.terms().len(), others.len());
            match mode {
                FilterMode::None => assert_eq!(s.u, u_nominal.clamp(s.lo, s.hi), "{ctx}"),
                FilterMode::Adaptive if s.alpha_min.is_finite() => {
                    assert!(s.feasible, "finite α* but infeasible: {ctx}");
                    assert_eq!(s.alpha, alpha_bar.max(s.alpha_min), "{ctx}");
                }
                FilterMode::Adaptive => {
                    inf_cases += 1;
                    assert!(!s.feasible, "infinite α* but feasible: {ctx}");
                }
                _ => {}
            }
        }
        let s = paper_seq.filter(&inp);
        assert!(
            s.u.is_finite() && s.u >= s.lo && s.u <= s.hi,
            "paper sequence, case {case}: {s:?}"
        );
    }
    assert!(inf_cases > 100, "too few infinite-α* cases: {inf_cases}");
}

// ---------------------------------------------------------------------------------------------
// 7. Least violation on a hand-made infeasible case.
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
        })
    };
    let alone = run(&mut f, &[ahead]);
    assert!(alone.feasible);
    close(alone.u, LO, 1e-9, "ahead alone: brake");
    let both = run(&mut f, &[ahead, beside]);
    assert!(!both.feasible && both.alpha_min.is_infinite());
    close(both.u, LO, 1e-9, "ahead and beside: still brake");
}

// ---------------------------------------------------------------------------------------------
// 8. The planar filter against the closed form for one vehicle.
// ---------------------------------------------------------------------------------------------

#[test]
fn planar_alpha_star_closed_form_one_vehicle() {
    // Box [−5, 3]² (defaults), Δt = 0.1, R = 8.  With A = −2Δt·Δx the single constraint is
    // A·u ≤ αh − T, feasible iff min over the box corners of A·u ≤ αh − T:
    // α* = (min_corner A·u + T)/h.
    // Case 1: other at (12, 5), v = (14, −1); ego at the origin at (20, 0). Δx = (−12, −5),
    //   A = (2.4, 1.0): min at (−5, −5) = −17. Δv = (6, 1): Δxᵀ Δv = −77 ⇒ T = 154, h = 105.
    //   α* = 137/105.
    // Case 2: other at (−12, 5), v = (25, 1). Δx = (12, −5), A = (−2.4, 1.0): min at (3, −5)
    //   = −7.2 − 5 = −12.2. Δv = (−5, −1): Δxᵀ Δv = −60 + 5 = −55 ⇒ T = 110, h = 105.
    //   α* = 97.8/105.
    // Case 3: case 1 with noise: Σ_m = [[0.5, 0.2], [0.2, 0.4]]: ΔxᵀSΔx = 0.5·144 + 2·0.2·60
    //   + 0.4·25 = 72 + 24 + 10 = 106 ⇒ T = 154 + 2z√106; α* = (137 + 2z√106)/105.
    let e = agent(0.0, 0.0, 20.0, 0.0);
    let mut noisy = agent(12.0, 5.0, 14.0, -1.0);
    noisy.noise_cov = Mat2::new(0.5, 0.2, 0.2, 0.4);
    let cases = [
        (
            agent(12.0, 5.0, 14.0, -1.0),
            [2.4, 1.0],
            154.0,
            137.0 / 105.0,
        ),
        (
            agent(-12.0, 5.0, 25.0, 1.0),
            [-2.4, 1.0],
            110.0,
            97.8 / 105.0,
        ),
        (
            noisy,
            [2.4, 1.0],
            154.0 + 2.0 * z99() * 106.0_f64.sqrt(),
            (137.0 + 2.0 * z99() * 106.0_f64.sqrt()) / 105.0,
        ),
    ];
    for (i, (m, a_row, t, want)) in cases.into_iter().enumerate() {
        let mut f = filter_with(FilterMode::Adaptive, 1.0);
        let u_nom = Vec2::new(2.0, 1.0);
        // ᾱ = 0 so that the applied α is α* itself (the tightest case for the returned u).
        let s = f.filter_planar(&e, &[m], u_nom, Some(0.0)).unwrap();
        close(f.terms()[0].t, t, 1e-12, &format!("case {i}: T"));
        close(f.terms()[0].h, 105.0, 1e-12, &format!("case {i}: h"));
        assert!(
            (s.alpha_min - want).abs() <= 1e-6 * want,
            "case {i}: α* {} vs closed form {want}",
            s.alpha_min
        );
        assert!(s.feasible, "case {i}: {s:?}");
        assert_eq!(s.alpha, s.alpha_min);
        let b = s.alpha * 105.0 - t;
        let lhs = a_row[0] * s.u.x + a_row[1] * s.u.y;
        assert!(lhs <= b + 1e-6, "case {i}: A·u = {lhs} > b = {b}");
        assert!(
            s.u.x >= LO && s.u.x <= HI && s.u.y >= LO && s.u.y <= HI,
            "case {i}: {:?}",
            s.u
        );
        // At α* the set is the single minimizing corner.
        let corner = Vec2::new(if a_row[0] > 0.0 { LO } else { HI }, LO);
        assert!(
            (s.u - corner).norm() <= 1e-3,
            "case {i}: u {:?} vs corner {corner:?}",
            s.u
        );
        // With a larger ᾱ the applied α is ᾱ and the constraint still holds.
        let s2 = f.filter_planar(&e, &[m], u_nom, Some(want + 1.0)).unwrap();
        assert_eq!(s2.alpha, want + 1.0);
        assert!(s2.feasible);
        let b2 = s2.alpha * 105.0 - t;
        assert!(a_row[0] * s2.u.x + a_row[1] * s2.u.y <= b2 + 1e-6);
    }
}

#[test]
fn qp_interval_project_and_tolerance() {
    // project clips into a proper interval, midpoint at an empty one.
    let iv = qp::Interval {
        lo: -1.0,
        hi: 2.0,
        zero_slope_ok: true,
        slack: 0.0,
    };
    assert_eq!(iv.project(5.0), 2.0);
    assert_eq!(iv.project(-3.0), -1.0);
    assert_eq!(iv.project(0.5), 0.5);
    let empty = qp::Interval {
        lo: 3.0,
        hi: -3.0,
        zero_slope_ok: true,
        slack: 0.0,
    };
    assert!(!empty.is_nonempty());
    assert_eq!(empty.project(1.0), 0.0);
    assert!(!qp::Interval {
        lo: 0.0,
        hi: 1.0,
        zero_slope_ok: false,
        slack: 0.0
    }
    .is_nonempty());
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
        });
        assert!(s.feasible && s.alpha == a, "case {i}: {s:?}");
    }
}

#[test]
fn adaptive_flags_infeasible_when_no_alpha_exists() {
    // Other at (5, 0), 5 m < R = 8 (h = 25 − 64 = −39), moving away at 30 m/s relative:
    // Δx = (−5, 0), Δv = (−30, 0): T = −2·(−5)(−30) = −300, A = −0.2·(−5) = 1, and at ᾱ = 1
    // b = −39 + 300 = 261: the set at ᾱ is all of [−5, 3], but α* = ∞ (h < 0): DESIGN.md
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
    });
    // The ego at rest: lo = max(−5, (0 − 0)/0.1) = 0, hi = min(3, 40/0.1) = 3.
    assert_eq!((s.lo, s.hi), (0.0, HI));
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
    });
    assert!(s.feasible && s.u == 1.0, "{s:?}");
}

#[test]
fn clarabel_regression_far_vehicle_rows() {
    // Regression (found by the differential test, instance 3804 of seed 5): three constraints
    // that are all slack on the box (b/A = 275.5, −7230, 393.2 against [−0.846, 13.49]); Clarabel
    // 0.11 with equilibration stopped at MaxIterations with x = 13.338. The answer is ū.
    let terms = [
        PairTerm {
            a: 2.372267315760508,
            t: -71.12387693147701,
            h: 243.22303895068404,
            dist: 17.527779064978084,
        },
        PairTerm {
            a: -0.8686851695406026,
            t: 83.09619893670623,
            h: 2657.5271818512833,
            dist: 52.16825837471751,
        },
        PairTerm {
            a: 9.419221429660608,
            t: 4971.477156312123,
            h: 3622.8214589986133,
            dist: 60.71920173222482,
        },
    ];
    let (alpha, lo, hi, u_nom) = (
        2.3945875182409297,
        -0.8462566350812608,
        13.486823308356579,
        6.386742204570485,
    );
    let p = QpProblem {
        x_nom: vec![u_nom],
        lo: vec![lo],
        hi: vec![hi],
        g_rows: terms.iter().map(|t| vec![t.a]).collect(),
        g: terms.iter().map(|t| t.b(alpha)).collect(),
    };
    match solve_clarabel(&p) {
        QpOutcome::Solved(x) => close(x[0], u_nom, 1e-7, "clarabel"),
        o => panic!("{o:?}"),
    }
    // A planar instance with one binding row and one far, slack row.
    let p = QpProblem {
        x_nom: vec![2.0, 1.0],
        lo: vec![LO; 2],
        hi: vec![HI; 2],
        g_rows: vec![vec![1.0, 1.0], vec![0.5, -0.3]],
        g: vec![1.0, 5000.0],
    };
    // Projection of (2, 1) onto x + y ≤ 1: (2, 1) − ((3 − 1)/2)·(1, 1) = (1, 0).
    match solve_clarabel(&p) {
        QpOutcome::Solved(x) => {
            close(x[0], 1.0, 1e-7, "x");
            close(x[1], 0.0, 1e-7, "y");
        }
        o => panic!("{o:?}"),
    }
}

/// The exact planar feasibility check against Clarabel on random 2-D instances: the same verdict
/// wherever the instance is not within 1e-6 of the boundary (measured by shrinking and growing
/// every right-hand side by 1e-6 and requiring Clarabel to agree on both).
#[test]
fn planar_feasibility_matches_clarabel() {
    use safemerge_core::qp::planar_feasible;
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    let (mut agree, mut skipped, mut feasible_count) = (0, 0, 0);
    for _ in 0..3000 {
        let k = rng.random_range(1..=5);
        let (lo, hi) = (-rng.random_range(1.0..8.0), rng.random_range(1.0..5.0));
        let rows: Vec<[f64; 2]> = (0..k)
            .map(|i| {
                // Some rows without a u_y part, as for a vehicle straight ahead.
                let ay = if i == 0 && rng.random_bool(0.2) {
                    0.0
                } else {
                    rng.random_range(-8.0..8.0)
                };
                [rng.random_range(-8.0..8.0), ay]
            })
            .collect();
        let g: Vec<f64> = (0..k).map(|_| rng.random_range(-30.0..30.0)).collect();
        let clarabel_feasible = |shift: f64| {
            let p = QpProblem {
                x_nom: vec![0.0, 0.0],
                lo: vec![lo; 2],
                hi: vec![hi; 2],
                g_rows: rows.iter().map(|r| r.to_vec()).collect(),
                g: g.iter().map(|x| x + shift).collect(),
            };
            match solve_clarabel(&p) {
                QpOutcome::Solved(_) => Some(true),
                QpOutcome::Infeasible => Some(false),
                QpOutcome::Failed(_) => None,
            }
        };
        let (tight, loose) = (clarabel_feasible(-1e-6), clarabel_feasible(1e-6));
        match (tight, loose) {
            (Some(a), Some(b)) if a == b => {
                assert_eq!(
                    planar_feasible(&rows, &g, lo, hi),
                    a,
                    "rows {rows:?} g {g:?} box [{lo}, {hi}]"
                );
                agree += 1;
                feasible_count += a as usize;
            }
            _ => skipped += 1,
        }
    }
    assert!(skipped < 150, "too many boundary cases skipped: {skipped}");
    assert!(
        feasible_count > 300 && agree - feasible_count > 300,
        "both verdicts must be exercised: {feasible_count} of {agree}"
    );
}

// ---------------------------------------------------------------------------------------------
// 10. Paper mode (Algorithm 1), the speed-limit bounds, α·Δt.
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
        });
        assert_eq!(s.alpha_dt_exceeds, exceeds, "α = {alpha}");
    }
}

#[test]
fn planar_adaptive_is_infeasible_when_no_alpha_exists() {
    // Another vehicle 5 m away (h = 25 − 64 < 0): no α works, in the planar form as in the 1-D one.
    let e = agent(0.0, 0.0, 20.0, 0.0);
    let others = [agent(5.0, 0.0, 20.0, 0.0)];
    let mut f = filter_with(FilterMode::Adaptive, 1.0);
    let s = f
        .filter_planar(&e, &others, Vec2::new(1.0, 0.0), None)
        .unwrap();
    assert!(!s.feasible && s.alpha_min.is_infinite());
    assert!(s.u.x.is_finite() && s.u.y.is_finite());
    let one_d = f.filter(&FilterInput {
        ego: &e,
        dir: Vec2::x(),
        others: &others,
        u_nominal: 1.0,
        alpha_nominal: None,
    });
    assert!(!one_d.feasible && one_d.alpha_min.is_infinite());
}
