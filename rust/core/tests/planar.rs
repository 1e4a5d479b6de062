//! The planar filter: α* against the closed form for one vehicle, the exact feasibility check against Clarabel, no α at all.

mod common;

use common::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use safemerge_core::filter::qp::{solve_clarabel, QpOutcome, QpProblem};
use safemerge_core::{FilterInput, FilterMode, Mat2, Vec2};

// ---------------------------------------------------------------------------------------------
// The planar filter against the closed form for one vehicle.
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

/// The exact planar feasibility check against Clarabel on random 2-D instances: the same verdict
/// wherever the instance is not within 1e-6 of the boundary (measured by shrinking and growing
/// every right-hand side by 1e-6 and requiring Clarabel to agree on both).
#[test]
fn planar_feasibility_matches_clarabel() {
    use safemerge_core::filter::qp::planar_feasible;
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
        routes: None,
        others_bounds: None,
        others_id: safemerge_core::Ids::Unknown,
    });
    assert!(!one_d.feasible && one_d.alpha_min.is_infinite());
}
