//! The plan check when every other vehicle keeps its speed (the paper's u_m = 0): sampled until
//! the ego holds its target, then the rest of the window in continuous time.

use super::{
    relative_speed, Check, EgoProfile, PlanCheck, Scene, Score, Scratch, Tally, Track, Until,
    Window, REACTING_SCORE_STEPS, SPEED_EPS,
};
use crate::filter::route::Route;

/// [`check_plan`] when every other vehicle keeps its speed: sampled until the ego holds its
/// target, then the rest of the window in continuous time (closed form).
pub(super) fn check_constant(
    chk: &Check,
    scene: &Scene<'_>,
    u: f64,
    target: f64,
    window: Window,
    scratch: &mut Scratch,
    until: Until<'_>,
) -> (PlanCheck, Score) {
    let Window {
        steps: window,
        aged,
    } = window;
    let lim = &chk.limits;
    let dt = lim.dt;
    let n_others = scene.others.len();
    let mut tally = Tally::new(until);
    if n_others == 0 || window == 0 {
        return tally.end();
    }
    // How far each pair is checked: a score looks at a vehicle that reacts only so far.
    let reach = |t: &Track| match until {
        Until::End(_) if t.bounds.reacts => REACTING_SCORE_STEPS.min(window),
        _ => window,
    };
    let t_end = window as f64 * dt;
    let n_end = (window + aged) as f64;
    let c_end = |t: &Track| chk.margin + t.spread * n_end.sqrt() + t.drift * n_end;
    // Pairs that cannot come within reach in the window are left out, and a pair is sampled
    // again only when its clearance could have been used up: the distance changes by at most
    // `rel`·Δt per step (the largest relative speed over the plan's speeds and the routes'
    // directions; the norm is convex, so the extremes suffice) and the margin grows by at most
    // spread + drift per step.
    let v1 = lim.next_speed(scene.v, u);
    let (v_lo, v_hi) = (scene.v.min(v1).min(target), scene.v.max(v1).max(target));
    let Scratch {
        active,
        sm,
        vm,
        next,
        lip,
        ..
    } = scratch;
    active.clear();
    for buf in [&mut *sm, &mut *vm, &mut *lip] {
        buf.clear();
        buf.resize(n_others, 0.0);
    }
    for (m, t) in scene.others.iter().enumerate() {
        vm[m] = t.v;
        let d0 = (scene.ego.start - t.route.start).norm();
        let rel = relative_speed(&scene.ego, (v_lo, v_hi), &t.route, (t.v, t.v));
        if d0 - rel * t_end > chk.r_safe + c_end(t) {
            continue;
        }
        lip[m] = rel * dt + t.spread + t.drift;
        active.push(m);
    }
    // Sampled phase: until the ego holds its target. With the ego on a closed-form profile,
    // each pair is sampled on its own at the steps its clearance requires; otherwise step by
    // step.
    let (k, s, v) = if let Some(p) = EgoProfile::new(lim, scene.v, u, target) {
        // In step order across the pairs (the earliest violation ends the check first): each
        // pair is due again at `next[m]`.
        let k_end = p.k_hold.min(window);
        next.clear();
        next.resize(n_others, 1);
        while let Some(&m) = active.iter().min_by_key(|&&m| next[m]) {
            let k = next[m];
            if k > k_end {
                break;
            }
            let t = &scene.others[m];
            if k > reach(t) {
                next[m] = usize::MAX;
                continue;
            }
            let d2 = (scene.ego.at(p.s(k)) - t.route.at(t.v * dt * k as f64)).norm_squared();
            let ka = (k + aged) as f64;
            let need = chk.r_safe + chk.margin + t.spread * ka.sqrt() + t.drift * ka;
            if tally.sample(t.responds(), d2, need, k as f64 * dt) {
                return tally.end();
            }
            // Truncation (not `floor`, a libm call without SSE4.1); 1 step while violated.
            let skip = ((d2.sqrt() - need) / lip[m]) as usize;
            next[m] = k.saturating_add(skip.max(1));
        }
        for &m in active.iter() {
            sm[m] = scene.others[m].v * dt * k_end as f64;
        }
        (k_end, p.s(k_end), p.v(k_end))
    } else {
        match sampled_stepwise(
            chk, scene, u, target, window, aged, active, sm, vm, &mut tally, &reach,
        ) {
            Some(end) => end,
            None => return tally.end(),
        }
    };
    // Constant-speed tail: the rest of the window (or of a pair's reach) in continuous time.
    if window > k {
        for &m in active.iter() {
            let t = &scene.others[m];
            if reach(t) <= k {
                continue;
            }
            let rest = (reach(t) - k) as f64 * dt;
            let d = tail_min_distance(&scene.ego, s, v, &t.route, sm[m], vm[m], rest);
            // A violation in the tail is credited from the tail's start (conservative).
            if tally.sample(t.responds(), d * d, chk.r_safe + c_end(t), k as f64 * dt) {
                return tally.end();
            }
        }
    }
    tally.end()
}

