//! `SafetyFilter::filter` is finite and within its bounds on random and adversarial inputs, in every mode.

mod common;

use common::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use safemerge_core::{Agent, FilterConfig, FilterInput, FilterMode, Mat2, Vec2};

// ---------------------------------------------------------------------------------------------
// SafetyFilter::filter is finite and within bounds on random and adversarial inputs.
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
            routes: None,
            others_bounds: None,
            others_id: safemerge_core::Ids::Unknown,
        };
        let alpha_bar = alpha_nominal.unwrap_or(base.alpha);
        for &mode in FilterMode::ALL {
            let mut fresh = filter_with(mode, base.alpha);
            let s = fresh.filter(&inp);
            let (lo, hi) = fresh.bounds();
            let ctx = format!(
                "case {case}, mode {mode:?}: {s:?}, ego {ego:?}, others {others:?}, ū {u_nominal}"
            );
            assert!(s.u.is_finite(), "{ctx}");
            assert!(
                lo >= base.u_min && lo <= hi && hi <= base.u_max,
                "bounds {ctx}"
            );
            assert!(s.u >= lo && s.u <= hi, "u out of bounds {ctx}");
            assert!(!s.alpha.is_nan() && !s.alpha_min.is_nan(), "{ctx}");
            assert_eq!(fresh.terms().len(), others.len());
            match mode {
                FilterMode::None => assert_eq!(s.u, u_nominal.clamp(lo, hi), "{ctx}"),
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
        let (lo, hi) = paper_seq.bounds();
        assert!(
            s.u.is_finite() && s.u >= lo && s.u <= hi,
            "paper sequence, case {case}: {s:?}"
        );
    }
    assert!(inf_cases > 100, "too few infinite-α* cases: {inf_cases}");
}
