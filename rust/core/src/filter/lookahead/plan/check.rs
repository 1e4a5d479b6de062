//! The plan check's entry points: [`check_plan`] (to the first violation) and [`score_plan`]
//! (over the whole window), one dispatch to the check of the scene's kind.

use super::constant::check_constant;
use super::spans::check_spans;
use super::{Check, PlanCheck, Scene, Score, Scratch, Until, Window};

/// Checks the plan "apply `u` now, then `target` as fast as the bounds allow" over `window`.
/// `u` must lie within the bounds at the current speed. Stops at the first violation.
pub fn check_plan(
    chk: &Check,
    scene: &Scene<'_>,
    u: f64,
    target: f64,
    window: Window,
    scratch: &mut Scratch,
) -> PlanCheck {
    check_scene(chk, scene, u, target, window, scratch, Until::Violation).0
}

/// The check of the scene's kind: every other vehicle at constant speed, or spans.
fn check_scene(
    chk: &Check,
    scene: &Scene<'_>,
    u: f64,
    target: f64,
    window: Window,
    scratch: &mut Scratch,
    until: Until<'_>,
) -> (PlanCheck, Score) {
    if scene.constant {
        check_constant(chk, scene, u, target, window, scratch, until)
    } else {
        check_spans(chk, scene, u, target, window, scratch, until)
    }
}

/// The [`Score`] of a plan over its whole window (not stopped at the first violation), and the
/// smallest predicted distance along it; None as soon as it cannot be better than `rival`.
pub fn score_plan(
    chk: &Check,
    scene: &Scene<'_>,
    u: f64,
    target: f64,
    window: Window,
    scratch: &mut Scratch,
    rival: Option<&Score>,
) -> Option<(Score, f64)> {
    let (pc, score) = check_scene(chk, scene, u, target, window, scratch, Until::End(rival));
    rival
        .is_none_or(|r| score.better_than(r))
        .then_some((score, pc.min_distance))
}
