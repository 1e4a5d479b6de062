//! The prediction: where each other vehicle may be after k steps, and what the ego owes it.
//!
//! A vehicle moves along its route with the sampled-data dynamics v⁺ = clamp(v + a·Δt, 0, v_cap),
//! σ⁺ = σ + v⁺·Δt, its acceleration within [a_lo, a_hi] ([`AccBounds`]). Its path length σ after
//! k steps is monotone in every past acceleration, so the extremes come from bang profiles
//! ([`Bang`]): a_lo throughout is the lowest, a_hi throughout the highest.
//!
//! Who must avoid whom (RSS, Shalev-Shwartz, Shammah and Shashua 2017) sets what a plan is
//! checked against ([`Track::span`], [`Track::lowest`]):
//!
//! * A vehicle **ahead** on the ego's path may brake at a_lo at any time: whatever the ego does
//!   now, braking at U_min from the next step on must keep it behind that vehicle's lowest
//!   profile (the contingency of [`super::plan::contingency_ok`]). The plan itself is checked
//!   against the vehicle keeping its speed: the ego re-plans every step, and brakes when it does.
//! * A vehicle **behind** on the ego's path is responsible for not hitting the ego: within the
//!   response time ρ it may accelerate at a_hi, then it brakes by at least b_resp (or as hard as it
//!   can). A driver that cannot brake (bounds [0, 0], the paper's u_m = 0) keeps its speed.
//! * A vehicle not on the ego's path (a ramp vehicle before the merge point) is checked at its
//!   speed and, if it may accelerate, everywhere up to its highest profile: the ego must pass ahead
//!   of all of it or stay behind it.
//!
//! A `constant` driver has the bounds [0, 0]: every check is then the paper's prediction.

use crate::filter::cbf::{Mat2, Vec2};
use crate::filter::route::Route;

/// What another vehicle may do, as the look-ahead assumes: its acceleration along its route
/// within [`lo`, `hi`] (m/s²), its speed at most `v_max` (m/s; +∞: no bound), and whether it
/// reacts to the ego (RSS: behind the ego it responds; a `constant` driver never does, even one
/// that may brake).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AccBounds {
    pub lo: f64,
    pub hi: f64,
    pub v_max: f64,
    pub reacts: bool,
}

impl AccBounds {
    /// A vehicle that keeps its speed (the paper's u_m = 0).
    pub const CONSTANT: AccBounds = AccBounds {
        lo: 0.0,
        hi: 0.0,
        v_max: f64::INFINITY,
        reacts: false,
    };

    /// Any acceleration in `[lo, hi]`, speed unbounded, reacting as RSS has it.
    pub fn new(lo: f64, hi: f64) -> Self {
        AccBounds {
            lo,
            hi,
            v_max: f64::INFINITY,
            reacts: true,
        }
    }

    /// These bounds with each end clipped into the filter's envelope `[lo, hi]` (which holds 0).
    #[inline]
    pub fn clipped(self, env: [f64; 2]) -> Self {
        AccBounds {
            lo: self.lo.clamp(env[0], env[1]),
            hi: self.hi.clamp(env[0], env[1]),
            ..self
        }
    }
}

/// Where another vehicle is with respect to the ego's path.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// On the ego's path, ahead of it: it may brake, and the ego must be able to stay behind it.
    Ahead,
    /// On the ego's path, behind it: responsible for not hitting the ego (RSS).
    Behind,
    /// Not on the ego's path now (beside it, or joining it later at a merge point): the ego
    /// must keep clear of every place it may be. `ahead`: it joins the ego's path ahead of the
    /// ego, projected along the path (it will be a vehicle ahead, and may brake before it is).
    Merging { ahead: bool },
}

/// How vehicles behind the ego respond (RSS): within `steps` steps (the response time ρ), by
/// braking at least `brake` (m/s², positive).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Response {
    pub steps: usize,
    pub brake: f64,
}

/// One piece of a [`Bang`] profile: from step `k0`, speed `w0 + j·dv` and path length
/// `s0 + Δt·(j·w0 + dv·j(j+1)/2)` after j more steps.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Piece {
    k0: usize,
    s0: f64,
    w0: f64,
    dv: f64,
}

