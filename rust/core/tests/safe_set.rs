//! The lane-aware (elliptic) safe set, `safe_set = "ellipse"`: hand-derived terms, the filter
//! beside a car one lane over, the circle as the ellipse with equal radii (every mode with a
//! one-step form, 1-D and planar, proptest), and bad settings.

mod common;

use common::*;
use proptest::prelude::*;
use safemerge_core::filter::cbf::{ellipse_matrix, pair_term, pair_term_ellipse};
use safemerge_core::filter::FilterStep;
use safemerge_core::{
    Agent, FilterConfig, FilterMode, FilterOverrides, Mat2, SafeSet, SafetyFilter, Scenario, Vec2,
};

const RADII: [f64; 2] = [8.0, 2.5];

fn ellipse_cfg(mode: FilterMode, radii: [f64; 2]) -> FilterConfig {
    FilterConfig {
        mode,
        safe_set: SafeSet::Ellipse,
        safe_radii: radii,
        ..Default::default()
    }
}

// ---------------------------------------------------------------------------------------------
// Hand-derived terms.
// ---------------------------------------------------------------------------------------------

#[test]
fn a_car_one_lane_over_is_unsafe_under_the_circle_and_safe_under_the_ellipse() {
    // Ego at the origin along x̂, a car abreast 3.2 m to its left, both at 20 m/s, S = 0.05·I.
    let e = agent(0.0, 0.0, 20.0, 0.0);
    let mut m = agent(0.0, 3.2, 20.0, 0.0);
    m.noise_cov = Mat2::identity() * 0.05;
    let kz = 2.0 * z99();
    let circle = pair_term(&e, &Vec2::x(), &m, DT, R, kz);
    // 3.2² − 8² = 10.24 − 64.
    close(circle.h, -53.76, 1e-12, "circle h");
    let q = ellipse_matrix(&Vec2::x(), RADII);
    let p = pair_term_ellipse(&e, &Vec2::x(), &m, DT, &q, kz);
    // Δx = (0, −3.2): ΔxᵀQΔx − 1 = 3.2²/2.5² − 1 = 1.6384 − 1; QΔx = (0, −3.2/6.25) = (0, −0.512).
    close(p.h, 0.6384, 1e-12, "ellipse h");
    assert!(p.h > 0.0);
    // A = −2Δt·(QΔx)·x̂ = 0 (abreast); Δv = 0, μ = 0, so T is the chance term alone:
    // k·z·√(ΔxᵀQSQΔx) = k·z·0.512·√0.05.
    assert_eq!(p.a, 0.0);
    close(p.t, kz * 0.512 * 0.05_f64.sqrt(), 1e-12, "ellipse T");
    close(p.dist, 0.512, 1e-12, "ellipse ½‖∇h‖");
}

#[test]
fn a_car_ahead_at_seven_metres_is_unsafe_under_both() {
    let e = agent(0.0, 0.0, 20.0, 0.0);
    let m = agent(7.0, 0.0, 20.0, 0.0);
    let circle = pair_term(&e, &Vec2::x(), &m, DT, R, 2.0 * z99());
    close(circle.h, 49.0 - 64.0, 1e-12, "circle h");
    let q = ellipse_matrix(&Vec2::x(), RADII);
    let p = pair_term_ellipse(&e, &Vec2::x(), &m, DT, &q, 2.0 * z99());
    // 7²/8² − 1 = −0.234375.
    close(p.h, -0.234375, 1e-12, "ellipse h");
    // Δx = (−7, 0): A = −2·0.1·(−7/64) = 0.021875.
    close(p.a, 0.021875, 1e-12, "ellipse A");
}

#[test]
fn ellipse_terms_on_an_oblique_lane_with_relative_speed_and_noise() {
    // t = (0.6, 0.8), n = (−0.8, 0.6); Δx = 6t + 2n, Δv = 2t − 1n, S = σ²I with σ² = 0.3.
    let (t, n) = (Vec2::new(0.6, 0.8), Vec2::new(-0.8, 0.6));
    let mut e = Agent::new(6.0 * t + 2.0 * n, 20.0 * t);
    e.noise_cov = Mat2::identity() * 0.1;
    let mut m = Agent::new(Vec2::zeros(), 18.0 * t + n);
    m.noise_cov = Mat2::identity() * 0.2;
    let kz = 2.0 * z99();
    let q = ellipse_matrix(&t, RADII);
    let p = pair_term_ellipse(&e, &t, &m, DT, &q, kz);
    // h = 36/64 + 4/6.25 − 1 = 0.5625 + 0.64 − 1.
    close(p.h, 0.2025, 1e-12, "h");
    // A = −2Δt·6/64.
    close(p.a, -0.01875, 1e-12, "A");
    // ΔxᵀQΔv = 6·2/64 − 2/6.25 = −0.1325; ΔxᵀQSQΔx = 0.3·(36/64² + 4/6.25²).
    let var: f64 = 0.3 * (36.0 / 4096.0 + 4.0 / 39.0625);
    close(p.t, 0.265 + kz * var.sqrt(), 1e-12, "T");
}

