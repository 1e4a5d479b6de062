//! What every rule gets: the [`Context`] (what the filter computed at the state, and helpers),
//! and the [`Rule`] trait.

use crate::filter::call::{FilterInput, FilterStep};
use crate::filter::cbf::{nominal_cost, Agent, PairTerm, Vec2};
use crate::filter::config::{FilterConfig, InfeasibleMode};
use crate::filter::qp::{self, Interval};
use crate::filter::route::Route;

/// A filter rule: decides the step from the context. A rule may hold state (it lives as long
/// as its filter; [`Rule::reset`] starts an episode) and may call another rule (construct it,
/// or keep one, and call its `decide` with the same context).
pub trait Rule: Clone + std::fmt::Debug + Default {
    /// Whether the rule reads `FilterInput::routes`; the simulator fills them only then.
    const WANTS_ROUTES: bool = false;

    /// The decision at the state of `ctx`. Build the step with [`Context::step`] (or
    /// [`Context::cbf_qp`]), so that `active`, `alpha_min` and `alpha_dt_exceeds` mean the
    /// same in every mode.
    fn decide(&mut self, ctx: &Context<'_>) -> FilterStep;

    /// Forgets the rule's state (`SafetyFilter::reset`, every episode start).
    fn reset(&mut self) {
        *self = Self::default();
    }

    /// Whether the state is one the rule can be in under `cfg` (a restored state is checked
    /// with it, so that a tampered one raises instead of misbehaving).
    fn state_fits(&self, _cfg: &FilterConfig) -> bool {
        true
    }
}

/// What the filter computed at the state, shared by the rules.
#[derive(Debug, Clone, Copy)]
pub struct Context<'a> {
    pub cfg: &'a FilterConfig,
    /// k·Φ⁻¹(η).
    pub kz: f64,
    /// The call's input: the ego and its direction, the others, ū, the routes (if asked for).
    pub input: &'a FilterInput<'a>,
    /// The pairwise terms, one per other vehicle (in the order of `input.others`).
    pub terms: &'a [PairTerm],
    /// The effective bounds at the ego's speed (U_min/U_max and the speed limits over the step).
    pub lo: f64,
    pub hi: f64,
    /// The exact smallest feasible α at this state over all vehicles together (+∞: none).
    pub alpha_min: f64,
    /// ᾱ of this call (the input's, else the configured one).
    pub alpha_nominal: f64,
}

impl Context<'_> {
    /// ū of this call.
    #[inline]
    pub fn u_nominal(&self) -> f64 {
        self.input.u_nominal
    }

    /// ū clipped to the effective bounds (a step is `active` when its u differs from it).
    #[inline]
    pub fn clipped(&self) -> f64 {
        self.input.u_nominal.clamp(self.lo, self.hi)
    }

    /// The constraint set at `alpha` within the effective bounds.
    #[inline]
    pub fn interval(&self, alpha: f64) -> Interval {
        qp::feasible_interval(self.terms, alpha, self.lo, self.hi)
    }

    /// The deterministic least-violation action at `alpha` (no α works, or the set is empty).
    pub fn least_violation(&self, alpha: f64) -> f64 {
        qp::least_violation(
            self.terms,
            alpha,
            self.cfg.dt,
            self.lo,
            self.hi,
            self.input.u_nominal,
        )
    }

    /// What the configuration applies when the set at `alpha` is empty: least violation, or
    /// with `infeasible = "nominal"` ū clipped.
    pub fn infeasible_action(&self, alpha: f64) -> f64 {
        match self.cfg.infeasible {
            InfeasibleMode::LeastViolation => self.least_violation(alpha),
            InfeasibleMode::Nominal => self.clipped(),
        }
    }

    /// The step that applies `u` at `alpha`, `feasible` as the rule judged it; fields a rule
    /// adds to the step take their defaults (set them with `FilterStep { .., ..ctx.step(..) }`).
    #[inline]
    #[allow(clippy::needless_update)] // fields added to `Step` default here
    pub fn step(&self, u: f64, alpha: f64, feasible: bool) -> FilterStep {
        FilterStep {
            u,
            alpha,
            alpha_min: self.alpha_min,
            active: u != self.clipped(),
            feasible,
            alpha_dt_exceeds: alpha * self.cfg.dt > 1.0,
            ..FilterStep::default()
        }
    }

    /// The CBF-QP at `alpha`: ū projected onto the constraint set when it is non-empty, else
    /// the infeasible action (the step flagged infeasible).
    #[inline]
    pub fn cbf_qp(&self, alpha: f64) -> FilterStep {
        let set = self.interval(alpha);
        if set.is_nonempty() {
            let u = set.project(self.input.u_nominal).clamp(self.lo, self.hi);
            self.step(u, alpha, true)
        } else {
            self.step(self.infeasible_action(alpha), alpha, false)
        }
    }

    /// `step` with its `cost_nominal`: that of ū clipped to the bounds, at the step's α.
    #[inline]
    pub fn with_cost_nominal(&self, step: FilterStep) -> FilterStep {
        let inp = self.input;
        let acc = inp.dir * self.clipped();
        let (dt, shape) = (self.cfg.dt, self.cfg.shape(&inp.dir));
        let cost_nominal =
            nominal_cost(inp.ego, inp.others, self.terms, acc, step.alpha, dt, &shape);
        FilterStep {
            cost_nominal,
            ..step
        }
    }

    /// The pairwise term of an ego `e` moving along `dir` against `m`, with this filter's
    /// Δt, safe set (R_safe, or the ellipse aligned with `dir`) and k·z (e.g. at a predicted
    /// state).
    #[inline]
    pub fn pair_term(&self, e: &Agent, dir: &Vec2, m: &Agent) -> PairTerm {
        self.cfg.shape(dir).term(e, dir, m, self.cfg.dt, self.kz)
    }

    /// z = Φ⁻¹(η) (`kz` is k·z).
    pub fn z(&self) -> f64 {
        self.kz / self.cfg.chance.factor()
    }

    /// The ego one step ahead under the mean dynamics with acceleration `u` along its
    /// direction: v⁺ = v + u·Δt·t_e, p⁺ = p + v⁺·Δt (no noise, no speed limits).
    pub fn ego_after(&self, u: f64) -> Agent {
        let dt = self.cfg.dt;
        self.input.ego.after(self.input.dir * (u * dt), dt)
    }

    /// Other vehicle `i` one step ahead under the mean dynamics with its known or predicted
    /// acceleration (zero by default).
    pub fn other_after(&self, i: usize) -> Agent {
        let dt = self.cfg.dt;
        let m = &self.input.others[i];
        m.after(m.acc * dt, dt)
    }

    /// The ego's predicted route: the input's, else straight along its direction.
    pub fn ego_route(&self) -> Route {
        self.input.ego_route()
    }

    /// Other vehicle `i`'s predicted route: the input's, else straight along its velocity
    /// (along the ego's direction when it stands still).
    pub fn other_route(&self, i: usize) -> Route {
        self.input.other_route(i)
    }
}
