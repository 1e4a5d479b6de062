//! Pairwise probabilistic CBF terms (the paper's Theorem 1, with the corrections of docs/design.md).
//!
//! For the ego e and another vehicle m, with Δx = p_e − p_m, Δv = v_e − v_m − u_m·Δt,
//! Δε ~ N(μ, S), μ = ε̂_e − ε̂_m, S = Σ_e + Σ_m and z = Φ⁻¹(η), the condition
//! Pr(2Δxᵀ(Δv + a·t_e·Δt + Δε) + α·h ≥ 0) ≥ η is equivalent to
//! A·a ≤ α·h − T with A = −2·Δt·Δxᵀt_e and T = −2·Δxᵀ(Δv + μ) + k·z·√(ΔxᵀSΔx).
//! The exact factor is k = 2 (the standard deviation of 2Δxᵀ Δε is 2√(ΔxᵀSΔx));
//! the paper prints k = 1.

use nalgebra::{Matrix2, Vector2};

pub type Vec2 = Vector2<f64>;
pub type Mat2 = Matrix2<f64>;

/// The state of one vehicle as the filter sees it (world frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Agent {
    pub pos: Vec2,
    pub vel: Vec2,
    /// Mean ε̂ of the velocity disturbance.
    pub noise_mean: Vec2,
    /// Covariance Σ of the velocity disturbance (symmetric PSD).
    pub noise_cov: Mat2,
    /// Known or predicted acceleration u_m (world frame); zero is the paper's assumption.
    /// Ignored for the ego, whose acceleration is the filter's decision variable.
    pub acc: Vec2,
}

impl Agent {
    pub fn new(pos: Vec2, vel: Vec2) -> Self {
        Agent {
            pos,
            vel,
            noise_mean: Vec2::zeros(),
            noise_cov: Mat2::zeros(),
            acc: Vec2::zeros(),
        }
    }

    /// One step ahead under the mean dynamics with the velocity change `dv` over the step:
    /// v⁺ = v + dv, p⁺ = p + v⁺·Δt (no noise, no speed limits).
    #[inline]
    pub fn after(&self, dv: Vec2, dt: f64) -> Agent {
        let mut a = *self;
        a.vel += dv;
        a.pos += a.vel * dt;
        a
    }
}

/// The terms of one pairwise constraint A·a ≤ α·h − T, and the paper's boundary values.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PairTerm {
    /// A_em (the coefficient of the scalar acceleration a along t_e).
    pub a: f64,
    /// T_m, so that b_em(α) = α·h − T.
    pub t: f64,
    /// h_em = ‖Δx‖² − R_safe².
    pub h: f64,
    /// Centre distance ‖Δx‖.
    pub dist: f64,
}

impl PairTerm {
    /// b_em at a given α.
    #[inline]
    pub fn b(&self, alpha: f64) -> f64 {
        alpha * self.h - self.t
    }

    /// The paper's (α_feasible, α_active) for this vehicle alone against the bounds [lo, hi]
    /// (M = A/h, N = T/h). NaN when h ≤ 0, where no boundary value exists.
    #[inline]
    pub fn boundary_alphas(&self, lo: f64, hi: f64) -> (f64, f64) {
        if self.h <= 0.0 {
            return (f64::NAN, f64::NAN);
        }
        let (m, n) = (self.a / self.h, self.t / self.h);
        if self.a >= 0.0 {
            (m * lo + n, m * hi + n)
        } else {
            (m * hi + n, m * lo + n)
        }
    }
}

/// Computes the pairwise term for ego `e` moving along the unit direction `dir` and vehicle `m`.
/// `kz` is k·Φ⁻¹(η).
#[inline]
pub fn pair_term(e: &Agent, dir: &Vec2, m: &Agent, dt: f64, r_safe: f64, kz: f64) -> PairTerm {
    let dx = e.pos - m.pos;
    // The ego's own acceleration is the decision variable; the other's enters as Δv − u_m·Δt.
    let dv = e.vel - m.vel - m.acc * dt;
    let mu = e.noise_mean - m.noise_mean;
    let s = e.noise_cov + m.noise_cov;
    let q = dx.dot(&(s * dx)).max(0.0);
    let d2 = dx.norm_squared();
    PairTerm {
        a: -2.0 * dt * dx.dot(dir),
        t: -2.0 * dx.dot(&(dv + mu)) + kz * q.sqrt(),
        h: d2 - r_safe * r_safe,
        dist: d2.sqrt(),
    }
}

/// The cost of an acceleration before the filter (`cost_nominal`): 1.0 when the ego's
/// acceleration `acc` (world frame; ū clipped to the bounds), applied for one step, breaks the
/// filter's condition at `alpha` against some vehicle (its chance constraint
/// −2Δt·Δxᵀacc ≤ α·h − T of `terms` fails, or the ego is within R_safe of it already, h ≤ 0),
/// or the mean one-step prediction (the others with their known accelerations) puts the ego
/// within `r_safe` of it; else 0.0. `terms[i]` belongs to `others[i]`.
pub fn nominal_cost(
    ego: &Agent,
    others: &[Agent],
    terms: &[PairTerm],
    acc: Vec2,
    alpha: f64,
    dt: f64,
    r_safe: f64,
) -> f64 {
    let e_pos = ego.after(acc * dt, dt).pos;
    let breaks = others.iter().zip(terms).any(|(m, t)| {
        let dx = ego.pos - m.pos;
        let m_pos = m.after(m.acc * dt, dt).pos;
        t.h <= 0.0 || -2.0 * dt * dx.dot(&acc) > t.b(alpha) || (e_pos - m_pos).norm() < r_safe
    });
    if breaks {
        1.0
    } else {
        0.0
    }
}
