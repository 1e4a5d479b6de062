//! Mode `backup`: the adaptive-α action, applied only if some backup maneuver stays valid after
//! it over the look-ahead window; otherwise the action closest to it that keeps one; when none
//! is valid, the plan that comes closest (docs/design.md, "Look-ahead"; the prediction, the plan
//! check and the decision are in `filter/lookahead/`).

use super::{Adaptive, Context, Rule};
use crate::filter::call::{FilterInput, FilterStep};
use crate::filter::config::FilterConfig;
use crate::filter::lookahead::{self, AccBounds, Lookahead, Prediction, Response, Track};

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
            backup: d.maneuver.map_or(0, |b| b.code()),
            backup_accepted: d.accepted,
            backup_min_distance: d.min_distance,
            ..first
        }
    }

    fn reset(&mut self) {
        self.look.reset();
    }

    fn state_fits(&self, cfg: &FilterConfig) -> bool {
        self.look.commit_within(cfg.backup_steps())
    }
}

// How the look-ahead sees a call: here, with the rule that decides with it; the filter's
// `backup_exists` (the randomized scenarios' start rule) asks the same.

/// The look-ahead's check of a configuration.
pub(crate) fn lookahead_check(cfg: &FilterConfig) -> lookahead::Check {
    lookahead::Check {
        limits: lookahead::Limits {
            dt: cfg.dt,
            u_min: cfg.u_min,
            u_max: cfg.u_max,
            v_min: cfg.v_min,
            v_max: cfg.v_max,
        },
        r_safe: cfg.r_safe,
        margin: cfg.backup_margin,
    }
}

/// The look-ahead's prediction of an input under `cfg` (`z` = Φ⁻¹(η)): every other vehicle's
/// track into `pred`, and the scene of the ego among them.
pub(crate) fn predict<'a>(
    inp: &FilterInput<'a>,
    cfg: &FilterConfig,
    z: f64,
    pred: &'a mut Prediction,
) -> lookahead::Scene<'a> {
    let tracks = &mut pred.tracks;
    let ego = inp.ego_route();
    let response = Response {
        steps: cfg.response_steps(),
        brake: cfg.response_brake,
    };
    tracks.clear();
    tracks.extend(inp.others.iter().enumerate().map(|(i, m)| {
        let route = inp.other_route(i);
        let bounds = inp.others_bounds.and_then(|b| b.get(i).copied()).map_or(
            AccBounds::new(cfg.others_acc_bounds[0], cfg.others_acc_bounds[1]),
            |b| b.clipped(cfg.others_acc_bounds),
        );
        Track::new(
            route,
            m.vel.norm(),
            bounds,
            lookahead::role(&ego, &route),
            lookahead::spread(z, cfg.dt, &(inp.ego.noise_cov + m.noise_cov)),
            cfg.dt * (inp.ego.noise_mean - m.noise_mean).norm(),
            &response,
        )
    }));
    pred.scene(ego, inp.ego.vel.dot(&inp.dir), inp.others_id, cfg.dt)
}
