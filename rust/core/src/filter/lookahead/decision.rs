//! The decision of mode `backup`: the first stage's action if some backup maneuver stays valid
//! after it; else the action closest to it that keeps one; else, when no plan is valid, the plan
//! that comes closest to being valid from the state the ego is in, re-chosen every step.
//!
//! Backup maneuvers: "reach speed v* as fast as the bounds allow, then hold it", for v* ∈
//! {v_max, each other vehicle's speed now, v_min} (go ahead of everything, fall in behind or stay
//! ahead of vehicle m, stop). The committed maneuver remembers the vehicle it follows by its id
//! ([`Ids`]), never by its place in the caller's arrays, and the age of its window, so that the
//! plan committed at step t is checked at t + 1 over the steps left with the margins it was first
//! checked with (recursive feasibility, noise-free, within the bounds).

use super::plan::{
    check_plan, contingency_bound, contingency_holds, joiners_kept, score_plan, Check, Limits,
    PlanCheck, Score, Scratch, Window,
};
use super::prediction::{Prediction, Scene};

/// A backup maneuver at one step, by the speed it goes to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Maneuver {
    /// v_min: stop (or slow to the lowest speed).
    Stop,
    /// v_max: go ahead of everything.
    Fastest,
    /// The speed now of other vehicle `m` (its index in this step's scene): fall in behind (or
    /// stay ahead of) it.
    Follow(usize),
}

impl Maneuver {
    /// The target speed at the current state.
    #[inline]
    pub fn target(self, lim: &Limits, scene: &Scene<'_>) -> f64 {
        match self {
            Maneuver::Stop => lim.v_min,
            Maneuver::Fastest => lim.v_max,
            Maneuver::Follow(m) => scene.others[m].v.clamp(lim.v_min, lim.v_max),
        }
    }

    /// The code reported per step (`backup`): 1 stop, 2 fastest, 3 + m follow vehicle m (its
    /// index in the step's input); 0 is "none".
    pub fn code(self) -> i64 {
        match self {
            Maneuver::Stop => 1,
            Maneuver::Fastest => 2,
            Maneuver::Follow(m) => 3 + m as i64,
        }
    }
}

/// A committed maneuver as it is remembered from one step to the next: the followed vehicle by
/// its id.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
enum Commitment {
    Stop,
    Fastest,
    Follow(i64),
}

/// What the look-ahead decided at one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decision {
    /// The action to apply.
    pub u: f64,
    /// The maneuver of the applied plan (None: no plan to report, as with no other vehicle).
    pub maneuver: Option<Maneuver>,
    /// The first stage (the action proposed to the look-ahead) passed it unchanged.
    pub accepted: bool,
    /// The applied plan is valid under the prediction, and after its action braking from the
    /// next step keeps the ego clear of the hardest braking of every vehicle ahead or joining
    /// ahead (false: no plan was, and the step applies the plan that came closest; or braking
    /// cannot keep it clear of one; or the action applied breaks a joiner's contingency).
    pub valid: bool,
    /// Smallest predicted distance along the applied plan (over its whole window when none was
    /// valid).
    pub min_distance: f64,
}

/// Bisection stops when the interval is this short (m/s²).
const BISECT_TOL: f64 = 1e-4;

/// The stateful part of the `backup` rule: the committed maneuver and how many steps of its
/// window are left (the plan checked at step t covers steps t+1..t+w; the next step checks the
/// same plan over w − 1, so the committed plan stays valid noise-free: recursive feasibility).
#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
pub struct Lookahead {
    commit: Option<(Commitment, Window)>,
}

/// The reused buffers of the look-ahead: one set per thread rather than per filter, so that the
/// envs of a batch take turns with one set kept warm in the caches instead of streaming a set
/// each (every buffer is cleared before use: nothing carries over from one env to the next).
#[derive(Default)]
struct Buffers {
    prediction: Prediction,
    work: Work,
}

/// The buffers a decision works in: the plan checks' and the candidates' order.
#[derive(Default)]
pub struct Work {
    scratch: Scratch,
    order: Vec<(f64, Maneuver)>,
}

thread_local! {
    static BUFFERS: std::cell::RefCell<Buffers> = std::cell::RefCell::new(Buffers::default());
}