const MAX_PIECES: usize = 6;

/// The sampled-data dynamics v⁺ = clamp(v + a·Δt, 0, v_cap), σ⁺ = σ + v⁺·Δt from σ = 0, with
/// acceleration `a1` for the first `n1` steps and `a2` after, in closed form: per phase a ramp of
/// full steps, one partial step onto the speed limit it reaches, then holding it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bang {
    dt: f64,
    pieces: [Piece; MAX_PIECES],
    len: usize,
    /// The largest and the smallest speed the profile reaches.
    pub v_top: f64,
    pub v_bot: f64,
}

impl Bang {
    /// The profile from speed `v0` (≥ 0) with speed cap `v_cap` (≥ v0).
    pub fn new(dt: f64, v0: f64, v_cap: f64, a1: f64, n1: usize, a2: f64) -> Self {
        let mut b = Bang {
            dt,
            pieces: [Piece::default(); MAX_PIECES],
            len: 0,
            v_top: v0,
            v_bot: v0,
        };
        let (mut k, mut s, mut v) = (0usize, 0.0, v0);
        for (a, until) in [(a1, n1), (a2, usize::MAX)] {
            if k >= until {
                continue;
            }
            let dv = a * dt;
            let limit = if a > 0.0 { v_cap } else { 0.0 };
            let gap = limit - v;
            if dv == 0.0 || gap * dv <= 0.0 {
                hold(&mut b, &mut k, &mut s, v, until);
                continue;
            }
            b.push(k, s, v, dv);
            // Full steps that stay within the limit, within the phase.
            let full = if gap.is_finite() {
                (gap / dv) as usize
            } else {
                usize::MAX
            };
            let n = full.min(until - k);
            if n == usize::MAX - k {
                // Accelerating without bound for the rest of time.
                b.v_top = f64::INFINITY;
                return b;
            }
            let nf = n as f64;
            s += dt * (nf * v + dv * nf * (nf + 1.0) * 0.5);
            v += nf * dv;
            k += n;
            b.v_top = b.v_top.max(v);
            b.v_bot = b.v_bot.min(v);
            if k >= until {
                continue;
            }
            if (limit - v).abs() > 1e-12 {
                // One partial step onto the limit.
                b.push(k, s, v, limit - v);
                s += dt * limit;
                k += 1;
            }
            v = limit;
            b.v_top = b.v_top.max(v);
            b.v_bot = b.v_bot.min(v);
            if k < until {
                hold(&mut b, &mut k, &mut s, v, until);
            }
        }
        return b;

        /// Holds speed `v` from step `k` until step `until` (advancing k and s to it).
        fn hold(b: &mut Bang, k: &mut usize, s: &mut f64, v: f64, until: usize) {
            b.push(*k, *s, v, 0.0);
            if until != usize::MAX {
                *s += (until - *k) as f64 * v * b.dt;
                *k = until;
            }
        }
    }

    fn push(&mut self, k0: usize, s0: f64, w0: f64, dv: f64) {
        // A piece that starts where the last one does replaces it (a phase of zero steps).
        if self.len > 0 && self.pieces[self.len - 1].k0 == k0 {
            self.len -= 1;
        }
        self.pieces[self.len] = Piece { k0, s0, w0, dv };
        self.len += 1;
    }

    fn piece(&self, k: usize) -> &Piece {
        let mut i = 0;
        while i + 1 < self.len && self.pieces[i + 1].k0 <= k {
            i += 1;
        }
        &self.pieces[i]
    }

    /// Path length after `k` steps.
    #[inline]
    pub fn s(&self, k: usize) -> f64 {
        let p = self.piece(k);
        let j = (k - p.k0) as f64;
        p.s0 + self.dt * (j * p.w0 + p.dv * j * (j + 1.0) * 0.5)
    }

    /// The first step from which its speed no longer changes.
    #[inline]
    pub fn steady_step(&self) -> usize {
        let p = &self.pieces[self.len - 1];
        if p.dv == 0.0 {
            p.k0
        } else {
            usize::MAX
        }
    }

    /// The first step from which it stands still (None: it never stops).
    pub fn stop_step(&self) -> Option<usize> {
        let p = &self.pieces[self.len - 1];
        (p.w0 == 0.0 && p.dv == 0.0).then_some(p.k0)
    }

