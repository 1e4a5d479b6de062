//! Look-ahead: backup maneuvers and whether one keeps every vehicle at a distance over a horizon
//! (docs/design.md, "Look-ahead"). Pure functions of a predicted scene; the `backup` rule decides
//! with them and the randomized scenarios' start rule asks them whether a start is recoverable.
//!
//! Prediction. Each vehicle moves along its [`Route`]. The ego follows the sampled-data dynamics
//! of the simulator exactly (v⁺ = v + a·Δt within the effective bounds, σ⁺ = σ + v⁺·Δt); the others
//! keep their speed (or a known acceleration, speed clamped at 0). A backup maneuver is "reach
//! `target` as fast as the bounds allow, then hold it".
//!
//! Validity of a plan (one first action u, then a backup) over a window of N steps: for every step
//! k = 1..N and every other vehicle m, the predicted distance d_m(k) ≥ R_safe + c_m(k), with
//! c_m(k) = c₀ + z·Δt·√(k·λ_max(S_m)) + k·Δt·|μ_m| (S_m, μ_m: the pair's noise covariance and mean).
//! Once every speed is constant the rest of the window is checked in continuous time (the
//! minimum distance of two constant-speed polylines has a closed form per straight piece), with
//! the margin of the window's end; the sampled positions lie on those lines, so this is
//! conservative.
//!
//! The chance. The position error of a pair after k steps is δ_k = Δt·Σ ε, Gaussian with
//! covariance k·Δt²·S. Since ‖D + δ‖ ≥ ‖D‖ + n̂ᵀδ (n̂ = D/‖D‖), the distance falls more than
//! z·Δt·√(k·λ_max) below its prediction with probability at most 1 − Φ(z) = 1 − η, per step and
//! pair (exact, not a linearization). Over a window, the union bound gives at least
//! 1 − N·M·(1 − η) for the whole plan; the filter re-plans every step, so what matters in practice
//! is the next few steps, and the Monte Carlo test measures the horizon-wide frequency.

use crate::filter::cbf::Mat2;
use crate::filter::config::FilterConfig;
use crate::filter::predict::Route;
use crate::filter::safety::FilterInput;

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
    fn toward_fast(&self, v: f64, target: f64, inv_dt: f64) -> f64 {
        let lo = ((self.v_min - v) * inv_dt).max(self.u_min).min(self.u_max);
        let hi = ((self.v_max - v) * inv_dt).max(self.u_min).min(self.u_max);
        ((target - v) * inv_dt).clamp(lo, hi)
    }
    /// One step of the ego's speed, as the simulator takes it.
    #[inline]
    fn next_speed(&self, v: f64, a: f64) -> f64 {
        (v + a * self.dt).clamp(self.v_min.min(v), self.v_max.max(v))
    }
    /// The backup's action at speed `v`: towards `target` as fast as the bounds allow.
    #[inline]
    pub fn toward(&self, v: f64, target: f64) -> f64 {
        let (lo, hi) = self.bounds(v);
        ((target - v) / self.dt).clamp(lo, hi)
    }
}

/// Another vehicle as the look-ahead predicts it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Track {
    pub route: Route,
    /// Speed along the route (≥ 0) and its acceleration (speed clamped at 0).
    pub v: f64,
    pub a: f64,
    /// z·Δt·√λ_max(S): the margin's growth per √step.
    pub spread: f64,
    /// Δt·|μ|: the margin's growth per step from the pair's mean disturbance.
    pub drift: f64,
}

/// The ego and the others at the current state.
#[derive(Debug, Clone, Copy)]
pub struct Scene<'a> {
    pub ego: Route,
    /// The ego's speed along its route.
    pub v: f64,
    pub others: &'a [Track],
}

/// The check's parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Check {
    pub limits: Limits,
    pub r_safe: f64,
    /// Constant part c₀ of the margin (m).
    pub margin: f64,
}

