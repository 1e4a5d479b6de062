//! Pairwise terms and boundary values against hand-derived numbers (docs/design.md, "The filter").

mod common;

use common::*;
use safemerge_core::filter::cbf::pair_term;
use safemerge_core::filter::qp::{alpha_min, feasible_interval};
use safemerge_core::{Agent, ChanceMode, FilterConfig, FilterInput, Mat2, SafetyFilter, Vec2};

// ---------------------------------------------------------------------------------------------
// Pairwise terms and boundary values against hand-derived numbers.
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
            routes: None,
            others_bounds: None,
            others_id: safemerge_core::Ids::Unknown,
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
