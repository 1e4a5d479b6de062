//! What the plan check against the others' spans computes per vehicle and step that no plan
//! changes: where the vehicle's span lies on its route and the distance required there. One
//! decision checks and scores 10–20 plans against one scene, so [`KnownSpans`] computes each
//! (vehicle, step) once per scene and window age, when a check first needs it.

use crate::filter::lookahead::prediction::{Scene, Span, Track};
use crate::filter::route::SpanProbe;

/// One vehicle at one step of a window: its span ([`crate::filter::route::Route::span_probe`]),
/// the distance required, and the step's time.
#[derive(Debug, Clone, Copy)]
pub(super) struct SpanStep {
    pub(super) probe: SpanProbe,
    pub(super) need: f64,
    pub(super) at: f64,
    /// The [`KnownSpans`] stamp it was computed under (any other: not computed for this key).
    stamp: u64,
}

/// What the entries hold for: the scene ([`Scene::key`]), the window's age, and the bits of
/// R_safe, the constant margin and Δt.
type Key = ((u64, [usize; 4]), usize, [u64; 3]);

/// The steps computed so far for one scene, one window age and one check's parameters (a
/// decision checks windows of two ages at most: its own and the committed plan's).
#[derive(Debug, Clone, Default)]
pub struct KnownSpans {
    key: Option<Key>,
    /// The same, as the entries use them.
    aged_steps: usize,
    r_safe: f64,
    margin: f64,
    dt: f64,
    /// Raised at every new key: an entry of another stamp is stale, so nothing is cleared.
    stamp: u64,
    /// The others' spans for an aged window in which some vehicle responds (else the scene's).
    aged: Vec<Span>,
    /// Step k of vehicle m at k·M + m (M vehicles).
    steps: Vec<SpanStep>,
}

impl KnownSpans {
    /// Ready for checks of `scene` over windows aged `aged`: emptied when anything the entries
    /// depend on differs from what they hold for.
    pub(super) fn prepare(
        &mut self,
        scene: &Scene<'_>,
        aged: usize,
        r_safe: f64,
        margin: f64,
        dt: f64,
    ) {
        let key = (
            scene.key(),
            aged,
            [r_safe.to_bits(), margin.to_bits(), dt.to_bits()],
        );
        if self.key == Some(key) {
            return;
        }
        self.key = Some(key);
        (self.aged_steps, self.r_safe, self.margin, self.dt) = (aged, r_safe, margin, dt);
        self.stamp += 1;
        // A committed plan checked later counts the responses of the vehicles behind from when
        // it was made.
        self.aged.clear();
        if aged > 0 && scene.others.iter().any(Track::responds) {
            self.aged
                .extend(scene.others.iter().map(|t| t.span(dt, aged)));
        }
    }

    /// The others' spans for the prepared window age.
    #[inline]
    pub(super) fn spans<'s>(&'s self, scene: &'s Scene<'_>) -> &'s [Span] {
        if self.aged.is_empty() {
            scene.spans
        } else {
            &self.aged
        }
    }

    /// Vehicle `m` of `scene` at step `k` ([`Self::prepare`]d for the scene).
    #[inline]
    pub(super) fn step(&mut self, scene: &Scene<'_>, m: usize, k: usize) -> &SpanStep {
        let count = scene.others.len();
        let i = k * count + m;
        if self.steps.get(i).is_none_or(|s| s.stamp != self.stamp) {
            let s = self.compute(scene, m, k);
            if i >= self.steps.len() {
                self.steps
                    .resize((k + 1) * count, SpanStep { stamp: 0, ..s });
            }
            self.steps[i] = s;
        }
        &self.steps[i]
    }

    #[inline]
    fn compute(&self, scene: &Scene<'_>, m: usize, k: usize) -> SpanStep {
        let (t, sp) = (&scene.others[m], &self.spans(scene)[m]);
        let ka = (k + self.aged_steps) as f64;
        SpanStep {
            probe: t.route.span_probe(sp.low.s(k), sp.high.s(k)),
            need: self.r_safe + self.margin + t.spread * ka.sqrt() + t.drift * ka,
            at: k as f64 * self.dt,
            stamp: self.stamp,
        }
    }
}
