//! The 1-D safety filter (the paper's reduction u_e = a·t_e): computes what every rule shares at
//! the state (the pairwise terms, the effective bounds, α*) and hands the decision to the rule
//! of its mode (`modes/`).

use std::sync::Arc;

use serde::{Deserialize, Serialize};
use statrs::distribution::{ContinuousCDF, Normal};

use super::cbf::{pair_term, Agent, PairTerm, Vec2};
use super::config::FilterConfig;
use super::lookahead::{self, AccBounds, Ids, Prediction, Response, Track};
use super::modes::{Context, Rule, RuleState};
use super::qp;
use super::route::{Route, Routes};
use crate::error::{check_finite, Error, Result};
use crate::names::{Fields, Value};

/// One call's input: the ego (moving along the unit direction `dir`), the others, ū,
/// optionally a per-call nominal ᾱ that overrides the configured one, and what a rule that looks
/// ahead reads: the predicted routes of every vehicle (filled by the simulator when the rule asks
/// for them, [`SafetyFilter::wants_routes`]; None otherwise, and a rule then derives straight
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

/// The look-ahead's check of a configuration.
pub(crate) fn lookahead_check(cfg: &FilterConfig) -> lookahead::Check {
    lookahead::Check {
        limits: lookahead::Limits {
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

/// The look-ahead's prediction of an input under `cfg` (`z` = Φ⁻¹(η)): every other vehicle's
/// track into `pred`, and the scene of the ego among them.
pub(crate) fn predict<'a>(
    inp: &FilterInput<'a>,
    cfg: &FilterConfig,
    z: f64,
    pred: &'a mut Prediction,
) -> lookahead::Scene<'a> {
    let tracks = &mut pred.tracks;
    let ego = inp.ego_route();
    let response = Response {
        steps: cfg.response_steps(),
        brake: cfg.response_brake,
    };
    tracks.clear();
    tracks.extend(inp.others.iter().enumerate().map(|(i, m)| {
        let route = inp.other_route(i);
        let bounds = inp.others_bounds.and_then(|b| b.get(i).copied()).map_or(
            AccBounds::new(cfg.others_acc_bounds[0], cfg.others_acc_bounds[1]),
            |b| b.clipped(cfg.others_acc_bounds),
        );
        Track::new(
            route,
            m.vel.norm(),
            bounds,
            lookahead::role(&ego, &route),
            lookahead::spread(z, cfg.dt, &(inp.ego.noise_cov + m.noise_cov)),
            cfg.dt * (inp.ego.noise_mean - m.noise_mean).norm(),
            &response,
        )
    }));
    pred.scene(ego, inp.ego.vel.dot(&inp.dir), inp.others_id, cfg.dt)
}

/// The outcome of one filter call, for an action `U`: f64 in the 1-D form ([`FilterStep`]),
/// Vec2 in the planar form ([`PlanarStep`]). Per-vehicle terms are in [`SafetyFilter::terms`],
/// the bounds used in [`SafetyFilter::bounds`].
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
    /// condition at `alpha` or go within R_safe under the mean one-step prediction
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

/// The safety filter: its configuration, the rule of its mode (with the rule's state), and the
/// per-vehicle terms of the last call. Its saved state ([`crate::snapshot`]) is the
/// configuration and the rule's state.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(into = "FilterState", try_from = "FilterState")]
pub struct SafetyFilter {
    /// Shared by the clones of a batch, like the simulator's scenario: every env reads the same
    /// cache lines (the configuration never changes after construction).
    pub(super) cfg: Arc<FilterConfig>,
    /// k·Φ⁻¹(η).
    pub(super) kz: f64,
    rule: RuleState,
    pub(super) terms: Vec<PairTerm>,
    /// The bounds of the last call: (lo, hi).
    pub(super) bounds: (f64, f64),
}

/// What a filter's saved state holds: the rest is derived (k·Φ⁻¹(η)) or the last call's output.
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct FilterState {
    config: FilterConfig,
    rule: RuleState,
}

impl From<SafetyFilter> for FilterState {
    fn from(f: SafetyFilter) -> Self {
        FilterState {
            config: *f.cfg,
            rule: f.rule,
        }
    }
}

impl TryFrom<FilterState> for SafetyFilter {
    type Error = Error;
    fn try_from(s: FilterState) -> Result<Self> {
        let mut f = SafetyFilter::new(s.config)?;
        if s.rule.mode() != s.config.mode || !s.rule.state_fits(&s.config) {
            return Err(Error::param(
                "filter.rule",
                format!("{:?}", s.rule),
                format!("the state of a `{}` rule", s.config.mode.name()),
            ));
        }
        f.rule = s.rule;
        Ok(f)
    }
}

impl SafetyFilter {
    pub fn new(cfg: FilterConfig) -> Result<Self> {
        cfg.validate()?;
        Ok(Self::from_valid(cfg))
    }

    /// A filter for a configuration already validated (a scenario's, by `Scenario::validate`).
    pub(crate) fn from_valid(cfg: FilterConfig) -> Self {
        let z = Normal::standard().inverse_cdf(cfg.eta);
        SafetyFilter {
            cfg: Arc::new(cfg),
            kz: cfg.chance.factor() * z,
            rule: RuleState::new(cfg.mode),
            terms: Vec::new(),
            bounds: (cfg.u_min, cfg.u_max),
        }
    }

    pub fn config(&self) -> &FilterConfig {
        &self.cfg
    }

    /// Forgets the rule's state (e.g. `paper` mode's α predicted for the next step).
    pub fn reset(&mut self) {
        self.rule.reset();
    }

    /// Whether the rule reads [`FilterInput::routes`]; the simulator fills them only then.
    #[inline]
    pub fn wants_routes(&self) -> bool {
        self.rule.wants_routes()
    }

    /// The per-vehicle terms of the last call, in the order of `others`.
    pub fn terms(&self) -> &[PairTerm] {
        &self.terms
    }

    /// The bounds on the action of the last call: the effective bounds (1-D), or the per-axis
    /// box [U_min, U_max] (planar). Before any call, the box.
    pub fn bounds(&self) -> (f64, f64) {
        self.bounds
    }

    /// The effective bounds on a for an ego at speed `v` ([`FilterConfig::effective_bounds`]).
    pub fn effective_bounds(&self, v: f64) -> (f64, f64) {
        self.cfg.effective_bounds(v)
    }

    pub(super) fn compute_terms(&mut self, ego: &Agent, dir: &Vec2, others: &[Agent]) {
        let (dt, r, kz) = (self.cfg.dt, self.cfg.r_safe, self.kz);
        self.terms.clear();
        self.terms
            .extend(others.iter().map(|m| pair_term(ego, dir, m, dt, r, kz)));
    }

    /// Whether some backup maneuver is valid at the input's state by its own first action
    /// (docs/design.md, "Look-ahead"): the randomized scenarios' start rule. No rule state is
    /// touched.
    pub fn backup_exists(&self, inp: &FilterInput<'_>) -> bool {
        let z = self.kz / self.cfg.chance.factor();
        lookahead::with_buffers(|pred, work| {
            let scene = predict(inp, &self.cfg, z, pred);
            work.backup_exists(&lookahead_check(&self.cfg), &scene, self.cfg.backup_steps())
        })
    }

    /// The exact smallest feasible α at a state, without filtering (no rule state is touched).
    pub fn alpha_min_at(&mut self, ego: &Agent, dir: &Vec2, others: &[Agent]) -> f64 {
        self.terms_and_alpha_min(ego, dir, others).0
    }

    /// Computes the terms and returns (α*, lo, hi) with the effective bounds it was found for.
    fn terms_and_alpha_min(
        &mut self,
        ego: &Agent,
        dir: &Vec2,
        others: &[Agent],
    ) -> (f64, f64, f64) {
        self.compute_terms(ego, dir, others);
        let (lo, hi) = self.cfg.effective_bounds(ego.vel.dot(dir));
        (qp::alpha_min(&self.terms, lo, hi), lo, hi)
    }

    /// Filters ū (1-D, u_e = a·t_e): the rule of the configured mode decides, given what is
    /// computed here. Inputs must be finite (the Python bindings check them): non-finite ones
    /// never panic, but what comes out of them is meaningless.
    pub fn filter(&mut self, inp: &FilterInput<'_>) -> FilterStep {
        let at = self.prepare(inp);
        let ctx = Self::context(&self.cfg, self.kz, &self.terms, inp, at);
        let step = self.rule.decide(&ctx);
        ctx.with_cost_nominal(step)
    }

    /// Filters ū with `rule` in place of the mode's (the same shared computation, another
    /// decision): a rule under development, before it is registered in `modes/`.
    pub fn filter_with<R: Rule>(&mut self, rule: &mut R, inp: &FilterInput<'_>) -> FilterStep {
        let at = self.prepare(inp);
        let ctx = Self::context(&self.cfg, self.kz, &self.terms, inp, at);
        let step = rule.decide(&ctx);
        ctx.with_cost_nominal(step)
    }

    /// The shared computation of a call: the terms, and (α*, lo, hi).
    fn prepare(&mut self, inp: &FilterInput<'_>) -> (f64, f64, f64) {
        let (alpha_min, lo, hi) = self.terms_and_alpha_min(inp.ego, &inp.dir, inp.others);
        self.bounds = (lo, hi);
        (alpha_min, lo, hi)
    }

    fn context<'a>(
        cfg: &'a FilterConfig,
        kz: f64,
        terms: &'a [PairTerm],
        input: &'a FilterInput<'a>,
        (alpha_min, lo, hi): (f64, f64, f64),
    ) -> Context<'a> {
        Context {
            cfg,
            kz,
            input,
            terms,
            lo,
            hi,
            alpha_min,
            alpha_nominal: input.alpha_nominal.unwrap_or(cfg.alpha),
        }
    }
}