    /// Speed after `k` steps.
    #[inline]
    pub fn v(&self, k: usize) -> f64 {
        let p = self.piece(k);
        p.w0 + (k - p.k0) as f64 * p.dv
    }
}

/// Another vehicle as the look-ahead predicts it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Track {
    pub route: Route,
    /// Speed along the route (≥ 0).
    pub v: f64,
    /// What it may do (clipped into the filter's envelope).
    pub bounds: AccBounds,
    pub role: Role,
    /// z·Δt·√λ_max(S): the margin's growth per √step.
    pub spread: f64,
    /// Δt·|μ|: the margin's growth per step from the pair's mean disturbance.
    pub drift: f64,
    /// Its speed cap (at least its speed).
    cap: f64,
    /// A vehicle behind that can brake: when it responds (steps) and the acceleration it owes
    /// then (the weakest braking the rule allows, within what it can do).
    response: Option<(usize, f64)>,
}

impl Track {
    /// The track of a vehicle on `route` at speed `v` with `bounds` and `role`.
    pub fn new(
        route: Route,
        v: f64,
        bounds: AccBounds,
        role: Role,
        spread: f64,
        drift: f64,
        response: &Response,
    ) -> Self {
        let v = v.max(0.0);
        let owed = bounds.hi.min(bounds.lo.max(-response.brake));
        // Only a vehicle that reacts and can brake responds (a constant driver keeps its speed).
        let responds = role == Role::Behind && bounds.reacts && bounds.lo < 0.0;
        Track {
            route,
            v,
            bounds,
            role,
            spread,
            drift,
            cap: bounds.v_max.max(v),
            response: responds.then_some((response.steps, owed)),
        }
    }

    /// Whether it may speed up (its highest profile leaves its speed).
    #[inline]
    fn speeds_up(&self) -> bool {
        self.bounds.hi > 0.0 && self.cap > self.v
    }

    /// Its span is its constant-speed position (the plan check's closed-form path applies).
    #[inline]
    pub fn is_constant(&self) -> bool {
        match self.role {
            Role::Ahead => true,
            Role::Behind => self.response.is_none() && !self.speeds_up(),
            Role::Merging { .. } => !self.speeds_up(),
        }
    }

    /// Where a plan made `aged` steps ago checks it after k steps ([`Role`]): a vehicle ahead at
    /// its speed; one behind on its responsible profile (a_hi within the response time, counted
    /// from when the plan was made, then the braking it owes); one not on the path anywhere
    /// from its speed up to its highest profile.
    pub fn span(&self, dt: f64, aged: usize) -> Span {
        let (v, cap, b) = (self.v, self.cap, &self.bounds);
        let constant = Bang::new(dt, v, cap, 0.0, usize::MAX, 0.0);
        let rising = |n: usize, then: f64| {
            if self.speeds_up() || then != 0.0 {
                Bang::new(dt, v, cap, b.hi.max(0.0), n, then)
            } else {
                constant
            }
        };
        match (self.role, self.response) {
            (Role::Ahead, _) => Span {
                low: constant,
                high: constant,
            },
            (Role::Behind, Some((n, owed))) => {
                let p = rising(n.saturating_sub(aged), owed);
                Span { low: p, high: p }
            }
            (Role::Behind, None) => {
                let p = rising(usize::MAX, 0.0);
                Span { low: p, high: p }
            }
            (Role::Merging { .. }, _) => Span {
                low: constant,
                high: rising(usize::MAX, 0.0),
            },
        }
    }

    /// Whether it is behind the ego on its path and responds (RSS: not hitting the ego is its
    /// duty); then [`Track::span`] depends on the plan's age.
    #[inline]
    pub fn responds(&self) -> bool {
        self.response.is_some()
    }

    /// Its lowest profile, if it is ahead of the ego on its path (or joins it ahead of the ego)
    /// and may brake: braking at a_lo until it stops (the worst case the ego must be able to stay
    /// behind).
    pub fn lowest(&self, dt: f64) -> Option<Bang> {
        let ahead = matches!(self.role, Role::Ahead | Role::Merging { ahead: true });
        (ahead && self.bounds.lo < 0.0).then(|| {
            Bang::new(
                dt,
                self.v,
                self.cap,
                self.bounds.lo,
                usize::MAX,
                self.bounds.lo,
            )
        })
    }
}

