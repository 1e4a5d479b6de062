//! What the ego owes a vehicle ahead that may brake: braking from the next step on must keep it
//! clear of that vehicle's lowest profile (RSS's rule for the vehicle behind).

use super::{relative_speed, Check, EgoProfile, Scene};
use crate::filter::lookahead::prediction::Bang;

/// The contingency owed to vehicle `m` of the scene's leaders (ahead on the ego's path, or
/// joining it ahead of the ego, and able to brake), whose lowest profile is `low`: after `u` now
/// and braking as hard as the bounds allow from the next step on, the ego stays clear of that
/// profile (braking at its a_lo until it stops) over the window. Whatever plan the ego follows,
/// it re-plans every step; while this holds, braking is always a way to stay behind it.
///
/// Returns the first step found to break it (None: kept). `hint`, a step that broke it for a
/// nearby action, is checked first: a bisection's calls break it at about the same step, and a
/// break anywhere decides the answer, so the hint saves the scan up to it without changing it.
fn contingency_broken(
    chk: &Check,
    scene: &Scene<'_>,
    m: usize,
    low: &Bang,
    u: f64,
    steps: usize,
    hint: Option<usize>,
) -> Option<usize> {
    let lim = &chk.limits;
    let dt = lim.dt;
    let v1 = lim.next_speed(scene.v, u);
    let v_top = scene.v.max(v1);
    // The ego's braking profile: U_min from step 2 on (stepped when the speed limits bind and
    // there is no closed form).
    let inv_dt = 1.0 / dt;
    let ego = EgoProfile::new(lim, scene.v, u, lim.v_min);
    let t = &scene.others[m];
    let rel = relative_speed(&scene.ego, (0.0, v_top), &t.route, (low.v_bot, low.v_top));
    let lip = rel * dt + t.spread + t.drift;
    // Once both stand still the distance no longer changes.
    let ego_stop = ego.map_or(steps, |p| p.k_hold);
    let k_end = steps.min(ego_stop.max(low.stop_step().unwrap_or(steps)).max(1));
    let clearance2 = |k: usize, se: f64| {
        let q = low.s(k);
        let d2 = t.route.distance2_to_span(scene.ego.at(se), q, q);
        let kf = k as f64;
        let need = chk.r_safe + chk.margin + t.spread * kf.sqrt() + t.drift * kf
            - (CONTINGENCY_CREDIT * kf * dt).min(CONTINGENCY_CREDIT_MAX);
        (d2, need)
    };
    let broken = |(d2, need): (f64, f64)| d2 < need * need && need > 0.0;
    if let (Some(k), Some(p)) = (hint, &ego) {
        if (1..=k_end).contains(&k) && broken(clearance2(k, p.s(k))) {
            return Some(k);
        }
    }
    let (mut v, mut s, mut a, mut k_stepped) = (scene.v, 0.0, u, 0usize);
    let mut k = 1;
    while k <= k_end {
        let se = match &ego {
            Some(p) => p.s(k),
            None => {
                while k_stepped < k {
                    v = lim.next_speed(v, a);
                    s += v * dt;
                    a = lim.toward_fast(v, lim.v_min, inv_dt);
                    k_stepped += 1;
                }
                s
            }
        };
        let (d2, need) = clearance2(k, se);
        if broken((d2, need)) {
            return Some(k);
        }
        let skip = ((d2.sqrt() - need) / lip) as usize;
        k += skip.max(1);
    }
    None
}

/// The largest first action in [`lo`, `hi`] (the bounds at the ego's speed) that keeps the
/// contingency owed to every leader of the scene, and whether each one's can be kept. For one
/// leader, the first actions that keep it form an interval holding `lo` whenever it is not
/// empty (braking harder now only keeps the ego farther behind), so bisection finds its upper
/// end. A leader whose contingency no action keeps (the ego is too close behind it, or it cut
/// in too close) bounds the action to `lo`: braking as hard as possible is the response it is
/// owed, until the gap is safe again.
pub fn contingency_bound(
    chk: &Check,
    scene: &Scene<'_>,
    lo: f64,
    hi: f64,
    steps: usize,
) -> (f64, bool) {
    let (mut cap, mut kept) = (hi, true);
    for (m, low) in scene.leaders {
        let mut hint = None;
        let mut ok = |u: f64| {
            let broken = contingency_broken(chk, scene, *m, low, u, steps, hint);
            hint = broken.or(hint);
            broken.is_none()
        };
        if cap > lo && ok(cap) {
            continue;
        }
        if !ok(lo) {
            kept = false;
            cap = lo;
            continue;
        }
        let (mut good, mut bad) = (lo, cap);
        while bad - good > CONTINGENCY_TOL {
            let mid = 0.5 * (good + bad);
            if ok(mid) {
                good = mid;
            } else {
                bad = mid;
            }
        }
        cap = good;
    }
    (cap, kept)
}

/// Whether first action `u` keeps the contingency owed to every leader of the scene (true when
/// there is none): one check per leader, where [`contingency_bound`] bisects.
pub fn contingency_holds(chk: &Check, scene: &Scene<'_>, u: f64, steps: usize) -> bool {
    scene
        .leaders
        .iter()
        .all(|(m, low)| contingency_broken(chk, scene, *m, low, u, steps, None).is_none())
}

/// How much the contingency's required distance shrinks per second ahead (m/s).
const CONTINGENCY_CREDIT: f64 = 1.0;

/// The credit's total (m): the worst case may end closer than R_safe by this much, no more.
/// Uncapped, a stop of 4 s or more was credited below a vehicle length in the default scenarios
/// (R_safe 8 m, vehicles 5 m long), and the ego hit a lead that braked at 8 m/s² to a stop
/// (`envs/humans/braking.toml`, seed 44753).
const CONTINGENCY_CREDIT_MAX: f64 = 3.0;

/// The bisection of [`contingency_bound`] stops when the interval is this short (m/s²).
const CONTINGENCY_TOL: f64 = 1e-3;