/// Runs `f` with this thread's look-ahead buffers: the [`Prediction`] to predict into, and the
/// [`Work`] that a decision on its scene works in.
pub fn with_buffers<R>(f: impl FnOnce(&mut Prediction, &mut Work) -> R) -> R {
    BUFFERS.with_borrow_mut(|b| f(&mut b.prediction, &mut b.work))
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

    /// The committed maneuver in `scene` (None: none, or the vehicle it follows is not there).
    pub fn committed(&self, scene: &Scene<'_>) -> Option<Maneuver> {
        self.commit.and_then(|(c, _)| Self::maneuver(c, scene))
    }

    fn maneuver(c: Commitment, scene: &Scene<'_>) -> Option<Maneuver> {
        match c {
            Commitment::Stop => Some(Maneuver::Stop),
            Commitment::Fastest => Some(Maneuver::Fastest),
            Commitment::Follow(id) => scene.ids.find(id, scene.others.len()).map(Maneuver::Follow),
        }
    }

    /// Commits maneuver `b` of `scene` with `window` (a follow commitment the scene cannot name
    /// is dropped).
    fn commit(&mut self, b: Maneuver, window: Window, scene: &Scene<'_>) {
        self.commit = match b {
            Maneuver::Stop => Some((Commitment::Stop, window)),
            Maneuver::Fastest => Some((Commitment::Fastest, window)),
            Maneuver::Follow(m) => scene.ids.id(m).map(|id| (Commitment::Follow(id), window)),
        };
    }

    /// The candidates, the most speed kept first: v_max, each vehicle's speed (fastest first), v_min.
    fn fill_order(lim: &Limits, scene: &Scene<'_>, order: &mut Vec<(f64, Maneuver)>) {
        order.clear();
        order.push((lim.v_max, Maneuver::Fastest));
        for m in 0..scene.others.len() {
            let b = Maneuver::Follow(m);
            order.push((b.target(lim, scene), b));
        }
        order.push((lim.v_min, Maneuver::Stop));
        // Stable: ties keep the order above. total_cmp: speeds are finite here.
        order.sort_by(|a, b| b.0.total_cmp(&a.0));
    }

    /// The commitment that still applies to this scene, with the window left at this step.
    fn live_commit(&self, scene: &Scene<'_>) -> Option<(Maneuver, Window)> {
        let (c, w) = self.commit?;
        Some((Self::maneuver(c, scene)?, w.next()?))
    }

    /// Decides the action: `u0` (the first stage, within the bounds at the current speed) if
    /// some backup is valid after it over `steps` steps; else the action closest to `u0` on the
    /// segment towards a valid backup's first action that keeps that backup valid; else the plan
    /// that comes closest to valid ([`Score::better_than`]). `work`: buffers ([`with_buffers`]).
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
        let live = self.live_commit(scene);
        // The common, cheap case first: u0 keeps what the vehicles ahead that may brake are owed
        // and the committed backup stays valid after it. Only when it does not are the bound on
        // every action (a bisection per vehicle ahead) and the other candidates needed.
        let u0_owed = contingency_holds(chk, scene, u0, steps);
        let committed_valid_after = |work: &mut Work, u: f64| {
            let (b, _) = live?;
            let pc = check_plan(
                chk,
                scene,
                u,
                b.target(&lim, scene),
                window,
                &mut work.scratch,
            );
            pc.valid.then_some((b, pc))
        };
        if u0_owed {
            if let Some((b, pc)) = committed_valid_after(work, u0) {
                return self.accept(u0, b, window, pc, scene);
            }
        }
        let (lo, hi) = lim.bounds(scene.v);
        let (cap, owed) = contingency_bound(chk, scene, lo, hi, steps);
        // For the vehicles ahead on the path, the actions that keep the contingency form an
        // interval from `lo`: when u0 keeps it, every action up to u0 does, whatever the
        // bisection's last step fell short by. (For a vehicle joining ahead they need not:
        // `Self::owing` checks the applied action against it.)
        let cap = if u0_owed { cap.max(u0) } else { cap };
        let first = u0.min(cap);
        let owing = |d: Decision| {
            let checked = u0_owed && d.u == u0;
            Self::owing(chk, scene, steps, d, first == u0, owed, checked)
        };
        if !u0_owed {
            if let Some((b, pc)) = committed_valid_after(work, first) {
                return owing(self.accept(first, b, window, pc, scene));
            }
        }
        Self::fill_order(&lim, scene, &mut work.order);
        owing(self.decide_in(chk, scene, first, cap, window, live, work))
    }

    /// `d` with the first stage counted as accepted only if it was not capped, and valid only if
    /// its action keeps what every vehicle ahead or joining ahead is owed.
    ///
    /// `checked`: the action is u0, which was checked against every one. Any other action lies
    /// at or below the bound, which keeps the contingency of every vehicle ahead on the path
    /// when one can be kept (`owed`). A vehicle joining ahead is different: the actions that
    /// keep its contingency need not form an interval ([`contingency_bound`]), so the action is
    /// checked against each such vehicle. The action stays as decided; only its validity is
    /// reported as it is.
    #[allow(clippy::too_many_arguments)] // the decision's inputs, all of them used
    fn owing(
        chk: &Check,
        scene: &Scene<'_>,
        steps: usize,
        mut d: Decision,
        uncapped: bool,
        owed: bool,
        checked: bool,
    ) -> Decision {
        d.accepted &= uncapped;
        d.valid = d.valid && (checked || (owed && joiners_kept(chk, scene, d.u, steps)));
        d
    }

    /// Applies `u0` (the first stage's action) and commits backup `b` with `window`.
    fn accept(
        &mut self,
        u0: f64,
        b: Maneuver,
        window: Window,
        pc: PlanCheck,
        scene: &Scene<'_>,
    ) -> Decision {
        Decision {
            accepted: true,
            ..self.apply(u0, b, window, true, pc.min_distance, scene)
        }
    }

    /// Applies `u` and commits backup `b` with `window`; `valid`: the plan is valid. The step
    /// counts as not accepted ([`Self::accept`] marks the first stage's own).
    fn apply(
        &mut self,
        u: f64,
        b: Maneuver,
        window: Window,
        valid: bool,
        min_distance: f64,
        scene: &Scene<'_>,
    ) -> Decision {
        self.commit(b, window, scene);
        Decision {
            u,
            maneuver: Some(b),
            accepted: false,
            valid,
            min_distance,
        }
    }

    /// The rest of [`Self::decide`]: `u0` the first stage's action within `cap` (what the
    /// vehicles ahead are owed, [`contingency_bound`]), every first action tried at most `cap`.
    #[allow(clippy::too_many_arguments)] // the decision's inputs, all of them used
    fn decide_in(
        &mut self,
        chk: &Check,
        scene: &Scene<'_>,
        u0: f64,
        cap: f64,
        window: Window,
        live: Option<(Maneuver, Window)>,
        work: &mut Work,
    ) -> Decision {
        let Work { scratch, order } = work;
        let order: &[(f64, Maneuver)] = order;
        let lim = chk.limits;
        // 1. The first stage with every other candidate (`decide` has tried the committed one).
        for &(target, b) in order {
            if live.is_some_and(|(c, _)| c == b) {
                continue;
            }
            let pc = check_plan(chk, scene, u0, target, window, scratch);
            if pc.valid {
                return self.accept(u0, b, window, pc, scene);
            }
        }
        if let Some((b, w)) = live {
            let pc = check_plan(chk, scene, u0, b.target(&lim, scene), w, scratch);
            if pc.valid {
                return self.accept(u0, b, w, pc, scene);
            }
        }
        // 2. The first stage is rejected: from each backup valid by its own first action, the
        //    action closest to u0 that keeps it valid; the closest of those.
        let mut best: Option<(f64, Maneuver, Window, PlanCheck)> = None;
        let anchors = live
            .iter()
            .map(|&(b, w)| (b.target(&lim, scene), b, w))
            .chain(order.iter().map(|&(t, b)| (t, b, window)));
        for (target, b, w) in anchors {
            let ub = lim.toward(scene.v, target).min(cap);
            let pc = check_plan(chk, scene, ub, target, w, scratch);
            if !pc.valid {
                continue;
            }
            let (u, pc) = bisect(chk, scene, target, w, (ub, pc), u0, scratch);
            if best.is_none_or(|(bu, ..)| (u - u0).abs() < (bu - u0).abs()) {
                best = Some((u, b, w, pc));
            }
        }
        if let Some((u, b, w, pc)) = best {
            return self.apply(u, b, w, true, pc.min_distance, scene);
        }
        // 3. No plan is valid (a human beyond the bounds, noise beyond the margin, or a start
        //    with no way out): from this state, the plan that comes closest to valid. A committed
        //    plan that is nearly valid (it keeps R_safe and the noise part of the margin, and
        //    lost only the constant part c₀, as noise does by millimetres) is kept: following
        //    it is what recovers when the humans keep to the bounds. Otherwise the committed
        //    plan is tried first, over the steps left of its window (so that it wins ties and
        //    keeps ageing while it is followed), then each maneuver after its own first action
        //    and after u0. The choice is made afresh at every step; the chosen plan is
        //    committed, to be checked first at the next one.
        // The committed plan's score seeds the choice: it is the first candidate.
        let mut chosen: Option<(Score, f64, Maneuver, Window, f64)> = None;
        if let Some((b, w)) = live {
            let target = b.target(&lim, scene);
            let u = lim.toward(scene.v, target).min(cap);
            if let Some((score, dist)) = score_plan(chk, scene, u, target, w, scratch, None) {
                if score.clearance >= -chk.margin {
                    return self.apply(u, b, w, false, dist, scene);
                }
                chosen = Some((score, u, b, w, dist));
            }
        }
        let candidates = order
            .iter()
            .flat_map(|&(t, b)| [(t, b, window, None), (t, b, window, Some(u0))]);
        for (target, b, w, first) in candidates {
            let u = first
                .unwrap_or_else(|| lim.toward(scene.v, target))
                .min(cap);
            let rival = chosen.as_ref().map(|c| &c.0);
            if let Some((score, dist)) = score_plan(chk, scene, u, target, w, scratch, rival) {
                chosen = Some((score, u, b, w, dist));
            }
        }
        match chosen {
            Some((_, u, b, w, dist)) => self.apply(u, b, w, false, dist, scene),
            None => {
                self.commit = None;
                Decision {
                    u: u0,
                    maneuver: None,
                    accepted: false,
                    valid: false,
                    min_distance: f64::INFINITY,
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

/// Whether some backup is valid at the scene by its own first action over `steps` steps: the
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