impl Check {
    /// The check of a filter configuration.
    pub fn of(cfg: &FilterConfig) -> Self {
        Check {
            limits: Limits {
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
}

/// The ego's route: the input's, else straight along its direction.
pub fn ego_route(inp: &FilterInput<'_>) -> Route {
    match &inp.routes {
        Some(r) => r.ego,
        None => Route::straight(inp.ego.pos, inp.dir),
    }
}

/// Other vehicle `i`'s route: the input's, else straight along its velocity (along the ego's
/// direction when it stands still).
pub fn other_route(inp: &FilterInput<'_>, i: usize) -> Route {
    if let Some(r) = inp.routes.as_ref().and_then(|r| r.others.get(i)) {
        return *r;
    }
    let m = &inp.others[i];
    let speed = m.vel.norm();
    let dir = if speed > 0.0 { m.vel / speed } else { inp.dir };
    Route::straight(m.pos, dir)
}

/// The prediction of a filter input: the ego's route and speed along it, and every other
/// vehicle's track (into `tracks`, cleared first). `z` = Φ⁻¹(η).
pub fn predict(inp: &FilterInput<'_>, z: f64, dt: f64, tracks: &mut Vec<Track>) -> (Route, f64) {
    tracks.clear();
    tracks.extend(inp.others.iter().enumerate().map(|(i, m)| {
        let route = other_route(inp, i);
        Track {
            route,
            v: m.vel.norm(),
            a: m.acc.dot(&route.dir),
            spread: spread(z, dt, &(inp.ego.noise_cov + m.noise_cov)),
            drift: dt * (inp.ego.noise_mean - m.noise_mean).norm(),
        }
    }));
    (ego_route(inp), inp.ego.vel.dot(&inp.dir))
}

/// A backup maneuver, by the speed it goes to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Backup {
    /// v_min: stop (or slow to the lowest speed).
    Stop,
    /// v_max: go ahead of everything.
    Fastest,
    /// The speed of other vehicle m: fall in behind (or stay ahead of) it.
    Follow(usize),
}

impl Backup {
    /// The target speed at the current state.
    #[inline]
    pub fn target(self, lim: &Limits, scene: &Scene<'_>) -> f64 {
        match self {
            Backup::Stop => lim.v_min,
            Backup::Fastest => lim.v_max,
            Backup::Follow(m) => scene.others[m].v.clamp(lim.v_min, lim.v_max),
        }
    }
    /// The code reported per step (`backup`): 1 stop, 2 fastest, 3 + m follow vehicle m; 0 is
    /// "none".
    pub fn code(self) -> i64 {
        match self {
            Backup::Stop => 1,
            Backup::Fastest => 2,
            Backup::Follow(m) => 3 + m as i64,
        }
    }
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
    fn next(self) -> Option<Self> {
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
    let Window {
        steps: window,
        aged,
    } = window;
    let lim = &chk.limits;
    let dt = lim.dt;
    let n_others = scene.others.len();
    if n_others == 0 || window == 0 {
        return PlanCheck {
            valid: true,
            min_distance: f64::INFINITY,
        };
    }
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
    } = scratch;
    active.clear();
    for buf in [&mut *sm, &mut *vm, &mut *lip] {
        buf.clear();
        buf.resize(n_others, 0.0);
    }
    let mut min_d2 = f64::INFINITY;
    for (m, t) in scene.others.iter().enumerate() {
        vm[m] = t.v;
        let d0 = (scene.ego.start - t.route.start).norm();
        let v_m_hi = t.v.max(t.v + t.a.max(0.0) * t_end);
        let rel = if t.a == 0.0 {
            let mut r: f64 = 0.0;
            for de in [scene.ego.dir, scene.ego.then] {
                for dm in [t.route.dir, t.route.then] {
                    for ve in [v_lo, v_hi] {
                        r = r.max((de * ve - dm * t.v).norm());
                    }
                }
            }
            r
        } else {
            v_hi + v_m_hi
        };
        if d0 - rel * t_end > chk.r_safe + c_end(t) {
            continue;
        }
        // Accelerating others are sampled every step (their position is kept incrementally).
        lip[m] = if t.a == 0.0 {
            rel * dt + t.spread + t.drift
        } else {
            f64::INFINITY
        };
        active.push(m);
    }
    // Sampled phase: until the ego holds its target and every other speed is constant. With
    // the others at constant speed and the ego on a closed-form profile, each pair is sampled
    // on its own at the steps its clearance requires; otherwise step by step.
    let steady_others = active.iter().all(|&m| scene.others[m].a == 0.0);
    let profile = if steady_others {
        EgoProfile::new(lim, scene.v, u, target)
    } else {
        None
    };
    let (k, s, v) = if let Some(p) = profile {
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
            let d2 = (scene.ego.at(p.s(k)) - t.route.at(t.v * dt * k as f64)).norm_squared();
            min_d2 = min_d2.min(d2);
            let ka = (k + aged) as f64;
            let need = chk.r_safe + chk.margin + t.spread * ka.sqrt() + t.drift * ka;
            if d2 < need * need {
                return PlanCheck {
                    valid: false,
                    min_distance: min_d2.sqrt(),
                };
            }
            // Truncation (not `floor`, a libm call without SSE4.1): the clearance is ≥ 0.
            let skip = ((d2.sqrt() - need) / lip[m]) as usize;
            next[m] = k.saturating_add(skip.max(1));
        }
        for &m in active.iter() {
            sm[m] = scene.others[m].v * dt * k_end as f64;
        }
        (k_end, p.s(k_end), p.v(k_end))
    } else {
        match sampled_stepwise(
            chk,
            scene,
            u,
            target,
            window,
            aged,
            active,
            sm,
            vm,
            &mut min_d2,
        ) {
            Ok(end) => end,
            Err(failed) => return failed,
        }
    };
    // Constant-speed tail: the rest of the window in continuous time.
    let rest = (window - k) as f64 * dt;
    if rest > 0.0 {
        for &m in active.iter() {
            let t = &scene.others[m];
            let d = tail_min_distance(&scene.ego, s, v, &t.route, sm[m], vm[m], rest);
            min_d2 = min_d2.min(d * d);
            if d < chk.r_safe + c_end(t) {
                return PlanCheck {
                    valid: false,
                    min_distance: min_d2.sqrt(),
                };
            }
        }
    }
    PlanCheck {
        valid: true,
        min_distance: min_d2.sqrt(),
    }
}

/// The sampled phase step by step (others that accelerate): returns the step it ended at, the
/// ego's path length and speed there, or the failed check.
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
    min_d2: &mut f64,
) -> Result<(usize, f64, f64), PlanCheck> {
    let lim = &chk.limits;
    let dt = lim.dt;
    let inv_dt = 1.0 / dt;
    let (mut v, mut s, mut k, mut a) = (scene.v, 0.0, 0usize, u);
    loop {
        k += 1;
        v = lim.next_speed(v, a);
        s += v * dt;
        let ka = (k + aged) as f64;
        let mut others_steady = true;
        let pe = scene.ego.at(s);
        for &m in active {
            let t = &scene.others[m];
            if t.a != 0.0 && vm[m] > 0.0 {
                vm[m] = (vm[m] + t.a * dt).max(0.0);
                others_steady &= vm[m] == 0.0;
            }
            sm[m] += vm[m] * dt;
            let d2 = (pe - t.route.at(sm[m])).norm_squared();
            *min_d2 = min_d2.min(d2);
            let need = chk.r_safe + chk.margin + t.spread * ka.sqrt() + t.drift * ka;
            if d2 < need * need {
                return Err(PlanCheck {
                    valid: false,
                    min_distance: min_d2.sqrt(),
                });
            }
        }
        if k >= window {
            return Ok((k, s, v));
        }
        a = lim.toward_fast(v, target, inv_dt);
        let holding = (v - target).abs() <= SPEED_EPS || a == 0.0;
        if holding && others_steady {
            return Ok((k, s, v));
        }
    }
}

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

