//! Mode `backup`: the adaptive-α action, applied only if some backup maneuver stays valid after
//! it over the look-ahead window; otherwise the action closest to it that keeps one
//! (docs/design.md, "Look-ahead"; the prediction and the check are in `filter/lookahead.rs`).

use super::{Adaptive, Context, Rule};
use crate::filter::lookahead::{self, Check, Lookahead, Scene};
use crate::filter::safety::FilterStep;

#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
pub struct Backup {
    /// The committed backup (the look-ahead's buffers are per thread: [`lookahead::with_buffers`]).
    look: Lookahead,
}

impl Rule for Backup {
    const WANTS_ROUTES: bool = true;

    fn decide(&mut self, ctx: &Context<'_>) -> FilterStep {
        let first = Adaptive.decide(ctx);
        let d = lookahead::with_buffers(|tracks, work| {
            let (ego, v) = lookahead::predict(ctx.input, ctx.z(), ctx.cfg.dt, tracks);
            let scene = Scene {
                ego,
                v,
                others: tracks,
            };
            self.look.decide(
                &Check::of(ctx.cfg),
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
