//! Mode `adaptive` (the default): the exact smallest feasible α* at the current state over all
//! vehicles together, α = max(ᾱ, α*).

use super::{Context, Rule};
use crate::filter::call::FilterStep;

#[derive(Debug, Clone, Copy, Default, serde::Serialize, serde::Deserialize)]
pub struct Adaptive;

impl Rule for Adaptive {
    fn decide(&mut self, ctx: &Context<'_>) -> FilterStep {
        let alpha = ctx.alpha_nominal;
        if ctx.alpha_min.is_finite() {
            ctx.cbf_qp(alpha.max(ctx.alpha_min))
        } else {
            // docs/design.md: when no α works (α* = ∞, some h ≤ 0) the step is infeasible and
            // gets the infeasible action, even if the set at ᾱ happens to be non-empty.
            ctx.step(ctx.infeasible_action(alpha), alpha, false)
        }
    }
}