/// What the look-ahead decided at one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decision {
    /// The action to apply.
    pub u: f64,
    /// The backup committed after this step (None: no backup exists).
    pub backup: Option<Backup>,
    /// The first stage (the action proposed to the look-ahead) was applied unchanged.
    pub accepted: bool,
    /// The applied action keeps a valid backup under the prediction (false: no plan was valid
    /// and the step follows the committed backup, or no backup exists).
    pub valid: bool,
    /// Smallest predicted distance along the applied plan: the applied action and the committed
    /// backup (when no plan is valid: the plan that came closest to being valid, up to its
    /// first violation).
    pub min_distance: f64,
}

/// Bisection stops when the interval is this short (m/s²).
const BISECT_TOL: f64 = 1e-4;

/// The stateful part of the `backup` rule: the committed backup and how many steps of its
/// window are left (the plan checked at step t covers steps t+1..t+w; the next step checks the
/// same plan over w − 1, so the committed backup stays valid noise-free: recursive feasibility).
#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
pub struct Lookahead {
    commit: Option<(Backup, Window)>,
}

/// The reused buffers of the look-ahead: one set per thread rather than per filter, so that the
/// envs of a batch take turns with one set kept warm in the caches instead of streaming a set
/// each (every buffer is cleared before use: nothing carries over from one env to the next).
#[derive(Default)]
struct Buffers {
    tracks: Vec<Track>,
    work: Work,
}

