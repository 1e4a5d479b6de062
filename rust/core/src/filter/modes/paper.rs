//! Mode `paper`: the paper's Algorithm 1 as printed. The α applied at a step is
//! max(ᾱ, the largest α_feasible predicted at the previous step); after deciding, the rule
//! predicts the next state and keeps its α_feasible for the next step.

use super::{Context, Rule};
use crate::filter::call::FilterStep;

#[derive(Debug, Clone, Copy, serde::Serialize, serde::Deserialize)]
pub struct Paper {
    /// The largest α_feasible that Algorithm 1 predicted for this step (−∞: none).
    next_fea: f64,
}

impl Default for Paper {
    fn default() -> Self {
        Paper {
            next_fea: f64::NEG_INFINITY,
        }
    }
}

impl Rule for Paper {
    fn decide(&mut self, ctx: &Context<'_>) -> FilterStep {
        // The prediction made at the previous step, against this step's ᾱ.
        let step = ctx.cbf_qp(ctx.alpha_nominal.max(self.next_fea));
        self.next_fea = predict_alpha(ctx, step.u);
        step
    }
}

/// Algorithm 1's prediction: the next state by forward kinematics (the ego with the applied u,
/// the others with their known or predicted acceleration, zero by default; no noise), each
/// vehicle's α_feasible there with the effective bounds at the predicted speed, and
/// max_m α_feasible (−∞ without one). Vehicles with predicted h ≤ 0 have no boundary value and
/// are skipped, as the paper does not treat them.
fn predict_alpha(ctx: &Context<'_>, u: f64) -> f64 {
    let ego = ctx.ego_after(u);
    let dir = &ctx.input.dir;
    let (lo, hi) = ctx.cfg.effective_bounds(ego.vel.dot(dir));
    let mut next = f64::NEG_INFINITY;
    for i in 0..ctx.input.others.len() {
        let m = ctx.other_after(i);
        let (fea, _) = ctx.pair_term(&ego, dir, &m).boundary_alphas(lo, hi);
        if fea.is_finite() {
            next = next.max(fea);
        }
    }
    next
}
