//! The plan check: whether "apply u now, then go to a target speed as fast as the bounds allow"
//! keeps the ego clear of every other vehicle over a window of N steps.
//!
//! Valid: for every step k = 1..N and every other vehicle m, the distance from the ego's predicted
//! position to every place m may be ([`super::prediction`]) is at least R_safe + c_m(k), with
//! c_m(k) = c₀ + z·Δt·√(k·λ_max(S_m)) + k·Δt·|μ_m| (S_m, μ_m: the pair's noise covariance and
//! mean). The ego follows the simulator's sampled-data dynamics exactly (v⁺ = v + a·Δt within the
//! effective bounds, σ⁺ = σ + v⁺·Δt).
//!
//! Two paths. When every other vehicle keeps its speed (the paper's u_m = 0), the steps are
//! sampled until the ego holds its target and the rest of the window is checked in continuous
//! time (two constant-speed points on polylines have a closed-form minimum distance per straight
//! piece); the sampled positions lie on those lines, so this is conservative. Otherwise every step
//! of the window is checked against each vehicle's span of positions (a point-to-span distance in
//! closed form). Either way a pair is sampled again only once its clearance could have been used
//! up: the distance moves by at most the largest relative speed times Δt per step, the margin by
//! its growth per step.
//!
//! The chance. The position error of a pair after k steps is δ_k = Δt·Σ ε, Gaussian with
//! covariance k·Δt²·S. Since ‖D + δ‖ ≥ ‖D‖ + n̂ᵀδ (n̂ = D/‖D‖), the distance falls more than
//! z·Δt·√(k·λ_max) below its prediction with probability at most 1 − Φ(z) = 1 − η, per step and
//! pair (exact, not a linearization). Over a window, the union bound gives at least
//! 1 − N·M·(1 − η) for the whole plan; the filter re-plans every step, so what matters in practice
//! is the next few steps, and the Monte Carlo test measures the horizon-wide frequency.

use super::prediction::{Bang, Scene, Span, Track};
use crate::filter::route::Route;

/// The ego's acceleration and speed limits (the filter's configuration).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    pub dt: f64,
    pub u_min: f64,
    pub u_max: f64,
    pub v_min: f64,
    pub v_max: f64,
}

impl Limits {
    /// [U_min, U_max] intersected with v + a·Δt ∈ [v_min, v_max] (the filter's effective bounds).
    #[inline]
    pub fn bounds(&self, v: f64) -> (f64, f64) {
        let lo = ((self.v_min - v) / self.dt).max(self.u_min).min(self.u_max);
        let hi = ((self.v_max - v) / self.dt).max(self.u_min).min(self.u_max);
        (lo, hi)
    }
    /// [`Self::toward`] with Δt's reciprocal given (the look-ahead's inner loop): the same up to
    /// rounding.
    #[inline]
    pub(super) fn toward_fast(&self, v: f64, target: f64, inv_dt: f64) -> f64 {
        let lo = ((self.v_min - v) * inv_dt).max(self.u_min).min(self.u_max);
        let hi = ((self.v_max - v) * inv_dt).max(self.u_min).min(self.u_max);
        ((target - v) * inv_dt).clamp(lo, hi)
    }
    /// One step of the ego's speed, as the simulator takes it.
    #[inline]
    pub(super) fn next_speed(&self, v: f64, a: f64) -> f64 {
        (v + a * self.dt).clamp(self.v_min.min(v), self.v_max.max(v))
    }
    /// The backup's action at speed `v`: towards `target` as fast as the bounds allow.
    #[inline]
    pub fn toward(&self, v: f64, target: f64) -> f64 {
        let (lo, hi) = self.bounds(v);
        ((target - v) / self.dt).clamp(lo, hi)
    }
}

/// The check's parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Check {
    pub limits: Limits,
    pub r_safe: f64,
    /// Constant part c₀ of the margin (m).
    pub margin: f64,
}

/// The outcome of checking one plan.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanCheck {
    /// Every step of the window keeps the margin.
    pub valid: bool,
    /// Smallest predicted distance over the part of the window checked (all of it when valid) to
    /// the vehicles that can come within reach in the window; +∞ when none can.
    pub min_distance: f64,
}

const SPEED_EPS: f64 = 1e-9;

/// A plan's horizon: `steps` steps from the current state, whose margins are those of steps
/// `aged + 1 ..= aged + steps` of the plan as first checked (`aged` steps ago), so that following
/// a committed plan never loosens its margins.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Window {
    pub steps: usize,
    pub aged: usize,
}