/// The buffers a decision works in: the plan checks' and the candidates' order.
#[derive(Default)]
pub struct Work {
    scratch: Scratch,
    order: Vec<(f64, Backup)>,
}

thread_local! {
    static BUFFERS: std::cell::RefCell<Buffers> = std::cell::RefCell::new(Buffers::default());
}

/// Runs `f` with this thread's look-ahead buffers: the tracks to [`predict`] into, and the
/// [`Work`] that a decision on those tracks' scene works in.
pub fn with_buffers<R>(f: impl FnOnce(&mut Vec<Track>, &mut Work) -> R) -> R {
    BUFFERS.with_borrow_mut(|b| f(&mut b.tracks, &mut b.work))
}

impl Work {
    /// [`backup_exists`] in these buffers.
    pub fn backup_exists(&mut self, chk: &Check, scene: &Scene<'_>, steps: usize) -> bool {
        backup_exists(chk, scene, steps, &mut self.scratch)
    }
}

impl Lookahead {
    pub fn reset(&mut self) {
        self.commit = None;
    }

    /// Whether the committed plan's window lies within a window of `steps` steps (a restored
    /// state's check: a plan is committed over at most the configured window).
    pub fn commit_within(&self, steps: usize) -> bool {
        self.commit
            .is_none_or(|(_, w)| w.steps.checked_add(w.aged).is_some_and(|n| n <= steps))
    }

    pub fn committed(&self) -> Option<Backup> {
        self.commit.map(|(b, _)| b)
    }

    /// The candidates, the most speed kept first: v_max, each vehicle's speed (fastest first), v_min.
    fn fill_order(lim: &Limits, scene: &Scene<'_>, order: &mut Vec<(f64, Backup)>) {
        order.clear();
        order.push((lim.v_max, Backup::Fastest));
        for m in 0..scene.others.len() {
            let b = Backup::Follow(m);
            order.push((b.target(lim, scene), b));
        }
        order.push((lim.v_min, Backup::Stop));
        // Stable: ties keep the order above. total_cmp: speeds are finite here.
        order.sort_by(|a, b| b.0.total_cmp(&a.0));
    }

    /// The commit that still applies to this scene, with the window left at this step.
    fn live_commit(&self, n_others: usize) -> Option<(Backup, Window)> {
        match self.commit {
            Some((Backup::Follow(m), _)) if m >= n_others => None,
            Some((b, w)) => w.next().map(|w| (b, w)),
            None => None,
        }
    }

    /// Decides the action: `u0` (the first stage, within the bounds at the current speed) if
    /// some backup is valid after it over `window` steps; else the action closest to `u0` on the
    /// segment towards a valid backup's first action that keeps that backup valid; else, with a
    /// backup committed, that backup's action; else `u0`, flagged. `work`: buffers
    /// ([`with_buffers`]).
    pub fn decide(
        &mut self,
        chk: &Check,
        scene: &Scene<'_>,
        u0: f64,
        steps: usize,
        work: &mut Work,
    ) -> Decision {
        let window = Window::fresh(steps);
        let lim = chk.limits;
        let live = self.live_commit(scene.others.len());
        // The common, cheap case first: the committed backup stays valid after u0. Only when it
        // does not are the other candidates needed, and ordered.
        if let Some((b, _)) = live {
            let pc = check_plan(
                chk,
                scene,
                u0,
                b.target(&lim, scene),
                window,
                &mut work.scratch,
            );
            if pc.valid {
                return self.accept(u0, b, window, pc);
            }
        }
        Self::fill_order(&lim, scene, &mut work.order);
        self.decide_in(chk, scene, u0, window, live, work)
    }

    /// Applies `u0` unchanged and commits backup `b` with `window`.
    fn accept(&mut self, u0: f64, b: Backup, window: Window, pc: PlanCheck) -> Decision {
        self.commit = Some((b, window));
        Decision {
            u: u0,
            backup: Some(b),
            accepted: true,
            valid: true,
            min_distance: pc.min_distance,
        }
    }

