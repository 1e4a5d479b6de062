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
//!
//! Files: this one holds what the checks share (the limits, the window, the score, the tally);
//! [`check`] the entry points, which dispatch to the scene's check, `constant` (every other
//! vehicle at constant speed) or `spans`; `ego` the ego's profile in closed form; `contingency`
//! the check that braking keeps the ego behind the vehicles ahead.

mod check;
mod constant;
mod contingency;
mod ego;
mod known;
mod spans;

pub use check::{check_plan, score_plan};
pub use constant::tail_min_distance;
pub use contingency::{contingency_bound, contingency_holds, joiners_kept};
pub use spans::tail_min_span_distance;

use super::prediction::{Scene, Track};
use crate::filter::route::Route;
use ego::EgoProfile;
use known::KnownSpans;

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
    // A straight route's legs share one direction: the maximum over it once is the same.
    let legs = |r: &Route| if r.then == r.dir { 1 } else { 2 };
    let mut r: f64 = 0.0;
    for de in &[a.dir, a.then][..legs(a)] {
        for dm in &[b.dir, b.then][..legs(b)] {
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

/// A vehicle within reach in the spans check: the step it is sampled at next, how fast the
/// clearance to it can fall per step, the step from which its speeds and the ego's are all
/// constant, and how far it is checked.
#[derive(Debug, Clone, Copy)]
struct SpanPair {
    m: usize,
    next: usize,
    lip: f64,
    steady: usize,
    horizon: usize,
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
    /// The spans check's pairs within reach.
    pairs: Vec<SpanPair>,
    /// What the spans check computed per vehicle and step for the scene, for a fresh window
    /// and for an aged one.
    known: [KnownSpans; 2],
}