/// A nominal ᾱ given for one call: finite and ≥ 0.
pub fn check_alpha_nominal(alpha: Option<f64>) -> Result<()> {
    if let Some(a) = alpha {
        check_finite("alpha_nominal", a)?;
        if a < 0.0 {
            return Err(Error::param("alpha_nominal", a, "alpha_nominal >= 0"));
        }
    }
    Ok(())
}

/// Bounds on the other vehicles' accelerations given for one call (`others_acc_bounds`, one
/// [lo, hi] per vehicle): finite, lo ≤ hi.
pub fn check_others_bounds(bounds: &[AccBounds]) -> Result<()> {
    for (i, b) in bounds.iter().enumerate() {
        let field = format!("others_acc_bounds[{i}]");
        if !(b.lo.is_finite() && b.hi.is_finite() && b.lo <= b.hi) {
            return Err(Error::param(
                field,
                format!("[{}, {}]", b.lo, b.hi),
                "finite [lo, hi] with lo <= hi",
            ));
        }
        if b.v_max.is_nan() || b.v_max < 0.0 {
            return Err(Error::param(field, b.v_max, "a speed cap >= 0"));
        }
    }
    Ok(())
}

/// The other vehicles' ids given for one call (`others_id`): distinct.
pub fn check_others_id(ids: &[i64]) -> Result<()> {
    for (i, id) in ids.iter().enumerate() {
        if ids[..i].contains(id) {
            return Err(Error::param(
                format!("others_id[{i}]"),
                id,
                "ids distinct from each other",
            ));
        }
    }
    Ok(())
}

/// The ego's direction of travel as the filter takes it (unit length); `field` names it.
pub fn unit_direction(field: &str, dir: Vec2) -> Result<Vec2> {
    let norm = dir.norm();
    if norm.is_finite() && norm > 1e-12 {
        Ok(dir / norm)
    } else {
        Err(Error::param(
            field,
            format!("[{}, {}]", dir.x, dir.y),
            "a non-zero vector",
        ))
    }
}