    fn decide_in(
        &mut self,
        chk: &Check,
        scene: &Scene<'_>,
        u0: f64,
        window: Window,
        live: Option<(Backup, Window)>,
        work: &mut Work,
    ) -> Decision {
        let Work { scratch, order } = work;
        let order: &[(f64, Backup)] = order;
        let lim = chk.limits;
        // The failed plan that came closest, reported when no plan is valid.
        let mut closest = f64::NEG_INFINITY;
        // 1. The first stage with every other candidate (`decide` has tried the committed one).
        for &(target, b) in order {
            if live.is_some_and(|(c, _)| c == b) {
                continue;
            }
            let pc = check_plan(chk, scene, u0, target, window, scratch);
            if pc.valid {
                return self.accept(u0, b, window, pc);
            }
            closest = closest.max(pc.min_distance);
        }
        if let Some((b, w)) = live {
            let pc = check_plan(chk, scene, u0, b.target(&lim, scene), w, scratch);
            if pc.valid {
                return self.accept(u0, b, w, pc);
            }
        }
        // 2. The first stage is rejected: from each backup valid by its own first action, the
        //    action closest to u0 that keeps it valid; the closest of those.
        let mut best: Option<(f64, Backup, Window, PlanCheck)> = None;
        let anchors = live
            .iter()
            .map(|&(b, w)| (b.target(&lim, scene), b, w))
            .chain(order.iter().map(|&(t, b)| (t, b, window)));
        for (target, b, w) in anchors {
            let ub = lim.toward(scene.v, target);
            let pc = check_plan(chk, scene, ub, target, w, scratch);
            if !pc.valid {
                closest = closest.max(pc.min_distance);
                continue;
            }
            let (u, pc) = bisect(chk, scene, target, w, (ub, pc), u0, scratch);
            if best.is_none_or(|(bu, ..)| (u - u0).abs() < (bu - u0).abs()) {
                best = Some((u, b, w, pc));
            }
        }
        if let Some((u, b, w, pc)) = best {
            self.commit = Some((b, w));
            return Decision {
                u,
                backup: Some(b),
                accepted: false,
                valid: true,
                min_distance: pc.min_distance,
            };
        }
        // 3. Nothing is valid (noise beyond the margin, or an unrecoverable state).
        match live {
            Some((b, w)) => {
                self.commit = Some((b, w));
                Decision {
                    u: lim.toward(scene.v, b.target(&lim, scene)),
                    backup: Some(b),
                    accepted: false,
                    valid: false,
                    min_distance: closest,
                }
            }
            None => {
                self.commit = None;
                Decision {
                    u: u0,
                    backup: None,
                    accepted: false,
                    valid: false,
                    min_distance: closest,
                }
            }
        }
    }
}

/// On the segment from `good` (valid) to `u0` (invalid), the valid point closest to `u0`,
/// assuming the valid set is an interval (tested).
fn bisect(
    chk: &Check,
    scene: &Scene<'_>,
    target: f64,
    window: Window,
    good: (f64, PlanCheck),
    u0: f64,
    scratch: &mut Scratch,
) -> (f64, PlanCheck) {
    let (mut lo, mut lo_pc) = good;
    let mut hi = u0;
    while (hi - lo).abs() > BISECT_TOL {
        let mid = 0.5 * (lo + hi);
        let pc = check_plan(chk, scene, mid, target, window, scratch);
        if pc.valid {
            (lo, lo_pc) = (mid, pc);
        } else {
            hi = mid;
        }
    }
    (lo, lo_pc)
}

/// Whether some backup is valid at the scene by its own first action over `window` steps: the
/// randomized scenarios' recoverable-start rule.
pub fn backup_exists(chk: &Check, scene: &Scene<'_>, steps: usize, scratch: &mut Scratch) -> bool {
    let lim = chk.limits;
    let window = Window::fresh(steps);
    let targets = [lim.v_max, lim.v_min]
        .into_iter()
        .chain(scene.others.iter().map(|t| t.v.clamp(lim.v_min, lim.v_max)));
    for target in targets {
        let ub = lim.toward(scene.v, target);
        if check_plan(chk, scene, ub, target, window, scratch).valid {
            return true;
        }
    }
    false
}

/// z·Δt·√λ_max(S): the margin's growth per √step for a pair whose velocity disturbances sum to
/// covariance `s` (symmetric PSD).
pub fn spread(z: f64, dt: f64, s: &Mat2) -> f64 {
    let (a, b, c) = (s[(0, 0)], 0.5 * (s[(0, 1)] + s[(1, 0)]), s[(1, 1)]);
    let lambda = 0.5 * (a + c) + (0.25 * (a - c) * (a - c) + b * b).sqrt();
    z * dt * lambda.max(0.0).sqrt()
}
