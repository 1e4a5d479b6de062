//! Helpers shared by the filter tests: constants of the hand-derived cases, agents, tolerances.
//! Expected numbers are derived by hand in the tests' comments; nothing here re-implements the
//! code under test.
#![allow(dead_code)] // each test file uses some of them

use safemerge_core::{Agent, FilterConfig, FilterInput, FilterMode, SafetyFilter, Vec2};
use statrs::distribution::{ContinuousCDF, Normal};

pub const DT: f64 = 0.1;
pub const R: f64 = 8.0;
pub const LO: f64 = -5.0;
pub const HI: f64 = 3.0;

pub fn z99() -> f64 {
    Normal::standard().inverse_cdf(0.99)
}

pub fn agent(px: f64, py: f64, vx: f64, vy: f64) -> Agent {
    Agent::new(Vec2::new(px, py), Vec2::new(vx, vy))
}

#[track_caller]
pub fn close(got: f64, want: f64, rel: f64, what: &str) {
    let tol = rel * (1.0 + want.abs());
    assert!(
        (got - want).abs() <= tol,
        "{what}: got {got}, want {want} (tol {tol})"
    );
}

#[track_caller]
pub fn close_pair(got: (f64, f64), want: (f64, f64), what: &str) {
    close(got.0, want.0, 1e-12, &format!("{what} (α_feasible)"));
    close(got.1, want.1, 1e-12, &format!("{what} (α_active)"));
}

pub fn filter_with(mode: FilterMode, alpha: f64) -> SafetyFilter {
    SafetyFilter::new(FilterConfig {
        mode,
        alpha,
        ..Default::default()
    })
    .unwrap()
}

/// A filter input without a per-call ᾱ and without routes.
pub fn input<'a>(
    ego: &'a Agent,
    dir: Vec2,
    others: &'a [Agent],
    u_nominal: f64,
) -> FilterInput<'a> {
    FilterInput::new(ego, dir, others, u_nominal)
}
