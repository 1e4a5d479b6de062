//! Mode `none`: ū clipped to the bounds, no safety. `feasible` reports whether the set at ᾱ is
//! non-empty (a diagnostic only).

use super::{Context, Rule};
use crate::filter::call::FilterStep;

#[derive(Debug, Clone, Copy, Default, serde::Serialize, serde::Deserialize)]
pub struct Clip;

impl Rule for Clip {
    fn decide(&mut self, ctx: &Context<'_>) -> FilterStep {
        let alpha = ctx.alpha_nominal;
        ctx.step(ctx.clipped(), alpha, ctx.interval(alpha).is_nonempty())
    }
}