/// The lowest and the highest path length a vehicle may have after k steps.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Span {
    pub low: Bang,
    pub high: Bang,
}

impl Span {
    /// The smallest and the largest speed either end reaches.
    #[inline]
    pub fn speeds(&self) -> (f64, f64) {
        (
            self.low.v_bot.min(self.high.v_bot),
            self.low.v_top.max(self.high.v_top),
        )
    }
}

/// The buffers of one prediction: the tracks, their spans when some vehicle is not checked at
/// its constant speed (the closed-form path of the plan check needs none), and the lowest
/// profiles of the vehicles ahead that may brake.
#[derive(Debug, Default)]
pub struct Prediction {
    pub tracks: Vec<Track>,
    spans: Vec<Span>,
    leaders: Vec<(usize, Bang)>,
}

impl Prediction {
    /// The scene of the ego on `ego` at speed `v` among these tracks (their spans and the
    /// leaders' lowest profiles computed here).
    pub fn scene<'a>(&'a mut self, ego: Route, v: f64, ids: Ids<'a>, dt: f64) -> Scene<'a> {
        self.spans.clear();
        if !self.tracks.iter().all(Track::is_constant) {
            self.spans.extend(self.tracks.iter().map(|t| t.span(dt, 0)));
        }
        self.leaders.clear();
        self.leaders.extend(
            self.tracks
                .iter()
                .enumerate()
                .filter_map(|(m, t)| t.lowest(dt).map(|b| (m, b))),
        );
        Scene::new(ego, v, &self.tracks, &self.spans, &self.leaders, ids)
    }
}

/// The ego and the others at the current state.
#[derive(Debug, Clone, Copy)]
pub struct Scene<'a> {
    pub ego: Route,
    /// The ego's speed along its route.
    pub v: f64,
    pub others: &'a [Track],
    /// Every other vehicle's span (empty when every one is checked at its constant speed).
    pub spans: &'a [Span],
    /// The vehicles ahead on the ego's path that may brake, with their lowest profiles.
    pub leaders: &'a [(usize, Bang)],
    pub ids: Ids<'a>,
    /// Every other vehicle is checked at its constant speed (the closed-form path applies).
    pub constant: bool,
    /// This scene's number, unique in the process: what a plan check keeps from one check of a
    /// scene to the next is kept for this number only.
    key: u64,
}

/// The last scene's number ([`Scene::key`]).
static SCENES: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);

impl<'a> Scene<'a> {
    /// The scene of `others` with their `spans` ([`Track::span`] of each, unaged; empty when
    /// every one is constant) and `leaders` ([`Track::lowest`] of each that has one).
    pub fn new(
        ego: Route,
        v: f64,
        others: &'a [Track],
        spans: &'a [Span],
        leaders: &'a [(usize, Bang)],
        ids: Ids<'a>,
    ) -> Self {
        let constant = others.iter().all(Track::is_constant);
        debug_assert!(constant || spans.len() == others.len());
        Scene {
            ego,
            v,
            others,
            spans,
            leaders,
            ids,
            constant,
            key: SCENES.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1,
        }
    }

    /// This scene's number and where its others and spans lie: equal for two scenes only when
    /// they are copies of one scene with the same others and spans (the fields are public).
    #[inline]
    pub(crate) fn key(&self) -> (u64, [usize; 4]) {
        let (o, s) = (self.others, self.spans);
        (
            self.key,
            [o.as_ptr() as usize, o.len(), s.as_ptr() as usize, s.len()],
        )
    }
}

/// Who the other vehicles of a scene are, so that a commitment to follow one survives a caller
/// that orders its arrays differently from one step to the next.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Ids<'a> {
    /// Their places are their identities (the simulator never reorders its vehicles).
    Index,
    /// One id per vehicle, in the order of the scene's others.
    Given(&'a [i64]),
    /// Unknown: a commitment to follow a vehicle is not carried to the next step (where the
    /// vehicle at that place may be another); stopping and going fastest still are.
    Unknown,
}

