//! The planar form of the filter (u ∈ R², per-axis bounds [U_min, U_max]; the paper's Theorem 1
//! before the 1-D reduction): the QP is solved by Clarabel and α* found by bisection on the
//! monotone feasibility, each step checked exactly by [`qp::planar_feasible`]. Speed limits are
//! not applied (they are defined along a lane). The ellipse (`safe_set = "ellipse"`) is aligned
//! with the ego's heading, its velocity's direction. Not a hot path.

use super::call::PlanarStep;
use super::cbf::{nominal_cost, Agent, Vec2};
use super::config::{FilterConfig, FilterMode, InfeasibleMode, SafeSet};
use super::qp::{self, QpOutcome, QpProblem};
use super::safety::SafetyFilter;
use crate::error::{Error, Result};
use crate::names::one_of;

/// The modes with a planar form (the others are refused by [`SafetyFilter::filter_planar`]).
pub const PLANAR_MODES: [FilterMode; 3] =
    [FilterMode::None, FilterMode::Fixed, FilterMode::Adaptive];

impl SafetyFilter {
    /// The planar filter: `none` clips ū to the box, `fixed` uses α = ᾱ, `adaptive`
    /// α = max(ᾱ, α*); an empty set gets the planar least violation (or, with
    /// `infeasible = "nominal"`, ū clipped).
    pub fn filter_planar(
        &mut self,
        ego: &Agent,
        others: &[Agent],
        u_nominal: Vec2,
        alpha_nominal: Option<f64>,
    ) -> Result<PlanarStep> {
        let mode = self.cfg.mode;
        if !PLANAR_MODES.contains(&mode) {
            let names: Vec<&str> = PLANAR_MODES.iter().map(|m| m.name()).collect();
            return Err(Error::param(
                "mode",
                format!("{:?}", mode.name()),
                format!("{} for the planar form", one_of(&names)),
            ));
        }
        let shape = self.cfg.shape(&planar_heading(&self.cfg, ego)?);
        // Terms with dir = x̂ give T and h; A's x component. The row of u is −2Δt·(½∇h)ᵀ:
        // −2Δt·Δxᵀ (circle), −2Δt·(QΔx)ᵀ (ellipse).
        self.compute_terms(ego, &Vec2::x(), others, &shape);
        let dt = self.cfg.dt;
        let rows: Vec<[f64; 2]> = others
            .iter()
            .map(|m| {
                let d = shape.normal(ego.pos - m.pos);
                [-2.0 * dt * d.x, -2.0 * dt * d.y]
            })
            .collect();
        let alpha_nom = alpha_nominal.unwrap_or(self.cfg.alpha);
        let (lo, hi) = (self.cfg.u_min, self.cfg.u_max);
        self.bounds = (lo, hi);
        let clipped = Vec2::new(u_nominal.x.clamp(lo, hi), u_nominal.y.clamp(lo, hi));
        let terms = &self.terms;
        let problem = |alpha: f64| QpProblem {
            x_nom: vec![u_nominal.x, u_nominal.y],
            lo: vec![lo; 2],
            hi: vec![hi; 2],
            g_rows: rows.iter().map(|r| r.to_vec()).collect(),
            g: terms.iter().map(|t| t.b(alpha)).collect(),
        };
        let mut g = vec![0.0; rows.len()];
        let mut feasible_at = |alpha: f64| {
            for (gk, t) in g.iter_mut().zip(terms) {
                *gk = t.b(alpha);
            }
            qp::planar_feasible(&rows, &g, lo, hi)
        };
        let alpha_min = if terms.iter().any(|t| t.h <= 0.0) {
            f64::INFINITY
        } else {
            bisect_alpha_min(&mut feasible_at, alpha_nom)
        };
        let adaptive = mode == FilterMode::Adaptive;
        let alpha = if adaptive && alpha_min.is_finite() {
            alpha_nom.max(alpha_min)
        } else {
            alpha_nom
        };
        // As in the 1-D filter: no α at all (some h ≤ 0) is infeasible in adaptive mode.
        let no_alpha = adaptive && !alpha_min.is_finite();
        let feasible = !no_alpha && feasible_at(alpha);
        let nominal = !feasible && self.cfg.infeasible == InfeasibleMode::Nominal;
        let u = if mode == FilterMode::None || nominal {
            clipped
        } else {
            // At α = α* the set can be a single point, where an interior-point solver may not
            // converge; least violation then finds that point.
            match feasible.then(|| qp::solve_clarabel(&problem(alpha))) {
                Some(QpOutcome::Solved(x)) => Vec2::new(x[0].clamp(lo, hi), x[1].clamp(lo, hi)),
                _ => qp::planar_least_violation(&rows, terms, alpha, dt, lo, hi, u_nominal),
            }
        };
        #[allow(clippy::needless_update)] // fields added to `Step` default here
        let step = PlanarStep {
            u,
            alpha,
            alpha_min,
            active: (u - clipped).norm() > 1e-7,
            feasible,
            alpha_dt_exceeds: alpha * dt > 1.0,
            cost_nominal: nominal_cost(ego, others, terms, clipped, alpha, dt, &shape),
            ..PlanarStep::default()
        };
        Ok(step)
    }
}

/// The direction the planar form aligns the safe set with: the ego's heading (its velocity's
/// direction) for the ellipse, which needs a moving ego; x̂ for the circle, which has none.
fn planar_heading(cfg: &FilterConfig, ego: &Agent) -> Result<Vec2> {
    if cfg.safe_set == SafeSet::Circle {
        return Ok(Vec2::x());
    }
    let speed = ego.vel.norm();
    if speed.is_finite() && speed > 1e-9 {
        Ok(ego.vel / speed)
    } else {
        Err(Error::param(
            "ego_vel",
            format!("[{}, {}]", ego.vel.x, ego.vel.y),
            "a moving ego with safe_set = \"ellipse\" in the planar form (its heading aligns the ellipse)",
        ))
    }
}

/// The smallest α ≥ 0 with `feasible(α)`, for a monotone predicate; +∞ when even α = 1e12 fails.
pub fn bisect_alpha_min(mut feasible: impl FnMut(f64) -> bool, start: f64) -> f64 {
    if feasible(0.0) {
        return 0.0;
    }
    let mut hi = start.max(1.0);
    while !feasible(hi) {
        hi *= 4.0;
        if hi > 1e12 {
            return f64::INFINITY;
        }
    }
    let mut lo = 0.0;
    for _ in 0..200 {
        if hi - lo <= 1e-10 * (1.0 + hi) {
            break;
        }
        let mid = 0.5 * (lo + hi);
        if feasible(mid) {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    hi
}
