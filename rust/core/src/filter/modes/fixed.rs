//! Mode `fixed`: the traditional CBF-QP with α = ᾱ.

use super::{Context, Rule};
use crate::filter::call::FilterStep;

#[derive(Debug, Clone, Copy, Default, serde::Serialize, serde::Deserialize)]
pub struct Fixed;

impl Rule for Fixed {
    fn decide(&mut self, ctx: &Context<'_>) -> FilterStep {
        ctx.cbf_qp(ctx.alpha_nominal)
    }
}