impl Ids<'_> {
    pub fn id(&self, m: usize) -> Option<i64> {
        match self {
            Ids::Index => Some(m as i64),
            Ids::Given(ids) => ids.get(m).copied(),
            Ids::Unknown => None,
        }
    }

    /// The place of vehicle `id` among `n`.
    pub fn find(&self, id: i64, n: usize) -> Option<usize> {
        match self {
            Ids::Index => usize::try_from(id).ok().filter(|&m| m < n),
            Ids::Given(ids) => ids.iter().take(n).position(|&i| i == id),
            Ids::Unknown => None,
        }
    }
}

/// z·Δt·√λ_max(S): the margin's growth per √step for a pair whose velocity disturbances sum to
/// covariance `s` (symmetric PSD).
pub fn spread(z: f64, dt: f64, s: &Mat2) -> f64 {
    let (a, b, c) = (s[(0, 0)], 0.5 * (s[(0, 1)] + s[(1, 0)]), s[(1, 1)]);
    let lambda = 0.5 * (a + c) + (0.25 * (a - c) * (a - c) + b * b).sqrt();
    z * dt * lambda.max(0.0).sqrt()
}

/// Lateral distance (m) within which another vehicle counts as on the ego's path.
pub const PATH_HALF_WIDTH: f64 = 1.0;
/// cos of the largest angle (5°) between two directions of travel that count as the same.
const SAME_DIRECTION: f64 = 0.996_194_698;

/// Whether the point `p` lies on the line through `base` along `dir` (within
/// [`PATH_HALF_WIDTH`]); if so, its signed path length along it.
#[inline]
fn along_line(p: Vec2, base: Vec2, dir: Vec2) -> Option<f64> {
    let d = p - base;
    let lateral = dir.x * d.y - dir.y * d.x;
    (lateral.abs() <= PATH_HALF_WIDTH).then(|| d.dot(&dir))
}