// ---------------------------------------------------------------------------------------------
// The filter beside a car one lane over.
// ---------------------------------------------------------------------------------------------

#[test]
fn the_ellipse_lets_the_ego_pass_a_car_one_lane_over_where_the_circle_brakes() {
    // A car 3 m ahead on the next lane (3.2 m over), same speed; ū = 2 (pass it).
    let e = agent(0.0, 0.0, 20.0, 0.0);
    let others = [agent(3.0, 3.2, 20.0, 0.0)];
    for mode in [FilterMode::Fixed, FilterMode::Paper, FilterMode::Adaptive] {
        let mut circle = filter_with(mode, 1.0);
        let c = circle.filter(&input(&e, Vec2::x(), &others, 2.0));
        assert!(circle.terms()[0].h < 0.0);
        assert!(
            !c.feasible && c.u < 0.0,
            "{mode:?}: the circle brakes: {c:?}"
        );
        assert_eq!(c.cost_nominal, 1.0);
        let mut flt = SafetyFilter::new(ellipse_cfg(mode, RADII)).unwrap();
        let s = flt.filter(&input(&e, Vec2::x(), &others, 2.0));
        // h = 9/64 + 1.6384 − 1 > 0, and A·2 ≤ α·h: ū passes.
        close(flt.terms()[0].h, 9.0 / 64.0 + 0.6384, 1e-12, "h");
        assert!(s.feasible && !s.active && s.u == 2.0, "{mode:?}: {s:?}");
        assert_eq!(s.cost_nominal, 0.0);
    }
    // The planar form: the ellipse along the heading (ego_vel's direction) passes ū too.
    let mut flt = SafetyFilter::new(ellipse_cfg(FilterMode::Adaptive, RADII)).unwrap();
    let s = flt
        .filter_planar(&e, &others, Vec2::new(2.0, 0.0), None)
        .unwrap();
    assert!(
        s.feasible && (s.u - Vec2::new(2.0, 0.0)).norm() < 1e-5,
        "{s:?}"
    );
    let mut circle = filter_with(FilterMode::Adaptive, 1.0);
    let c = circle
        .filter_planar(&e, &others, Vec2::new(2.0, 0.0), None)
        .unwrap();
    assert!(!c.feasible && c.u.x < 0.0, "{c:?}");
}

#[test]
fn cost_nominal_uses_the_ellipse() {
    // Abreast 3.2 m over (h = 0.6384 > 0, QΔx = (0, −0.512)), ū = 0, ᾱ = 1, no noise; the
    // other drifts toward the ego at w m/s: Δv = (0, w), T = −2·(QΔx)·Δv = 1.024·w.
    let e = agent(0.0, 0.0, 20.0, 0.0);
    let cost = |w: f64, set: SafeSet| {
        let mut flt = SafetyFilter::new(FilterConfig {
            mode: FilterMode::None,
            safe_set: set,
            ..Default::default()
        })
        .unwrap();
        let others = [agent(0.0, 3.2, 20.0, -w)];
        flt.filter(&input(&e, Vec2::x(), &others, 0.0)).cost_nominal
    };
    // w = 8: T = 8.192 > α·h, and after the step Δx = (0, −2.4), inside (2.4 < 2.5).
    assert_eq!(cost(8.0, SafeSet::Ellipse), 1.0);
    // w = 1: T = 1.024 > 0.6384 breaks the condition (Δx = (0, −3.1) after the step, outside).
    assert_eq!(cost(1.0, SafeSet::Ellipse), 1.0);
    // w = 0.5: T = 0.512 ≤ 0.6384, and Δx = (0, −3.15) after the step: no cost.
    assert_eq!(cost(0.5, SafeSet::Ellipse), 0.0);
    // The circle: inside R_safe already (h < 0) in every case.
    assert_eq!(cost(0.5, SafeSet::Circle), 1.0);
}

// ---------------------------------------------------------------------------------------------
// The circle is the ellipse with r_lon = r_lat = R_safe.
// ---------------------------------------------------------------------------------------------

/// Another vehicle: position, velocity, the Cholesky factor of its covariance, its noise mean.
type Other = ((f64, f64), (f64, f64), (f64, f64, f64), (f64, f64));

#[derive(Debug, Clone)]
struct Scene {
    ego_vel: (f64, f64),
    phi: f64,
    others: Vec<Other>,
    u_nom: (f64, f64),
    alpha: f64,
}

