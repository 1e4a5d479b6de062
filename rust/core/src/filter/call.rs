//! What one filter call takes and gives: its input ([`FilterInput`]) and its outcome ([`Step`],
//! [`FilterStep`] in the 1-D form, [`PlanarStep`] in the planar one). The filter
//! (`filter/safety.rs`) and the rules of its modes (`filter/modes/`) both read them, so they
//! live below both.

use serde::{Deserialize, Serialize};

use super::cbf::{Agent, Vec2};
use super::lookahead::{AccBounds, Ids};
use super::route::{Route, Routes};
use crate::names::{Fields, Value};

/// One call's input: the ego (moving along the unit direction `dir`), the others, ū,
/// optionally a per-call nominal ᾱ that overrides the configured one, and what a rule that looks
/// ahead reads: the predicted routes of every vehicle (filled by the simulator when the rule asks
/// for them, [`SafetyFilter::wants_routes`](crate::filter::SafetyFilter::wants_routes); None otherwise, and a rule then derives straight
/// lines), the bounds on each other vehicle's acceleration (None: the configured envelope for
/// every one), and who the others are (their ids).
#[derive(Debug, Clone, Copy)]
pub struct FilterInput<'a> {
    pub ego: &'a Agent,
    pub dir: Vec2,
    pub others: &'a [Agent],
    pub u_nominal: f64,
    pub alpha_nominal: Option<f64>,
    pub routes: Option<Routes<'a>>,
    pub others_bounds: Option<&'a [AccBounds]>,
    pub others_id: Ids<'a>,
}

impl<'a> FilterInput<'a> {
    /// The input of one call without what only a look-ahead reads: no routes, the configured
    /// envelope for every other vehicle, the others' identities unknown.
    pub fn new(ego: &'a Agent, dir: Vec2, others: &'a [Agent], u_nominal: f64) -> Self {
        FilterInput {
            ego,
            dir,
            others,
            u_nominal,
            alpha_nominal: None,
            routes: None,
            others_bounds: None,
            others_id: Ids::Unknown,
        }
    }

    /// The ego's route: the input's, else straight along its direction.
    pub fn ego_route(&self) -> Route {
        match &self.routes {
            Some(r) => r.ego,
            None => Route::straight(self.ego.pos, self.dir),
        }
    }

    /// Other vehicle `i`'s route: the input's, else straight along its velocity (along the ego's
    /// direction when it stands still).
    pub fn other_route(&self, i: usize) -> Route {
        if let Some(r) = self.routes.as_ref().and_then(|r| r.others.get(i)) {
            return *r;
        }
        let m = &self.others[i];
        let speed = m.vel.norm();
        let dir = if speed > 0.0 { m.vel / speed } else { self.dir };
        Route::straight(m.pos, dir)
    }
}

/// The outcome of one filter call, for an action `U`: f64 in the 1-D form ([`FilterStep`]),
/// Vec2 in the planar form ([`PlanarStep`]). Per-vehicle terms are in [`SafetyFilter::terms`](crate::filter::SafetyFilter::terms),
/// the bounds used in [`SafetyFilter::bounds`](crate::filter::SafetyFilter::bounds).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Step<U> {
    /// The applied acceleration.
    pub u: U,
    /// The α used at this step.
    pub alpha: f64,
    /// The exact smallest feasible α at this state (+∞ when none exists).
    pub alpha_min: f64,
    /// `u` differs from ū clipped to the bounds.
    pub active: bool,
    /// The constraint set at `alpha` was non-empty (in `adaptive` mode also: α* < ∞).
    pub feasible: bool,
    /// α·Δt > 1: the continuous-time condition no longer implies discrete-time safety.
    pub alpha_dt_exceeds: bool,
    /// Mode `backup`: the maneuver of the applied plan (0 none, 1 stop, 2 fastest, 3 + m follow
    /// vehicle m; [`super::lookahead::Maneuver::code`]), whether the first stage (the adaptive
    /// action) passed the look-ahead unchanged, and the smallest predicted distance along the
    /// applied plan (+∞ in the other modes).
    pub backup: i64,
    pub backup_accepted: bool,
    pub backup_min_distance: f64,
    /// 1.0 when ū itself (clipped to the bounds), applied for the step, would break the filter's
    /// condition at `alpha` or go inside the safe set (within R_safe; with `safe_set =
    /// "ellipse"`, inside the ellipse) under the mean one-step prediction
    /// ([`super::cbf::nominal_cost`]); else 0.0. The counterfactual cost of the policy's own
    /// action, where the env's `cost` is the measured one of the applied action.
    pub cost_nominal: f64,
}

impl<U: Default> Default for Step<U> {
    fn default() -> Self {
        Step {
            u: U::default(),
            alpha: 0.0,
            alpha_min: 0.0,
            active: false,
            feasible: false,
            alpha_dt_exceeds: false,
            backup: 0,
            backup_accepted: false,
            backup_min_distance: f64::INFINITY,
            cost_nominal: 0.0,
        }
    }
}

/// The outcome of one 1-D filter call.
pub type FilterStep = Step<f64>;
/// The outcome of one planar filter call.
pub type PlanarStep = Step<Vec2>;

impl<U> Step<U> {
    /// The decision's fields but the action: `f(record key, info key, value)` each (see
    /// [`FilterStep::visit_fields`]); the same in the 1-D and the planar form.
    #[inline(always)] // see `StepInfo::visit`
    pub fn visit_decision(&self, f: &mut impl FnMut(&'static str, &'static str, Value)) {
        f("alpha", "alpha", self.alpha.into());
        f("alpha_min", "alpha_min", self.alpha_min.into());
        f("active", "filter_active", self.active.into());
        f("feasible", "feasible", self.feasible.into());
        f(
            "alpha_dt_exceeds",
            "alpha_dt_exceeds",
            self.alpha_dt_exceeds.into(),
        );
        f("backup", "backup", self.backup.into());
        f(
            "backup_accepted",
            "backup_accepted",
            self.backup_accepted.into(),
        );
        f(
            "backup_min_distance",
            "backup_min_distance",
            self.backup_min_distance.into(),
        );
        f("cost_nominal", "cost_nominal", self.cost_nominal.into());
    }
}

impl FilterStep {
    /// The one field list of a step: `f(record key, info key, value)` per field, where the record
    /// key names it in simulator step records and rollouts and the info key in an env's `info`
    /// dict. A field added here (in [`Step::visit_decision`]) reaches every such dict and column.
    #[inline(always)] // see `StepInfo::visit`
    pub fn visit_fields(&self, f: &mut impl FnMut(&'static str, &'static str, Value)) {
        f("u", "u_safe", self.u.into());
        self.visit_decision(f);
    }
}

impl Fields for FilterStep {
    fn visit(&self, f: &mut impl FnMut(&'static str, Value)) {
        self.visit_fields(&mut |key, _, v| f(key, v));
    }
}
