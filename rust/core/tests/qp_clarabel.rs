//! The exact 1-D QP and the interval it projects on, against Clarabel (the circle's terms and the
//! ellipse's), and a Clarabel regression.

mod common;

use common::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use safemerge_core::filter::cbf::{ellipse_matrix, pair_term, pair_term_ellipse};
use safemerge_core::filter::qp::{
    self, alpha_min, feasible_interval, solve_clarabel, QpOutcome, QpProblem,
};
use safemerge_core::{Agent, Mat2, PairTerm, Vec2};

// ---------------------------------------------------------------------------------------------
// The exact 1-D QP against Clarabel.
// ---------------------------------------------------------------------------------------------

/// A random instance; with `ellipse` = [r_lon, r_lat], the terms of the elliptic safe set and
/// the others placed at (r/8)·(8·cos θ·t + 2.5·sin θ·n) (ΔxᵀQΔx = (r/8)² > 1 at r_lon = 8,
/// r_lat = 2.5), so that vehicles one lane over are among them.
fn random_instance(
    rng: &mut ChaCha8Rng,
    ellipse: Option<[f64; 2]>,
) -> (Vec<PairTerm>, f64, f64, f64, f64) {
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
                match ellipse {
                    None => r * Vec2::new(th.cos(), th.sin()),
                    Some([lon, lat]) => {
                        let n = Vec2::new(-dir.y, dir.x);
                        r / lon * (lon * th.cos() * dir + lat * th.sin() * n)
                    }
                }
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
            match ellipse {
                None => pair_term(&e, &dir, &m, DT, R, kz),
                Some(radii) => {
                    pair_term_ellipse(&e, &dir, &m, DT, &ellipse_matrix(&dir, radii), kz)
                }
            }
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
    exact_against_clarabel(5, None);
}

#[test]
fn exact_1d_qp_matches_clarabel_on_ellipses() {
    exact_against_clarabel(6, Some([8.0, 2.5]));
}

/// 10,000 random instances (seed `seed`, shape `ellipse` as in [`random_instance`]): the exact
/// interval's verdict and projection agree with Clarabel's.
fn exact_against_clarabel(seed: u64, ellipse: Option<[f64; 2]>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let total = 10_000;
    let (mut skipped, mut feasible, mut infeasible) = (0, 0, 0);
    for i in 0..total {
        let (terms, alpha, lo, hi, u_nom) = random_instance(&mut rng, ellipse);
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
