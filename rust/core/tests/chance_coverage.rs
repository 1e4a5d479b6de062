//! Monte Carlo coverage of the chance constraint at a tight state: k = 2 holds it with probability η, the paper's k = 1 with Φ(z/2); for the circle and the ellipse (`safe_set = "ellipse"`).

mod common;

use common::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use safemerge_core::filter::cbf::{ellipse_matrix, Shape};
use safemerge_core::{Mat2, Vec2};
use statrs::distribution::{ContinuousCDF, Normal};

// ---------------------------------------------------------------------------------------------
// Monte Carlo coverage of the chance constraint at a tight state.
// ---------------------------------------------------------------------------------------------

/// Fraction of n draws Δε ~ N(μ, S) for which 2Δxᵀ(Δv + a·dir·Δt + Δε) + α·h ≥ 0 holds at the
/// tight acceleration a = b(α)/A of the term computed with factor k: for the circle of radius R
/// (h = ‖Δx‖² − R²), or with `ellipse` = [r_lon, r_lat] for the ellipse along dir, where ḣ is
/// 2ΔxᵀQ(…) and h = ΔxᵀQΔx − 1 (Q written out here, from its definition).
fn coverage(k: f64, ellipse: Option<[f64; 2]>, n: usize, seed: u64) -> f64 {
    let mut e = agent(0.0, 0.0, 20.0, 1.0);
    e.noise_mean = Vec2::new(0.3, -0.1);
    e.noise_cov = Mat2::new(0.8, 0.3, 0.3, 0.5);
    let mut m = agent(14.0, -6.0, 17.0, 0.5);
    m.noise_mean = Vec2::new(-0.2, 0.1);
    m.noise_cov = Mat2::new(0.6, -0.1, -0.1, 0.9);
    let dir = Vec2::new(0.1_f64.cos(), 0.1_f64.sin());
    let alpha = 1.0;
    let shape = ellipse.map_or(Shape::Circle(R), |r| {
        Shape::Ellipse(ellipse_matrix(&dir, r))
    });
    let p = shape.term(&e, &dir, &m, DT, k * z99());
    let q = match ellipse {
        None => Mat2::identity(),
        Some([lon, lat]) => {
            let n = Vec2::new(-dir.y, dir.x);
            dir * dir.transpose() / (lon * lon) + n * n.transpose() / (lat * lat)
        }
    };
    assert!(p.a.abs() > if ellipse.is_some() { 1e-2 } else { 1.0 } && p.h > 0.0);
    let a = p.b(alpha) / p.a; // the constraint A·a ≤ b(α) holds with equality
    let dx = e.pos - m.pos;
    let dv = e.vel - m.vel;
    let mu = e.noise_mean - m.noise_mean;
    let s = e.noise_cov + m.noise_cov;
    // S = [[1.4, 0.2], [0.2, 1.4]], correlated. Sample Δε = μ + L·ξ with S = L·Lᵀ.
    let l = s.cholesky().expect("S is positive definite").l();
    let h = match ellipse {
        None => dx.norm_squared() - R * R,
        Some(_) => dx.dot(&(q * dx)) - 1.0,
    };
    let g = q * dx; // ½∇h: Δx (circle), QΔx
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut hits = 0usize;
    for _ in 0..n {
        let xi = Vec2::new(rng.sample(StandardNormal), rng.sample(StandardNormal));
        let eps = mu + l * xi;
        if 2.0 * g.dot(&(dv + dir * (a * DT) + eps)) + alpha * h >= 0.0 {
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
    let paper = Normal::standard().cdf(z99() / 2.0);
    let cases = [
        (2.0, None, eta, 11_u64),
        (1.0, None, paper, 12),
        (2.0, Some([8.0, 2.5]), eta, 13),
        (1.0, Some([8.0, 2.5]), paper, 14),
        (2.0, Some([12.0, 3.0]), eta, 15),
    ];
    close(paper, 0.8776, 1e-3, "Φ(z/2)");
    for (k, ellipse, want, seed) in cases {
        let got = coverage(k, ellipse, n, seed);
        let sigma = (want * (1.0 - want) / n as f64).sqrt();
        assert!(
            (got - want).abs() <= 3.0 * sigma,
            "k = {k}, ellipse {ellipse:?}: coverage {got}, want {want} ± {}",
            3.0 * sigma
        );
    }
}
