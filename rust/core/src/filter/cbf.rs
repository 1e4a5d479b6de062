//! Pairwise probabilistic CBF terms (the paper's Theorem 1, with the corrections of docs/design.md).
//!
//! For the ego e and another vehicle m, with Δx = p_e − p_m, Δv = v_e − v_m − u_m·Δt,
//! Δε ~ N(μ, S), μ = ε̂_e − ε̂_m, S = Σ_e + Σ_m and z = Φ⁻¹(η), the condition
//! Pr(2Δxᵀ(Δv + a·t_e·Δt + Δε) + α·h ≥ 0) ≥ η is equivalent to
//! A·a ≤ α·h − T with A = −2·Δt·Δxᵀt_e and T = −2·Δxᵀ(Δv + μ) + k·z·√(ΔxᵀSΔx).
//! The exact factor is k = 2 (the standard deviation of 2Δxᵀ Δε is 2√(ΔxᵀSΔx));
//! the paper prints k = 1.
//!
//! The lane-aware safe set (`safe_set = "ellipse"`) replaces ‖Δx‖² − R_safe² with
//! h = ΔxᵀQΔx − 1, Q = t_e t_eᵀ/r_lon² + n_e n_eᵀ/r_lat², Q held fixed over the step (the
//! ego's heading changes slowly): ḣ = 2ΔxᵀQ(Δv + a·t_e·Δt + Δε), so A = −2·Δt·ΔxᵀQt_e and
//! T = −2·ΔxᵀQ(Δv + μ) + k·z·√(ΔxᵀQSQΔx) (docs/design.md, "The lane-aware safe set").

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
    /// h_em = ‖Δx‖² − R_safe² (circle) or ΔxᵀQΔx − 1 (ellipse).
    pub h: f64,
    /// ½‖∇h‖, the weight of least violation (each violation an acceleration): the centre
    /// distance ‖Δx‖ for the circle, ‖QΔx‖ for the ellipse.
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

/// The safe set of one call ([`FilterConfig::shape`](super::FilterConfig::shape)): the circle
/// of radius R_safe, or the ellipse's matrix Q (fixed over the step, in the ego's frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Shape {
    Circle(f64),
    Ellipse(Mat2),
}

impl Shape {
    /// The pairwise term of ego `e` moving along `dir` against `m` ([`pair_term`] or
    /// [`pair_term_ellipse`]).
    #[inline]
    pub fn term(&self, e: &Agent, dir: &Vec2, m: &Agent, dt: f64, kz: f64) -> PairTerm {
        match self {
            Shape::Circle(r_safe) => pair_term(e, dir, m, dt, *r_safe, kz),
            Shape::Ellipse(q) => pair_term_ellipse(e, dir, m, dt, q, kz),
        }
    }

    /// ½∇h at Δx = `dx`: Δx (circle), QΔx (ellipse); the row of the ego's acceleration in the
    /// constraint is −2Δt times it.
    #[inline]
    pub fn normal(&self, dx: Vec2) -> Vec2 {
        match self {
            Shape::Circle(_) => dx,
            Shape::Ellipse(q) => q * dx,
        }
    }

    /// Whether Δx = `dx` lies strictly inside the set's boundary (h < 0): ‖Δx‖ < R_safe, or
    /// ΔxᵀQΔx < 1.
    #[inline]
    pub fn inside(&self, dx: Vec2) -> bool {
        match self {
            Shape::Circle(r_safe) => dx.norm() < *r_safe,
            Shape::Ellipse(q) => dx.dot(&(q * dx)) < 1.0,
        }
    }
}

/// Q = t tᵀ/r_lon² + n nᵀ/r_lat² for the unit direction `dir` = t (n ⟂ t), `radii` =
/// [r_lon, r_lat].
pub fn ellipse_matrix(dir: &Vec2, [r_lon, r_lat]: [f64; 2]) -> Mat2 {
    let n = Vec2::new(-dir.y, dir.x);
    dir * dir.transpose() / (r_lon * r_lon) + n * n.transpose() / (r_lat * r_lat)
}

/// What both shapes' terms read of a pair: Δx, Δv (with the other's known acceleration), μ and S.
#[inline]
fn relative(e: &Agent, m: &Agent, dt: f64) -> (Vec2, Vec2, Vec2, Mat2) {
    let dx = e.pos - m.pos;
    // The ego's own acceleration is the decision variable; the other's enters as Δv − u_m·Δt.
    let dv = e.vel - m.vel - m.acc * dt;
    let mu = e.noise_mean - m.noise_mean;
    let s = e.noise_cov + m.noise_cov;
    (dx, dv, mu, s)
}

/// Computes the pairwise term for ego `e` moving along the unit direction `dir` and vehicle `m`.
/// `kz` is k·Φ⁻¹(η).
#[inline]
pub fn pair_term(e: &Agent, dir: &Vec2, m: &Agent, dt: f64, r_safe: f64, kz: f64) -> PairTerm {
    let (dx, dv, mu, s) = relative(e, m, dt);
    let q = dx.dot(&(s * dx)).max(0.0);
    let d2 = dx.norm_squared();
    PairTerm {
        a: -2.0 * dt * dx.dot(dir),
        t: -2.0 * dx.dot(&(dv + mu)) + kz * q.sqrt(),
        h: d2 - r_safe * r_safe,
        dist: d2.sqrt(),
    }
}

/// The pairwise term of the elliptic safe set with matrix `q` (symmetric, positive definite,
/// held fixed over the step): `pair_term` with Δx replaced by QΔx in A, T and the chance term's
/// variance ΔxᵀQSQΔx, and h = ΔxᵀQΔx − 1. With Q = I/R², every value is the circle's / R².
#[inline]
pub fn pair_term_ellipse(e: &Agent, dir: &Vec2, m: &Agent, dt: f64, q: &Mat2, kz: f64) -> PairTerm {
    let (dx, dv, mu, s) = relative(e, m, dt);
    let g = q * dx;
    let var = g.dot(&(s * g)).max(0.0);
    PairTerm {
        a: -2.0 * dt * g.dot(dir),
        t: -2.0 * g.dot(&(dv + mu)) + kz * var.sqrt(),
        h: dx.dot(&g) - 1.0,
        dist: g.norm(),
    }
}

/// The cost of an acceleration before the filter (`cost_nominal`): 1.0 when the ego's
/// acceleration `acc` (world frame; ū clipped to the bounds), applied for one step, breaks the
/// filter's condition at `alpha` against some vehicle (its chance constraint
/// −2Δt·(½∇h)ᵀacc ≤ α·h − T of `terms` fails, or the ego is inside the safe set's boundary
/// already, h ≤ 0), or the mean one-step prediction (the others with their known accelerations)
/// puts the ego inside it (`shape`: within R_safe, or inside the ellipse, Q held fixed); else
/// 0.0. `terms[i]` belongs to `others[i]`.
pub fn nominal_cost(
    ego: &Agent,
    others: &[Agent],
    terms: &[PairTerm],
    acc: Vec2,
    alpha: f64,
    dt: f64,
    shape: &Shape,
) -> f64 {
    let e_pos = ego.after(acc * dt, dt).pos;
    let breaks = others.iter().zip(terms).any(|(m, t)| {
        let dx = ego.pos - m.pos;
        let m_pos = m.after(m.acc * dt, dt).pos;
        t.h <= 0.0
            || -2.0 * dt * shape.normal(dx).dot(&acc) > t.b(alpha)
            || shape.inside(e_pos - m_pos)
    });
    if breaks {
        1.0
    } else {
        0.0
    }
}