/// The role of a vehicle on `other` with respect to the ego on `ego` (both routes from the
/// vehicles' current positions).
pub fn role(ego: &Route, other: &Route) -> Role {
    let same = |a: Vec2, b: Vec2| a.dot(&b) >= SAME_DIRECTION;
    // Its direction of travel now (a route of length 0 starts on its second leg).
    let dir_now = if other.len > 0.0 {
        other.dir
    } else {
        other.then
    };
    if same(dir_now, ego.dir) {
        if let Some(s) = along_line(other.start, ego.start, ego.dir) {
            if s < 0.0 {
                return Role::Behind;
            }
            if s <= ego.len {
                return Role::Ahead;
            }
        }
    }
    if ego.len.is_finite() && same(dir_now, ego.then) {
        if let Some(s) = along_line(other.start, ego.corner(), ego.then) {
            // On the line of the ego's second leg: past the ego's corner it is ahead on the
            // ego's path; before it, it joins the ego's path at the ego's corner.
            if s >= 0.0 {
                return Role::Ahead;
            }
            return Role::Merging {
                ahead: -s < ego.len,
            };
        }
    }
    // A route that bends onto the ego's line joins the ego's path at its corner: ahead of the
    // ego when its corner, less the way left to it, lies ahead of the ego along the path.
    if other.len.is_finite() && same(other.then, ego.dir) {
        if let Some(c) = along_line(other.corner(), ego.start, ego.dir) {
            return Role::Merging {
                ahead: c - other.len > 0.0,
            };
        }
    }
    Role::Merging { ahead: false }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The dynamics stepped one step at a time.
    fn stepped(dt: f64, v0: f64, cap: f64, a1: f64, n1: usize, a2: f64, k: usize) -> (f64, f64) {
        let (mut s, mut v) = (0.0, v0);
        for j in 0..k {
            let a = if j < n1 { a1 } else { a2 };
            v = (v + a * dt).clamp(0.0, cap);
            s += v * dt;
        }
        (s, v)
    }

    #[test]
    fn bang_profiles_match_the_stepped_dynamics() {
        let dt = 0.1;
        let cases = [
            (20.0, 40.0, -8.0, usize::MAX, -8.0),
            (20.0, 25.0, 1.5, usize::MAX, 1.5),
            (20.0, 20.0, 1.5, usize::MAX, 1.5),
            (20.0, 25.0, 1.5, 10, -4.0),
            (20.0, 21.0, 2.0, 30, -4.0),
            (3.0, 30.0, 2.0, 5, -4.0),
            (0.0, 30.0, -5.0, usize::MAX, -5.0),
            (12.0, f64::INFINITY, 0.7, 7, -3.3),
            (12.0, f64::INFINITY, 0.0, 7, 0.0),
            (12.0, 12.0, 0.0, 0, -4.0),
        ];
        for (v0, cap, a1, n1, a2) in cases {
            let b = Bang::new(dt, v0, cap, a1, n1, a2);
            let (mut top, mut bot): (f64, f64) = (v0, v0);
            for k in 0..200 {
                let (s, v) = stepped(dt, v0, cap, a1, n1, a2, k);
                top = top.max(v);
                bot = bot.min(v);
                let what = format!("{v0} {cap} {a1} {n1} {a2} k={k}");
                assert!((b.s(k) - s).abs() < 1e-9, "{what}: {} vs {s}", b.s(k));
                assert!((b.v(k) - v).abs() < 1e-9, "{what}: v {} vs {v}", b.v(k));
            }
            assert!(b.v_top >= top - 1e-9, "v_top {} below {top}", b.v_top);
            assert!(b.v_bot <= bot + 1e-9, "v_bot {} above {bot}", b.v_bot);
        }
    }

    fn ramp_route(s: f64) -> Route {
        let th = 15f64.to_radians();
        let dir = Vec2::new(th.cos(), th.sin());
        Route {
            start: dir * s,
            dir,
            len: -s,
            then: Vec2::x(),
        }
    }

    #[test]
    fn roles_on_the_road() {
        let main = |x: f64| Route::straight(Vec2::new(x, 0.0), Vec2::x());
        let ego = main(-40.0);
        assert_eq!(role(&ego, &main(-10.0)), Role::Ahead);
        assert_eq!(role(&ego, &main(-60.0)), Role::Behind);
        // A ramp vehicle before the merge point is not on the ego's path yet: it joins it ahead
        // of the ego when it is nearer the merge point.
        assert_eq!(
            role(&ego, &ramp_route(-30.0)),
            Role::Merging { ahead: true }
        );
        assert_eq!(
            role(&ego, &ramp_route(-45.0)),
            Role::Merging { ahead: false }
        );
        // Beside on a parallel lane 3.5 m away, or oncoming: not on the path, never joining it.
        let beside = Route::straight(Vec2::new(-30.0, 3.5), Vec2::x());
        assert_eq!(role(&ego, &beside), Role::Merging { ahead: false });
        let oncoming = Route::straight(Vec2::new(0.0, 0.0), -Vec2::x());
        assert_eq!(role(&ego, &oncoming), Role::Merging { ahead: false });
        // An ego on the ramp: a main-road vehicle past the merge point is ahead on its path,
        // one before it joins it at the merge point, ahead of the ego when nearer to it.
        let ego = ramp_route(-30.0);
        assert_eq!(role(&ego, &main(10.0)), Role::Ahead);
        assert_eq!(role(&ego, &main(-20.0)), Role::Merging { ahead: true });
        assert_eq!(role(&ego, &main(-40.0)), Role::Merging { ahead: false });
        assert_eq!(role(&ego, &ramp_route(-50.0)), Role::Behind);
        assert_eq!(role(&ego, &ramp_route(-10.0)), Role::Ahead);
    }

    const RESP: Response = Response {
        steps: 10,
        brake: 4.0,
    };

    fn track(b: AccBounds, role: Role) -> Track {
        let r = Route::straight(Vec2::zeros(), Vec2::x());
        Track::new(r, 20.0, b, role, 0.0, 0.0, &RESP)
    }

    #[test]
    fn a_follower_responds_and_a_constant_driver_does_not() {
        let t = track(AccBounds::new(-8.0, 1.5), Role::Behind);
        assert!(t.responds() && !t.is_constant());
        let sp = t.span(0.1, 0);
        // 1 s at +1.5, then −4 until stopped: one profile, the span a point.
        let (s, v) = stepped(0.1, 20.0, f64::INFINITY, 1.5, 10, -4.0, 80);
        assert!((sp.high.s(80) - s).abs() < 1e-9 && (sp.high.v(80) - v).abs() < 1e-9);
        assert_eq!(sp.high.v(80), 0.0);
        assert_eq!(sp.low, sp.high);
        // A plan made 4 steps ago counts the response from then: 6 steps at +1.5.
        let aged = stepped(0.1, 20.0, f64::INFINITY, 1.5, 6, -4.0, 80).0;
        assert!((t.span(0.1, 4).high.s(80) - aged).abs() < 1e-9);
        // A constant driver cannot brake: it keeps its speed, and is the closed-form path's.
        let c = track(AccBounds::CONSTANT, Role::Behind);
        assert!(c.is_constant() && !c.responds());
        // Nor does one that may brake but does not react to the ego.
        let b = AccBounds {
            reacts: false,
            ..AccBounds::new(-8.0, 0.0)
        };
        assert!(!track(b, Role::Behind).responds());
        let c = c.span(0.1, 0);
        assert!((c.high.s(100) - 200.0).abs() < 1e-9 && (c.low.s(100) - 200.0).abs() < 1e-9);
    }

    #[test]
    fn a_vehicle_ahead_is_checked_at_its_speed_and_owes_its_lowest_profile() {
        let a = track(AccBounds::new(-5.0, 1.5), Role::Ahead);
        assert!(a.is_constant() && !a.responds());
        assert!((a.span(0.1, 0).high.s(50) - 100.0).abs() < 1e-9);
        // Braking at 5 m/s² from 20 m/s: 40 m (and 1 m of the semi-implicit steps).
        let low = a.lowest(0.1).unwrap();
        assert!(
            (low.s(200) - stepped(0.1, 20.0, f64::INFINITY, -5.0, 0, -5.0, 200).0).abs() < 1e-9
        );
        assert_eq!(low.v(40), 0.0);
        // One that cannot brake, or that is not ahead, has none.
        assert!(track(AccBounds::CONSTANT, Role::Ahead)
            .lowest(0.1)
            .is_none());
        assert!(track(AccBounds::new(-5.0, 1.5), Role::Behind)
            .lowest(0.1)
            .is_none());
    }

    #[test]
    fn a_merging_vehicle_spans_from_its_speed_to_its_highest_profile() {
        // At most 25 m/s: accelerates at 1.5 from 20 until then.
        let b = AccBounds {
            v_max: 25.0,
            ..AccBounds::new(-8.0, 1.5)
        };
        let t = Track::new(
            ramp_route(-30.0),
            20.0,
            b,
            Role::Merging { ahead: false },
            0.0,
            0.0,
            &RESP,
        );
        assert!(!t.is_constant() && !t.responds());
        let sp = t.span(0.1, 0);
        assert!((sp.low.s(60) - 120.0).abs() < 1e-9);
        assert!((sp.high.s(60) - stepped(0.1, 20.0, 25.0, 1.5, 0, 1.5, 60).0).abs() < 1e-9);
        // At its desired speed (an IDM driver's cap) it cannot speed up: a point.
        let idm = AccBounds { v_max: 20.0, ..b };
        let t = Track::new(
            ramp_route(-30.0),
            20.0,
            idm,
            Role::Merging { ahead: false },
            0.0,
            0.0,
            &RESP,
        );
        assert!(t.is_constant());
    }

    #[test]
    fn bounds_clip_into_the_envelope() {
        let b = AccBounds {
            v_max: 25.0,
            ..AccBounds::new(-8.0, 1.5)
        }
        .clipped([-5.0, 1.0]);
        assert_eq!((b.lo, b.hi, b.v_max), (-5.0, 1.0, 25.0));
        let c = AccBounds::CONSTANT.clipped([-5.0, 1.0]);
        assert_eq!((c.lo, c.hi), (0.0, 0.0));
        // Bounds outside the envelope collapse onto its nearest end.
        let d = AccBounds::new(-9.0, -7.0).clipped([-5.0, 2.0]);
        assert_eq!((d.lo, d.hi), (-5.0, -5.0));
    }
}