fn arb_scene() -> impl Strategy<Value = Scene> {
    let other = (
        (4.0f64..60.0, 0.0f64..std::f64::consts::TAU),
        (-30.0f64..30.0, -3.0f64..3.0),
        (0.0f64..1.2, -0.8f64..0.8, 0.0f64..1.2),
        (-0.5f64..0.5, -0.5f64..0.5),
    );
    (
        (0.5f64..35.0, -2.0f64..2.0),
        -0.5f64..0.5,
        prop::collection::vec(other, 1..5),
        (-8.0f64..8.0, -3.0f64..3.0),
        0.0f64..3.0,
    )
        .prop_map(|(ego_vel, phi, others, u_nom, alpha)| Scene {
            ego_vel,
            phi,
            others: others
                .into_iter()
                .map(|((r, th), v, l, mu)| ((r * th.cos(), r * th.sin()), v, l, mu))
                .collect(),
            u_nom,
            alpha,
        })
}

fn scene_agents(s: &Scene) -> (Agent, Vec<Agent>) {
    let mut e = agent(0.0, 0.0, s.ego_vel.0, s.ego_vel.1);
    e.noise_cov = Mat2::new(0.1, 0.02, 0.02, 0.05);
    let others = s
        .others
        .iter()
        .map(|&(p, v, l, mu)| {
            let mut m = agent(p.0, p.1, v.0, v.1);
            let l = Mat2::new(l.0, 0.0, l.1, l.2);
            m.noise_cov = l * l.transpose();
            m.noise_mean = Vec2::new(mu.0, mu.1);
            m
        })
        .collect();
    (e, others)
}

