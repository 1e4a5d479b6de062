//! What the ego owes a vehicle ahead that may brake: braking from the next step on must keep it
//! clear of that vehicle's lowest profile (RSS's rule for the vehicle behind).

use super::{relative_speed, Check, EgoProfile, Scene};
use crate::filter::cbf::Vec2;
use crate::filter::lookahead::prediction::{Bang, Role, Track};

/// What the check at step k does not take from the ego's first action: the leader's lowest
/// profile's point there ([`Route::point_probe`](crate::filter::route::Route::point_probe)) and the
/// distance required. A bisection checks a dozen first actions against the same leader, so
/// [`contingency_bound`] computes each step's once ([`Known`]).
#[derive(Debug, Clone, Copy)]
struct Probe {
    base: Vec2,
    off: Vec2,
    need: f64,
}

impl Probe {
    fn at(chk: &Check, t: &Track, low: &Bang, k: usize) -> Probe {
        let (base, off) = t.route.point_probe(low.s(k));
        let kf = k as f64;
        let need = chk.r_safe + chk.margin + t.spread * kf.sqrt() + t.drift * kf
            - (CONTINGENCY_CREDIT * kf * chk.limits.dt).min(CONTINGENCY_CREDIT_MAX);
        Probe { base, off, need }
    }

    /// The squared distance from `p` to the leader's point: `distance2_to_span(p, q, q)`, the
    /// same operations in the same order.
    #[inline]
    fn distance2(&self, p: Vec2) -> f64 {
        (p - self.base - self.off).norm_squared()
    }
}

/// What a bisection's earlier checks of one leader showed, so that the next first action is
/// checked only at the steps where it could break the contingency.
///
/// Under the reference action (the last one found to keep it), each step's clearance d − need
/// has a lower bound: computed there, or carried over a skip (the clearance falls by at most
/// `lip` per step). Another first action moves the ego's position at every step by at most
/// `moved`, the change of its position at the window's end: both braking profiles fall at the
/// same rate from their first speeds, so the faster one's lead grows step by step. The distance
/// moves by at most as much (the route is parametrized by path length), so a step whose bound
/// exceeds `moved` (by [`KNOWN_SLACK`], far above rounding) cannot break, and is not computed.
/// Every other step is checked as a single check checks it: the answer is the same.
#[derive(Default)]
struct Known {
    /// Each step's probe, once computed (empty: a single check, nothing kept).
    probes: Vec<Option<Probe>>,
    /// The lower bounds under the reference action (−∞: none).
    lb: Vec<f64>,
    /// The same, gathered by the check under way; the reference's if that one keeps it.
    seen: Vec<f64>,
    /// The ego's path length at the window's end under the reference action (None: none yet).
    end: Option<f64>,
    /// The step that broke it for the last action that did (checked first: a bisection's
    /// actions break it at about the same step, and a break anywhere decides the answer).
    hint: Option<usize>,
}

impl Known {
    /// Empty buffers for a bisection over `steps` steps.
    fn for_steps(&mut self, steps: usize) {
        self.probes.clear();
        self.probes.resize(steps + 1, None);
        self.lb.clear();
        self.lb.resize(steps + 1, f64::NEG_INFINITY);
        self.seen.clear();
        self.seen.resize(steps + 1, f64::NEG_INFINITY);
        self.end = None;
        self.hint = None;
    }

    fn keeps(&self) -> bool {
        !self.probes.is_empty()
    }

    fn probe(&mut self, chk: &Check, t: &Track, low: &Bang, k: usize) -> Probe {
        if !self.keeps() {
            return Probe::at(chk, t, low, k);
        }
        *self.probes[k].get_or_insert_with(|| Probe::at(chk, t, low, k))
    }
}

/// How far above rounding a carried bound must lie for its step to be skipped (m).
const KNOWN_SLACK: f64 = 1e-6;