/// The sampled phase step by step (the ego's profile has no closed form): returns the step it
/// ended at, the ego's path length and speed there, or None when the check is over.
#[allow(clippy::too_many_arguments)] // the check's state, all of it used in the loop
fn sampled_stepwise(
    chk: &Check,
    scene: &Scene<'_>,
    u: f64,
    target: f64,
    window: usize,
    aged: usize,
    active: &[usize],
    sm: &mut [f64],
    vm: &mut [f64],
    tally: &mut Tally<'_>,
    reach: &impl Fn(&Track) -> usize,
) -> Option<(usize, f64, f64)> {
    let lim = &chk.limits;
    let dt = lim.dt;
    let inv_dt = 1.0 / dt;
    let (mut v, mut s, mut k, mut a) = (scene.v, 0.0, 0usize, u);
    loop {
        k += 1;
        v = lim.next_speed(v, a);
        s += v * dt;
        let ka = (k + aged) as f64;
        let pe = scene.ego.at(s);
        for &m in active {
            let t = &scene.others[m];
            sm[m] += vm[m] * dt;
            if k > reach(t) {
                continue;
            }
            let d2 = (pe - t.route.at(sm[m])).norm_squared();
            let need = chk.r_safe + chk.margin + t.spread * ka.sqrt() + t.drift * ka;
            if tally.sample(t.responds(), d2, need, k as f64 * dt) {
                return None;
            }
        }
        if k >= window {
            return Some((k, s, v));
        }
        a = lim.toward_fast(v, target, inv_dt);
        let holding = (v - target).abs() <= SPEED_EPS || a == 0.0;
        if holding {
            return Some((k, s, v));
        }
    }
}

/// The smallest distance between two points moving at constant speeds `ve`, `vm` along their
/// routes from path lengths `se`, `sm`, over a duration `dur` (closed form per straight piece).
pub fn tail_min_distance(
    re: &Route,
    se: f64,
    ve: f64,
    rm: &Route,
    sm: f64,
    vm: f64,
    dur: f64,
) -> f64 {
    // Break points: where either reaches its corner.
    let corner = |r: &Route, s: f64, v: f64| {
        if s < r.len && v > 0.0 {
            let t = (r.len - s) / v;
            if t > 0.0 && t < dur {
                return t;
            }
        }
        dur
    };
    let (t1, t2) = {
        let (a, b) = (corner(re, se, ve), corner(rm, sm, vm));
        (a.min(b), a.max(b))
    };
    let mut best = f64::INFINITY;
    let mut ta = 0.0;
    for tb in [t1, t2, dur] {
        if tb <= ta {
            continue;
        }
        let mid = 0.5 * (ta + tb);
        let (pe, pm) = (re.at(se + ve * ta), rm.at(sm + vm * ta));
        let w = re.dir_at(se + ve * mid) * ve - rm.dir_at(sm + vm * mid) * vm;
        let d = pe - pm;
        let ww = w.norm_squared();
        let tau = if ww > 0.0 {
            (-d.dot(&w) / ww).clamp(0.0, tb - ta)
        } else {
            0.0
        };
        best = best.min((d + w * tau).norm());
        ta = tb;
    }
    best
}
