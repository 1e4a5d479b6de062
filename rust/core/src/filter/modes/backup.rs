//! Mode `backup`: the adaptive-α action, applied only if some backup maneuver stays valid after
//! it over the look-ahead window; otherwise the action closest to it that keeps one; when none
//! is valid, the plan that comes closest (docs/design.md, "Look-ahead"; the prediction, the plan
//! check and the decision are in `filter/lookahead/`).

use super::{Adaptive, Context, Rule};
use crate::filter::lookahead::{self, Lookahead};
use crate::filter::safety::{lookahead_check, predict, FilterStep};

#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
pub struct Backup {
    /// The committed maneuver (the look-ahead's buffers are per thread: [`lookahead::with_buffers`]).
    look: Lookahead,
}

impl Rule for Backup {
    const WANTS_ROUTES: bool = true;

    fn decide(&mut self, ctx: &Context<'_>) -> FilterStep {
        let first = Adaptive.decide(ctx);
        let d = lookahead::with_buffers(|pred, work| {
            let scene = predict(ctx.input, ctx.cfg, ctx.z(), pred);
            self.look.decide(
                &lookahead_check(ctx.cfg),
                &scene,
                first.u,
                ctx.cfg.backup_steps(),
                work,
            )
        });
        FilterStep {
            u: d.u,
            active: d.u != ctx.clipped(),
            feasible: d.valid,
            backup: d.backup.map_or(0, |b| b.code()),
            backup_accepted: d.accepted,
            backup_min_distance: d.min_distance,
            ..first
        }
    }

    fn reset(&mut self) {
        self.look.reset();
    }

    fn state_fits(&self, cfg: &crate::filter::FilterConfig) -> bool {
        self.look.commit_within(cfg.backup_steps())
    }
}