/// The contingency owed to vehicle `m` of the scene's leaders (ahead on the ego's path, or
/// joining it ahead of the ego, and able to brake), whose lowest profile is `low`: after `u` now
/// and braking as hard as the bounds allow from the next step on, the ego stays clear of that
/// profile (braking at its a_lo until it stops) over the window. Whatever plan the ego follows,
/// it re-plans every step; while this holds, braking is always a way to stay behind it.
///
/// Returns the first step found to break it (None: kept). `known`: what the bisection's earlier
/// checks showed ([`Known`]; empty for a single check), which saves work without changing the
/// answer.
fn contingency_broken(
    chk: &Check,
    scene: &Scene<'_>,
    m: usize,
    low: &Bang,
    u: f64,
    steps: usize,
    known: &mut Known,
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
    let clearance2 = |known: &mut Known, k: usize, se: f64| {
        let p = known.probe(chk, t, low, k);
        (p.distance2(scene.ego.at(se)), p.need)
    };
    let broken = |(d2, need): (f64, f64)| d2 < need * need && need > 0.0;
    if let (Some(k), Some(p)) = (known.hint, &ego) {
        if (1..=k_end).contains(&k) && broken(clearance2(known, k, p.s(k))) {
            return Some(k);
        }
    }
    // The carried bounds apply when both this profile and the reference's have a closed form.
    let keep = known.keeps() && ego.is_some();
    let end = ego.map(|p| p.s(steps));
    let moved = match (keep, known.end, end) {
        (true, Some(r), Some(e)) => (e - r).abs(),
        _ => f64::INFINITY,
    };
    if keep {
        known.seen.fill(f64::NEG_INFINITY);
    }
    let (mut v, mut s, mut a, mut k_stepped) = (scene.v, 0.0, u, 0usize);
    let mut k = 1;
    while k <= k_end {
        if keep && known.lb[k] - moved > KNOWN_SLACK {
            known.seen[k] = known.lb[k] - moved;
            k += 1;
            continue;
        }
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
        let (d2, need) = clearance2(known, k, se);
        if broken((d2, need)) {
            known.hint = Some(k);
            return Some(k);
        }
        let clearance = d2.sqrt() - need;
        let skip = (clearance / lip) as usize;
        if keep {
            for j in 0..skip.max(1).min(k_end + 1 - k) {
                let seen = &mut known.seen[k + j];
                *seen = seen.max(clearance - lip * j as f64);
            }
        }
        k += skip.max(1);
    }
    if keep {
        std::mem::swap(&mut known.lb, &mut known.seen);
        known.end = end;
    }
    None
}

/// The largest first action in [`lo`, `hi`] (the bounds at the ego's speed) that keeps the
/// contingency owed to every leader of the scene, and whether each one's can be kept. For a
/// leader ahead on the ego's path, the first actions that keep it form an interval holding
/// `lo` whenever it is not empty (braking harder now only keeps the ego farther behind), so
/// bisection finds its upper end. A leader whose contingency neither the bound so far nor `lo`
/// keeps (the ego is too close behind it, or it cut in too close) bounds the action to `lo` and
/// is reported not kept: braking as hard as possible is the response it is owed, until the gap
/// is safe again.
///
/// For a leader joining the path ahead, the actions that keep it need not be an interval from
/// `lo`: a faster ego passes ahead of the joiner's lowest profile, a slower one falls in behind
/// it, and those in between may break it (seen: two intervals; one in the middle that holds
/// neither bound; one that holds `hi` and not `lo`). When the bisection runs (`lo` keeps it, the
/// bound so far does not), it returns an action that keeps it, not always the largest; either
/// way the bound says nothing of the actions below it, and the decision checks the action it
/// applies ([`joiners_kept`]). A joiner's contingency that neither `lo` nor the bound keeps is
/// reported not kept, even where an action between them would keep it.
pub fn contingency_bound(
    chk: &Check,
    scene: &Scene<'_>,
    lo: f64,
    hi: f64,
    steps: usize,
) -> (f64, bool) {
    let (mut cap, mut kept) = (hi, true);
    let mut known = Known::default();
    for (m, low) in scene.leaders {
        known.for_steps(steps);
        let mut ok =
            |u: f64| contingency_broken(chk, scene, *m, low, u, steps, &mut known).is_none();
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
    kept_by(chk, scene, u, steps, |_| true)
}

/// Whether first action `u` keeps the contingency owed to every leader that joins the ego's
/// path ahead of it (true when there is none). For these alone the actions that keep it need
/// not form an interval from `lo` ([`contingency_bound`]), so an action below the bound may
/// still break it.
pub fn joiners_kept(chk: &Check, scene: &Scene<'_>, u: f64, steps: usize) -> bool {
    kept_by(chk, scene, u, steps, |t| t.role != Role::Ahead)
}

/// Whether first action `u` keeps the contingency owed to every leader whose track `which`
/// selects: one single check each.
fn kept_by(
    chk: &Check,
    scene: &Scene<'_>,
    u: f64,
    steps: usize,
    which: impl Fn(&Track) -> bool,
) -> bool {
    scene.leaders.iter().all(|(m, low)| {
        !which(&scene.others[*m])
            || contingency_broken(chk, scene, *m, low, u, steps, &mut Known::default()).is_none()
    })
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