impl Window {
    pub fn fresh(steps: usize) -> Self {
        Window { steps, aged: 0 }
    }
    /// The same plan one step later.
    pub(super) fn next(self) -> Option<Self> {
        (self.steps > 1).then_some(Window {
            steps: self.steps - 1,
            aged: self.aged + 1,
        })
    }
}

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
    if scene.constant {
        check_constant(chk, scene, u, target, window, scratch, Until::Violation).0
    } else {
        check_spans(chk, scene, u, target, window, scratch, Until::Violation).0
    }
}

/// How close a plan comes to being valid over its whole window, each part the smallest
/// clearance (distance minus the required one, m) plus [`LEAD_CREDIT`] times how far ahead it
/// is (s): to the vehicles whose safety the ego owes (ahead on its path, beside it, and behind
/// it if they cannot respond), and to those behind it on its path that respond (RSS: theirs to
/// keep). A violation a few seconds away weighs less than one now: there is time to re-plan,
/// and humans react.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Score {
    pub ahead: f64,
    pub behind: f64,
    /// The smallest clearance itself (not credited), to any vehicle.
    pub clearance: f64,
}

/// How far a score looks at a vehicle that reacts (steps): such a vehicle resolves what lies
/// farther ahead by reacting (one that does not, a `constant` driver, is scored over the
/// whole window: nothing but the ego will resolve a squeeze with it).
pub const REACTING_SCORE_STEPS: usize = 40;

/// How much a violation counts less per second it lies ahead (m/s).
pub const LEAD_CREDIT: f64 = 1.0;

impl Score {
    const CLEAR: Score = Score {
        ahead: f64::INFINITY,
        behind: f64::INFINITY,
        clearance: f64::INFINITY,
    };

    /// Whether this plan is better than `other` when neither is valid: the smaller credited
    /// violation of what the ego owes first, then towards the vehicles behind that respond,
    /// then the larger clearance itself.
    pub fn better_than(&self, other: &Score) -> bool {
        let key = |s: &Score| (s.ahead.min(0.0), s.behind.min(0.0), s.clearance);
        key(self).partial_cmp(&key(other)) == Some(std::cmp::Ordering::Greater)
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
    let until = Until::End(rival);
    let (pc, score) = if scene.constant {
        check_constant(chk, scene, u, target, window, scratch, until)
    } else {
        check_spans(chk, scene, u, target, window, scratch, until)
    };
    rival
        .is_none_or(|r| score.better_than(r))
        .then_some((score, pc.min_distance))
}

/// How far a check goes.
#[derive(Clone, Copy)]
enum Until<'a> {
    /// To the first violation.
    Violation,
    /// To the end of the window, unless the score can no longer beat the rival's.
    End(Option<&'a Score>),
}

/// What a check has seen so far.
struct Tally<'a> {
    until: Until<'a>,
    valid: bool,
    min_d2: f64,
    score: Score,
}

impl<'a> Tally<'a> {
    fn new(until: Until<'a>) -> Self {
        Tally {
            until,
            valid: true,
            min_d2: f64::INFINITY,
            score: Score::CLEAR,
        }
    }

    /// Records the squared distance `d2` at step `k` (time `t`) to a vehicle where `need` is
    /// required (`responds`: it is behind the ego and responds, [`Track::responds`]); true when
    /// the check is over: a violation, when stopping at the first; a score that can no longer
    /// beat the rival's (its parts are minima, they only fall).
    #[inline]
    fn sample(&mut self, responds: bool, d2: f64, need: f64, t: f64) -> bool {
        self.min_d2 = self.min_d2.min(d2);
        let violated = d2 < need * need;
        self.valid &= !violated;
        match self.until {
            Until::Violation => violated,
            Until::End(rival) => {
                let clearance = d2.sqrt() - need;
                self.score.clearance = self.score.clearance.min(clearance);
                let credited = clearance + LEAD_CREDIT * t;
                let duty = if responds {
                    &mut self.score.behind
                } else {
                    &mut self.score.ahead
                };
                *duty = duty.min(credited);
                violated && rival.is_some_and(|r| !self.score.better_than(r))
            }
        }
    }

    fn end(self) -> (PlanCheck, Score) {
        let pc = PlanCheck {
            valid: self.valid,
            min_distance: self.min_d2.sqrt(),
        };
        (pc, self.score)
    }
}

