//! The 1-D safety filter (the paper's reduction u_e = a·t_e): computes what every rule shares at
//! the state (the pairwise terms, the effective bounds, α*) and hands the decision to the rule
//! of its mode (`modes/`). What a call takes and gives ([`FilterInput`], [`FilterStep`]) is in
//! `call.rs`, below both the filter and the rules.

use std::sync::Arc;

use serde::{Deserialize, Serialize};
use statrs::distribution::{ContinuousCDF, Normal};

use super::call::{FilterInput, FilterStep};
use super::cbf::{Agent, PairTerm, Shape, Vec2};
use super::config::FilterConfig;
use super::lookahead::{self, AccBounds};
use super::modes::backup::{lookahead_check, predict};
use super::modes::{Context, Rule, RuleState};
use super::qp;
use crate::error::{check_finite, Error, Result};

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
/// Beside the filter, not in `snapshot.rs`: it reads private fields (see `snapshot.rs`).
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

    /// The terms of ego `ego` moving along `dir` against `others` under `shape` (the set of
    /// the call: [`FilterConfig::shape`]).
    pub(super) fn compute_terms(
        &mut self,
        ego: &Agent,
        dir: &Vec2,
        others: &[Agent],
        shape: &Shape,
    ) {
        let (dt, kz) = (self.cfg.dt, self.kz);
        self.terms.clear();
        self.terms
            .extend(others.iter().map(|m| shape.term(ego, dir, m, dt, kz)));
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
        self.compute_terms(ego, dir, others, &self.cfg.shape(dir));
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