#[track_caller]
fn same_step<U: Copy + std::fmt::Debug>(
    c: &safemerge_core::filter::Step<U>,
    e: &safemerge_core::filter::Step<U>,
    u_diff: f64,
    u_scale: f64,
) {
    let what = format!("circle {c:?}\nellipse {e:?}");
    assert!(u_diff <= 1e-6 * (1.0 + u_scale), "u: {what}");
    assert_eq!(c.feasible, e.feasible, "feasible: {what}");
    assert_eq!(c.alpha_min.is_finite(), e.alpha_min.is_finite(), "{what}");
    if c.alpha_min.is_finite() {
        close(e.alpha_min, c.alpha_min, 1e-7, &format!("α*: {what}"));
    }
    close(e.alpha, c.alpha, 1e-7, &format!("α: {what}"));
    // At α = α* the set is a single point, on which ū clipped may lie: there the verdict of
    // cost_nominal is a tie that rounding decides.
    if c.alpha != c.alpha_min {
        assert_eq!(c.cost_nominal, e.cost_nominal, "cost_nominal: {what}");
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn the_ellipse_with_equal_radii_is_the_circle(s in arb_scene()) {
        let (e, others) = scene_agents(&s);
        let dir = Vec2::new(s.phi.cos(), s.phi.sin());
        for mode in [FilterMode::Fixed, FilterMode::Paper, FilterMode::Adaptive] {
            let mut circle = filter_with(mode, s.alpha);
            let mut ellipse = SafetyFilter::new(FilterConfig { alpha: s.alpha, ..ellipse_cfg(mode, [R, R]) }).unwrap();
            // Two calls, so that `paper` also applies the α it predicted at the first.
            for _ in 0..2 {
                let c: FilterStep = circle.filter(&input(&e, dir, &others, s.u_nom.0));
                let x: FilterStep = ellipse.filter(&input(&e, dir, &others, s.u_nom.0));
                // Every term is the circle's / R².
                for (tc, te) in circle.terms().iter().zip(ellipse.terms()) {
                    close(te.h * R * R, tc.h, 1e-12, "h·R²");
                    close(te.a * R * R, tc.a, 1e-12, "A·R²");
                    close(te.t * R * R, tc.t, 1e-12, "T·R²");
                }
                same_step(&c, &x, (c.u - x.u).abs(), c.u.abs());
            }
        }
        for mode in [FilterMode::Fixed, FilterMode::Adaptive] {
            let mut circle = filter_with(mode, s.alpha);
            let mut ellipse = SafetyFilter::new(FilterConfig { alpha: s.alpha, ..ellipse_cfg(mode, [R, R]) }).unwrap();
            let u_nom = Vec2::new(s.u_nom.0, s.u_nom.1);
            let c = circle.filter_planar(&e, &others, u_nom, None).unwrap();
            let x = ellipse.filter_planar(&e, &others, u_nom, None).unwrap();
            // Clarabel and the bisection of α* on scaled rows: agreement to their tolerances.
            same_step(&c, &x, (c.u - x.u).norm() / 10.0, c.u.norm());
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Bad settings: each an error naming the field and the value; nothing is changed.
// ---------------------------------------------------------------------------------------------

#[test]
fn bad_safe_settings_are_refused_naming_the_field_and_the_value() {
    let base = FilterConfig::default();
    for (over, field, value) in [
        (
            FilterOverrides {
                safe_radii: Some([0.0, 2.5]),
                ..Default::default()
            },
            "safe_radii",
            "[0, 2.5]",
        ),
        (
            FilterOverrides {
                safe_radii: Some([8.0, -1.0]),
                ..Default::default()
            },
            "safe_radii",
            "[8, -1]",
        ),
        (
            FilterOverrides {
                safe_radii: Some([f64::NAN, 2.5]),
                ..Default::default()
            },
            "safe_radii",
            "[NaN, 2.5]",
        ),
        (
            FilterOverrides {
                safe_radii: Some([8.0, f64::INFINITY]),
                ..Default::default()
            },
            "safe_radii",
            "[8, inf]",
        ),
        (
            FilterOverrides {
                safe_set: Some("square".into()),
                ..Default::default()
            },
            "safe_set",
            "\"square\"",
        ),
        (
            FilterOverrides {
                mode: Some("backup".into()),
                safe_set: Some("ellipse".into()),
                ..Default::default()
            },
            "safe_set",
            "\"ellipse\" with mode = \"backup\"",
        ),
    ] {
        let e = over.apply(base).unwrap_err().to_string();
        let want = format!("invalid value for `{field}`: {value}");
        assert!(e.starts_with(&want), "{e}\nwant {want}");
    }
    // Backup + ellipse names both settings, and SafetyFilter::new refuses it too.
    let e = SafetyFilter::new(ellipse_cfg(FilterMode::Backup, RADII))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("safe_set") && e.contains("mode") && e.contains("backup"),
        "{e}"
    );
    // The circle and another mode are both fine; the radii are checked whatever the shape.
    assert!(SafetyFilter::new(ellipse_cfg(FilterMode::Adaptive, RADII)).is_ok());
    assert!(SafetyFilter::new(FilterConfig {
        mode: FilterMode::Backup,
        ..Default::default()
    })
    .is_ok());
    let e = SafetyFilter::new(FilterConfig {
        safe_radii: [8.0, 0.0],
        ..Default::default()
    })
    .unwrap_err()
    .to_string();
    assert!(e.starts_with("invalid value for `safe_radii`"), "{e}");
}

#[test]
fn scenario_files_take_the_safe_set_and_refuse_bad_ones() {
    let s =
        Scenario::from_toml("[filter]\nsafe_set = \"ellipse\"\nsafe_radii = [7.0, 2.0]\n").unwrap();
    assert_eq!(
        (s.filter.safe_set, s.filter.safe_radii),
        (SafeSet::Ellipse, [7.0, 2.0])
    );
    // The default is the circle, with the documented radii.
    let d = Scenario::from_toml("").unwrap();
    assert_eq!(
        (d.filter.safe_set, d.filter.safe_radii),
        (SafeSet::Circle, RADII)
    );
    for (text, field) in [
        ("[filter]\nsafe_radii = [8.0]\n", "safe_radii"),
        ("[filter]\nsafe_radii = [8.0, 2.5, 1.0]\n", "safe_radii"),
        ("[filter]\nsafe_radii = [8.0, 0.0]\n", "safe_radii"),
        ("[filter]\nsafe_set = \"oval\"\n", "safe_set"),
        (
            "[filter]\nmode = \"backup\"\nsafe_set = \"ellipse\"\n",
            "safe_set",
        ),
    ] {
        let e = Scenario::from_toml(text).unwrap_err().to_string();
        assert!(e.contains(field), "{text}: {e}");
    }
}

#[test]
fn the_planar_ellipse_refuses_a_standing_ego_and_keeps_its_state() {
    let mut flt = SafetyFilter::new(ellipse_cfg(FilterMode::Adaptive, RADII)).unwrap();
    let others = [agent(3.0, 3.2, 20.0, 0.0)];
    let moving = agent(0.0, 0.0, 20.0, 0.0);
    flt.filter_planar(&moving, &others, Vec2::new(2.0, 0.0), None)
        .unwrap();
    let (terms, bounds) = (flt.terms().to_vec(), flt.bounds());
    let standing = agent(0.0, 0.0, 0.0, 0.0);
    let e = flt
        .filter_planar(&standing, &[agent(1.0, 1.0, 0.0, 0.0)], Vec2::zeros(), None)
        .unwrap_err()
        .to_string();
    assert!(e.starts_with("invalid value for `ego_vel`: [0, 0]"), "{e}");
    assert!(e.contains("safe_set"), "{e}");
    assert_eq!((flt.terms(), flt.bounds()), (&terms[..], bounds));
}