/// The largest relative speed of a point moving along `a` at a speed in `va` and one moving along
/// `b` at a speed in `vb` (either leg of each route): the norm is convex, so the extremes suffice.
#[inline(always)]
fn relative_speed(a: &Route, va: (f64, f64), b: &Route, vb: (f64, f64)) -> f64 {
    let mut r: f64 = 0.0;
    for de in [a.dir, a.then] {
        for dm in [b.dir, b.then] {
            for ve in [va.0, va.1] {
                r = r.max((de * ve - dm * vb.0).norm());
                if vb.1 != vb.0 {
                    r = r.max((de * ve - dm * vb.1).norm());
                }
            }
        }
    }
    r
}

/// [`check_plan`] against every vehicle's span of positions, every step of the window, to the
/// first violation or on to the end (for the [`Score`]; the scores are minima, so once the score
/// is not better than the rival's it will not become so, and the check stops).
fn check_spans(
    chk: &Check,
    scene: &Scene<'_>,
    u: f64,
    target: f64,
    window: Window,
    scratch: &mut Scratch,
    until: Until<'_>,
) -> (PlanCheck, Score) {
    let Window { steps: n, aged } = window;
    let lim = &chk.limits;
    let dt = lim.dt;
    if scene.others.is_empty() || n == 0 {
        return Tally::new(until).end();
    }
    let Scratch {
        active,
        next,
        lip,
        ego_s,
        ego_v,
        aged_spans,
        steady,
        horizon,
        ..
    } = scratch;
    // The ego's path length and speed at every step: closed form when it applies, else
    // stepped; and the step from which it holds its target.
    let profile = EgoProfile::new(lim, scene.v, u, target);
    let mut ego_hold = n;
    if profile.is_none() {
        ego_s.clear();
        ego_v.clear();
        ego_s.push(0.0);
        ego_v.push(scene.v);
        let inv_dt = 1.0 / dt;
        let (mut v, mut s, mut a) = (scene.v, 0.0, u);
        for k in 1..=n {
            v = lim.next_speed(v, a);
            s += v * dt;
            ego_s.push(s);
            ego_v.push(v);
            a = lim.toward_fast(v, target, inv_dt);
            if ego_hold == n && ((v - target).abs() <= SPEED_EPS || a == 0.0) {
                ego_hold = k;
            }
        }
    }
    let s_at = |k: usize| profile.map_or_else(|| ego_s[k], |p| p.s(k));
    let v_at = |k: usize| profile.map_or_else(|| ego_v[k], |p| p.v(k));
    if let Some(p) = &profile {
        ego_hold = p.k_hold.min(n);
    }
    let v1 = lim.next_speed(scene.v, u);
    let ve = (scene.v.min(v1).min(target), scene.v.max(v1).max(target));
    let t_end = n as f64 * dt;
    let n_end = (n + aged) as f64;
    // A committed plan checked later counts the responses of the vehicles behind from when it
    // was made.
    aged_spans.clear();
    if aged > 0 && scene.others.iter().any(Track::responds) {
        aged_spans.extend(scene.others.iter().map(|t| t.span(dt, aged)));
    }
    let spans: &[Span] = if aged_spans.is_empty() {
        scene.spans
    } else {
        aged_spans
    };
    active.clear();
    lip.clear();
    lip.resize(scene.others.len(), 0.0);
    steady.clear();
    steady.resize(scene.others.len(), n);
    horizon.clear();
    horizon.resize(scene.others.len(), n);
    for (m, t) in scene.others.iter().enumerate() {
        // The distance to a span changes no faster than to either end, or than the ego moves
        // across the route's line (the normal part of any relative velocity along it): so at
        // most the largest relative speed over the speeds the ends reach.
        let rel = relative_speed(&scene.ego, ve, &t.route, spans[m].speeds());
        // From here on every speed is constant, and the rest of the window has a closed form.
        // A score samples on to the end: the credit it gives a violation needs its step.
        steady[m] = match until {
            Until::Violation => ego_hold
                .max(spans[m].low.steady_step())
                .max(spans[m].high.steady_step())
                .min(n),
            Until::End(_) => n,
        };
        horizon[m] = match until {
            Until::End(_) if t.bounds.reacts => REACTING_SCORE_STEPS.min(n),
            _ => n,
        };
        let d0 = (scene.ego.start - t.route.start).norm();
        let c_end = chk.margin + t.spread * n_end.sqrt() + t.drift * n_end;
        if d0 - rel * t_end > chk.r_safe + c_end {
            continue;
        }
        lip[m] = rel * dt + t.spread + t.drift;
        active.push(m);
    }
    next.clear();
    next.resize(scene.others.len(), 1);
    let mut tally = Tally::new(until);
    // In step order across the pairs: the earliest violation ends the check first.
    while let Some(&m) = active.iter().min_by_key(|&&m| next[m]) {
        let k = next[m];
        if k > n {
            break;
        }
        let t = &scene.others[m];
        let sp = &spans[m];
        if k > horizon[m] {
            next[m] = usize::MAX;
            continue;
        }
        if k > steady[m] {
            // The rest of the window in continuous time, with the margin of its end.
            let ks = steady[m];
            let (low, high) = (&sp.low, &sp.high);
            let d = tail_min_span_distance(
                &scene.ego,
                (s_at(ks), v_at(ks)),
                &t.route,
                (low.s(ks), low.v(ks)),
                (high.s(ks), high.v(ks)),
                (n - ks) as f64 * dt,
            );
            let need = chk.r_safe + chk.margin + t.spread * n_end.sqrt() + t.drift * n_end;
            if tally.sample(t.responds(), d * d, need, ks as f64 * dt) {
                break;
            }
            next[m] = usize::MAX;
            continue;
        }
        let pe = scene.ego.at(s_at(k));
        let d2 = t.route.distance2_to_span(pe, sp.low.s(k), sp.high.s(k));
        let ka = (k + aged) as f64;
        let need = chk.r_safe + chk.margin + t.spread * ka.sqrt() + t.drift * ka;
        if tally.sample(t.responds(), d2, need, k as f64 * dt) {
            break;
        }
        // Truncation (not `floor`, a libm call without SSE4.1); 1 step while violated.
        let skip = ((d2.sqrt() - need) / lip[m]) as usize;
        // The steady step itself is sampled, so that the tail starts where a sample was taken.
        let due = k.saturating_add(skip.max(1));
        next[m] = if k < steady[m] {
            due.min(steady[m])
        } else {
            due
        };
    }
    tally.end()
}

/// [`check_plan`] when every other vehicle keeps its speed: sampled until the ego holds its
/// target, then the rest of the window in continuous time (closed form).
fn check_constant(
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

/// The contingency owed to vehicle `m` of the scene's leaders (ahead on the ego's path, or
/// joining it ahead of the ego, and able to brake), whose lowest profile is `low`: after `u` now
/// and braking as hard as the bounds allow from the next step on, the ego stays clear of that
/// profile (braking at its a_lo until it stops) over the window. Whatever plan the ego follows,
/// it re-plans every step; while this holds, braking is always a way to stay behind it.
fn contingency_ok(
    chk: &Check,
    scene: &Scene<'_>,
    m: usize,
    low: &Bang,
    u: f64,
    steps: usize,
) -> bool {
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
        let q = low.s(k);
        let d2 = t.route.distance2_to_span(scene.ego.at(se), q, q);
        let kf = k as f64;
        let need = chk.r_safe + chk.margin + t.spread * kf.sqrt() + t.drift * kf
            - CONTINGENCY_CREDIT * kf * dt;
        if d2 < need * need && need > 0.0 {
            return false;
        }
        let skip = ((d2.sqrt() - need) / lip) as usize;
        k += skip.max(1);
    }
    true
}

/// The largest first action in [`lo`, `hi`] (the bounds at the ego's speed) that keeps the
/// contingency owed to every leader of the scene, and whether each one's can be kept. For one
/// leader, the first actions that keep it form an interval holding `lo` whenever it is not
/// empty (braking harder now only keeps the ego farther behind), so bisection finds its upper
/// end. A leader whose contingency no action keeps (the ego is too close behind it, or it cut
/// in too close) bounds the action to `lo`: braking as hard as possible is the response it is
/// owed, until the gap is safe again. (Falling back only to its speed instead was measured: more
/// collisions with it, no fewer with anyone else; docs/experiments.md.)
pub fn contingency_bound(
    chk: &Check,
    scene: &Scene<'_>,
    lo: f64,
    hi: f64,
    steps: usize,
) -> (f64, bool) {
    let (mut cap, mut kept) = (hi, true);
    for (m, low) in scene.leaders {
        let ok = |u: f64| contingency_ok(chk, scene, *m, low, u, steps);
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

/// How much the contingency's required distance shrinks per second ahead (m/s).
const CONTINGENCY_CREDIT: f64 = 1.0;

/// The bisection of [`contingency_bound`] stops when the interval is this short (m/s²).
const CONTINGENCY_TOL: f64 = 1e-3;

/// The ego's sampled profile in closed form: the first action, then full-rate steps towards the
/// target (U_max or U_min; the speed limits bind only at the target, which lies within them),
/// one partial step onto it, then holding it. Path length after k steps of the semi-implicit
/// update σ⁺ = σ + v⁺·Δt.
#[derive(Debug, Clone, Copy)]
struct EgoProfile {
    dt: f64,
    v1: f64,
    /// Speed change per full step (signed) and how many full steps follow the first.
    dv: f64,
    n_full: usize,
    /// The first step at which the target is held, and the speed held.
    k_hold: usize,
    v_hold: f64,
    s_hold: f64,
}

impl EgoProfile {
    /// None when the closed form does not apply (a speed outside the limits, or bounds that
    /// cannot move the speed towards the target): the caller steps instead.
    fn new(lim: &Limits, v0: f64, u: f64, target: f64) -> Option<Self> {
        let dt = lim.dt;
        let v1 = lim.next_speed(v0, u);
        if !(lim.v_min <= v1 && v1 <= lim.v_max && lim.v_min <= target && target <= lim.v_max) {
            return None;
        }
        let gap = target - v1;
        let mut p = EgoProfile {
            dt,
            v1,
            dv: 0.0,
            n_full: 0,
            k_hold: 1,
            v_hold: v1,
            s_hold: v1 * dt,
        };
        if gap.abs() <= SPEED_EPS {
            return Some(p);
        }
        let rate = if gap > 0.0 { lim.u_max } else { lim.u_min };
        if rate * gap <= 0.0 {
            return None;
        }
        p.dv = rate * dt;
        p.n_full = (gap / p.dv) as usize;
        let v_full = v1 + p.n_full as f64 * p.dv;
        let k_full = 1 + p.n_full;
        if (target - v_full).abs() > SPEED_EPS {
            p.k_hold = k_full + 1;
            p.v_hold = target;
            p.s_hold = p.s_accel(k_full) + target * dt;
        } else {
            p.k_hold = k_full;
            p.v_hold = v_full;
            p.s_hold = p.s_accel(k_full);
        }
        Some(p)
    }

    /// Path length after k ≤ 1 + n_full steps.
    #[inline]
    fn s_accel(&self, k: usize) -> f64 {
        let j = (k - 1) as f64;
        self.dt * (self.v1 + j * self.v1 + self.dv * j * (j + 1.0) * 0.5)
    }

    /// Path length after k ≥ 1 steps.
    #[inline]
    fn s(&self, k: usize) -> f64 {
        if k >= self.k_hold {
            self.s_hold + self.v_hold * self.dt * (k - self.k_hold) as f64
        } else {
            self.s_accel(k)
        }
    }

    /// Speed after k ≥ 1 steps.
    #[inline]
    fn v(&self, k: usize) -> f64 {
        if k >= self.k_hold {
            self.v_hold
        } else {
            self.v1 + (k - 1) as f64 * self.dv
        }
    }
}

/// Reused buffers of [`check_plan`] (no allocation per call once warm).
#[derive(Debug, Clone, Default)]
pub struct Scratch {
    active: Vec<usize>,
    sm: Vec<f64>,
    vm: Vec<f64>,
    next: Vec<usize>,
    lip: Vec<f64>,
    /// The ego's path length and speed per step, when its profile has no closed form.
    ego_s: Vec<f64>,
    ego_v: Vec<f64>,
    /// The step from which each pair's speeds are all constant, and how far it is checked.
    steady: Vec<usize>,
    horizon: Vec<usize>,
    /// The others' spans for a plan checked some steps after it was made.
    aged_spans: Vec<Span>,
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

/// The smallest distance over a duration `dur` between a point moving at constant speed along
/// route `re` (path length and speed `ego` at the start) and the span of route `rm` between two
/// points moving at constant speeds (`low` and `high`: path length and speed each, low ≤ high
/// throughout), in closed form. The span's part on each leg of `rm` is a segment of a line whose
/// ends move at constant speed between break points (either end, or the ego, passing a corner);
/// on each piece the squared distance to it is, by where the point projects onto the line,
/// a quadratic in time, so its minimum is at an end of the piece or at the quadratic's vertex.
pub fn tail_min_span_distance(
    re: &Route,
    ego: (f64, f64),
    rm: &Route,
    low: (f64, f64),
    high: (f64, f64),
    dur: f64,
) -> f64 {
    let crossing = |s: f64, v: f64, corner: f64| {
        if s < corner && v > 0.0 {
            let t = (corner - s) / v;
            if t > 0.0 && t < dur {
                return t;
            }
        }
        dur
    };
    let mut cuts = [
        crossing(ego.0, ego.1, re.len),
        crossing(low.0, low.1, rm.len),
        crossing(high.0, high.1, rm.len),
        dur,
    ];
    cuts.sort_by(f64::total_cmp);
    let mut best = f64::INFINITY;
    let mut t0 = 0.0;
    for t1 in cuts {
        if t1 <= t0 {
            continue;
        }
        let mid = 0.5 * (t0 + t1);
        let pe = re.at(ego.0 + ego.1 * t0);
        let we = re.dir_at(ego.0 + ego.1 * mid) * ego.1;
        let (a_mid, b_mid) = (low.0 + low.1 * mid, high.0 + high.1 * mid);
        // Each leg's part of the span: an end of the span, or the leg's end (the corner).
        let legs = [
            (rm.start, rm.dir, f64::NEG_INFINITY, rm.len, 0.0),
            (rm.corner(), rm.then, rm.len, f64::INFINITY, rm.len),
        ];
        for (base, dir, from, to, offset) in legs {
            // (The second leg of a straight route starts infinitely far away.)
            if b_mid < from || a_mid > to || !base.x.is_finite() || !base.y.is_finite() {
                continue;
            }
            // Ends as (value at t0, rate), in path length along this leg from `base`.
            let lo = if a_mid >= from {
                (low.0 + low.1 * t0 - offset, low.1)
            } else {
                (from - offset, 0.0)
            };
            let hi = if b_mid <= to {
                (high.0 + high.1 * t0 - offset, high.1)
            } else {
                (to - offset, 0.0)
            };
            // The ego in this leg's frame: along it (σ) and across it (h), both affine in time.
            let rel = pe - base;
            let sig = (rel.dot(&dir), we.dot(&dir));
            let h = (dir.x * rel.y - dir.y * rel.x, dir.x * we.y - dir.y * we.x);
            best = best.min(min_distance_to_moving_segment(sig, h, lo, hi, t1 - t0));
        }
        t0 = t1;
    }
    best
}

/// The smallest distance over [0, `dur`] from a point at (σ, h) = (sig.0 + sig.1·t,
/// h.0 + h.1·t) in a line's frame to the segment [lo, hi] of the line (each end affine in t,
/// lo ≤ hi): the squared distance is h² plus the squared gap along the line (lo − σ before the
/// segment, σ − hi past it, 0 on it), each regime an interval of t and a quadratic on it.
fn min_distance_to_moving_segment(
    sig: (f64, f64),
    h: (f64, f64),
    lo: (f64, f64),
    hi: (f64, f64),
    dur: f64,
) -> f64 {
    let at = |f: (f64, f64), t: f64| f.0 + f.1 * t;
    // The regimes change where σ crosses an end (each difference is affine: one crossing).
    let root = |f: (f64, f64)| {
        if f.1 != 0.0 {
            let t = -f.0 / f.1;
            if t > 0.0 && t < dur {
                return t;
            }
        }
        dur
    };
    let before = (lo.0 - sig.0, lo.1 - sig.1);
    let past = (sig.0 - hi.0, sig.1 - hi.1);
    let mut cuts = [root(before), root(past), dur];
    cuts.sort_by(f64::total_cmp);
    // min over [t0, t1] of x(t)² + y(t)² with x, y affine.
    let min_sq = |x: (f64, f64), y: (f64, f64), t0: f64, t1: f64| {
        let (a, b) = (x.1 * x.1 + y.1 * y.1, x.0 * x.1 + y.0 * y.1);
        let t = if a > 0.0 { (-b / a).clamp(t0, t1) } else { t0 };
        let (xt, yt) = (at(x, t), at(y, t));
        let (x1, y1) = (at(x, t1), at(y, t1));
        (xt * xt + yt * yt).min(x1 * x1 + y1 * y1)
    };
    let mut best = f64::INFINITY;
    let mut t0 = 0.0;
    for t1 in cuts {
        if t1 < t0 {
            continue;
        }
        let mid = 0.5 * (t0 + t1);
        let gap = if at(before, mid) > 0.0 {
            before
        } else if at(past, mid) > 0.0 {
            past
        } else {
            (0.0, 0.0)
        };
        best = best.min(min_sq(h, gap, t0, t1));
        t0 = t1;
        if t1 >= dur {
            break;
        }
    }
    best.sqrt()
}
