//! The safety filter: takes the nominal acceleration ū and returns the minimally modified safe one.
//!
//! Modes (DESIGN.md): `none` clips ū to the bounds; `fixed` is the traditional CBF with α = ᾱ;
//! `paper` is the paper's Algorithm 1 as printed (α for the next step from a forward-kinematics
//! prediction, per-vehicle α_feasible); `adaptive` (default) uses the exact smallest feasible α*
//! over all vehicles together at the current state, α = max(ᾱ, α*).

use serde::{Deserialize, Serialize};
use statrs::distribution::{ContinuousCDF, Normal};

use crate::cbf::{pair_term, Agent, ChanceMode, PairTerm, Vec2};
use crate::error::{check_finite, Error, Result};
use crate::names::{Fields, Value};
use crate::qp::{self, QpOutcome, QpProblem};

crate::names::named_enum! {
    /// How α is chosen at each step.
    #[derive(Default)]
    pub enum FilterMode: "mode" {
        None = "none",
        Fixed = "fixed",
        Paper = "paper",
        #[default]
        Adaptive = "adaptive",
    }
}

crate::names::named_enum! {
    /// What the filter applies when the constraint set at its α is empty.
    #[derive(Default)]
    pub enum InfeasibleMode: "infeasible" {
        /// The deterministic least-violation action (minimax of the normalized violations over
        /// the bounds), the library's behaviour.
        #[default]
        LeastViolation = "least_violation",
        /// ū clipped to the bounds: a traditional CBF-QP that fails and hands ū through (the
        /// validity study's "nominal" comparison).
        Nominal = "nominal",
    }
}

/// The filter's parameters (SI units). Defaults are the paper's validity-test values.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FilterConfig {
    /// Minimum allowed centre distance R_safe (m).
    pub r_safe: f64,
    /// Confidence level η ∈ (0, 1).
    pub eta: f64,
    /// Time step Δt (s).
    pub dt: f64,
    /// Acceleration bounds U_min < U_max (m/s²).
    pub u_min: f64,
    pub u_max: f64,
    /// Nominal CBF parameter ᾱ ≥ 0 (1/s).
    pub alpha: f64,
    pub mode: FilterMode,
    pub chance: ChanceMode,
    /// Speed limits kept over the step: v + a·Δt ∈ [v_min, v_max] (m/s).
    pub v_min: f64,
    pub v_max: f64,
    /// What is applied when the constraint set at α is empty (`least_violation`, `nominal`).
    pub infeasible: InfeasibleMode,
}

impl Default for FilterConfig {
    fn default() -> Self {
        FilterConfig {
            r_safe: 8.0,
            eta: 0.99,
            dt: 0.1,
            u_min: -5.0,
            u_max: 3.0,
            alpha: 1.0,
            mode: FilterMode::Adaptive,
            chance: ChanceMode::Exact,
            v_min: 0.0,
            v_max: 40.0,
            infeasible: InfeasibleMode::LeastViolation,
        }
    }
}

impl FilterConfig {
    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<()> {
        for (name, x) in [
            ("r_safe", self.r_safe),
            ("eta", self.eta),
            ("dt", self.dt),
            ("u_min", self.u_min),
            ("u_max", self.u_max),
            ("alpha", self.alpha),
            ("v_min", self.v_min),
            ("v_max", self.v_max),
        ] {
            check_finite(name, x)?;
        }
        if self.r_safe <= 0.0 {
            return Err(Error::param("r_safe", self.r_safe, "r_safe > 0"));
        }
        if !(self.eta > 0.0 && self.eta < 1.0) {
            return Err(Error::param("eta", self.eta, "0 < eta < 1"));
        }
        if self.dt <= 0.0 {
            return Err(Error::param("dt", self.dt, "dt > 0"));
        }
        if self.u_min >= self.u_max {
            return Err(Error::param(
                "u_min",
                self.u_min,
                format!("u_min < u_max = {}", self.u_max),
            ));
        }
        if self.alpha < 0.0 {
            return Err(Error::param("alpha", self.alpha, "alpha >= 0"));
        }
        if self.v_min > self.v_max {
            return Err(Error::param(
                "v_min",
                self.v_min,
                format!("v_min <= v_max = {}", self.v_max),
            ));
        }
        Ok(())
    }
}

/// One call's input: the ego (moving along the unit direction `dir`), the others, ū and,
/// optionally, a per-call nominal ᾱ that overrides the configured one.
#[derive(Debug, Clone, Copy)]
pub struct FilterInput<'a> {
    pub ego: &'a Agent,
    pub dir: Vec2,
    pub others: &'a [Agent],
    pub u_nominal: f64,
    pub alpha_nominal: Option<f64>,
}

/// The outcome of one 1-D filter call. Per-vehicle terms are in [`SafetyFilter::terms`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FilterStep {
    /// The applied acceleration.
    pub u: f64,
    /// The α used at this step.
    pub alpha: f64,
    /// The exact smallest feasible α at this state (+∞ when none exists).
    pub alpha_min: f64,
    /// `u` differs from ū clipped to the effective bounds.
    pub active: bool,
    /// The constraint set at `alpha` was non-empty (in `adaptive` mode also: α* < ∞).
    pub feasible: bool,
    /// α·Δt > 1: the continuous-time condition no longer implies discrete-time safety.
    pub alpha_dt_exceeds: bool,
    /// The effective acceleration bounds (U_min/U_max and the speed limits over the step).
    pub lo: f64,
    pub hi: f64,
}

impl FilterStep {
    /// The one field list of a step: `f(record key, info key, value)` per field, where the record
    /// key names it in simulator step records and rollouts and the info key in an env's `info`
    /// dict. A field added here reaches every such dict and column.
    pub fn visit_fields(&self, f: &mut impl FnMut(&'static str, &'static str, Value)) {
        f("u", "u_safe", self.u.into());
        f("alpha", "alpha", self.alpha.into());
        f("alpha_min", "alpha_min", self.alpha_min.into());
        f("active", "filter_active", self.active.into());
        f("feasible", "feasible", self.feasible.into());
        f(
            "alpha_dt_exceeds",
            "alpha_dt_exceeds",
            self.alpha_dt_exceeds.into(),
        );
    }
}

impl Fields for FilterStep {
    fn visit(&self, f: &mut impl FnMut(&'static str, Value)) {
        self.visit_fields(&mut |key, _, v| f(key, v));
    }
}

/// The outcome of one planar filter call.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanarStep {
    pub u: Vec2,
    pub alpha: f64,
    pub alpha_min: f64,
    pub feasible: bool,
    pub active: bool,
    pub alpha_dt_exceeds: bool,
}

/// The safety filter. Stateful only in `paper` mode (the α predicted for the next step).
#[derive(Debug, Clone)]
pub struct SafetyFilter {
    cfg: FilterConfig,
    /// k·Φ⁻¹(η).
    kz: f64,
    /// `paper` mode: the largest α_feasible that Algorithm 1 predicted for this step (−∞: none).
    paper_next_fea: f64,
    terms: Vec<PairTerm>,
}

impl SafetyFilter {
    pub fn new(cfg: FilterConfig) -> Result<Self> {
        cfg.validate()?;
        let z = Normal::standard().inverse_cdf(cfg.eta);
        Ok(SafetyFilter {
            cfg,
            kz: cfg.chance.factor() * z,
            paper_next_fea: f64::NEG_INFINITY,
            terms: Vec::new(),
        })
    }

    pub fn config(&self) -> &FilterConfig {
        &self.cfg
    }

    /// Forgets the state of `paper` mode.
    pub fn reset(&mut self) {
        self.paper_next_fea = f64::NEG_INFINITY;
    }

    /// The per-vehicle terms of the last call, in the order of `others`.
    pub fn terms(&self) -> &[PairTerm] {
        &self.terms
    }

    /// The effective bounds on a for an ego at speed `v`: [U_min, U_max] intersected with
    /// v + a·Δt ∈ [v_min, v_max]; when the speed is already outside the limits, the bound that
    /// brings it back fastest (never an empty interval).
    pub fn effective_bounds(&self, v: f64) -> (f64, f64) {
        let c = &self.cfg;
        // max/min rather than clamp: a NaN speed (bad input to the core API) gives the box, not a panic.
        let lo = ((c.v_min - v) / c.dt).max(c.u_min).min(c.u_max);
        let hi = ((c.v_max - v) / c.dt).max(c.u_min).min(c.u_max);
        (lo, hi)
    }

    fn compute_terms(&mut self, ego: &Agent, dir: &Vec2, others: &[Agent]) {
        let (dt, r, kz) = (self.cfg.dt, self.cfg.r_safe, self.kz);
        self.terms.clear();
        self.terms
            .extend(others.iter().map(|m| pair_term(ego, dir, m, dt, r, kz)));
    }

    /// The exact smallest feasible α at a state, without filtering (no mode state is touched).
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
        let (lo, hi) = self.effective_bounds(ego.vel.dot(dir));
        (qp::alpha_min(&self.terms, lo, hi), lo, hi)
    }

    /// Filters ū (1-D, u_e = a·t_e). Inputs must be finite (the Python bindings check them):
    /// non-finite ones never panic, but what comes out of them is meaningless.
    pub fn filter(&mut self, inp: &FilterInput<'_>) -> FilterStep {
        let (alpha_min, lo, hi) = self.terms_and_alpha_min(inp.ego, &inp.dir, inp.others);
        let alpha_nom = inp.alpha_nominal.unwrap_or(self.cfg.alpha);
        let clipped = inp.u_nominal.clamp(lo, hi);
        let alpha = match self.cfg.mode {
            FilterMode::None | FilterMode::Fixed => alpha_nom,
            // The prediction made at the previous step, against this step's ᾱ.
            FilterMode::Paper => alpha_nom.max(self.paper_next_fea),
            FilterMode::Adaptive if alpha_min.is_finite() => alpha_nom.max(alpha_min),
            FilterMode::Adaptive => alpha_nom,
        };
        let set = qp::feasible_interval(&self.terms, alpha, lo, hi);
        // DESIGN.md: when no α works (α* = ∞, some h ≤ 0) adaptive mode flags the step
        // infeasible and applies least violation, even if the set at ᾱ happens to be non-empty.
        let no_alpha = self.cfg.mode == FilterMode::Adaptive && !alpha_min.is_finite();
        let feasible = !no_alpha && set.is_nonempty();
        let u = if self.cfg.mode == FilterMode::None {
            clipped
        } else if feasible {
            set.project(inp.u_nominal).clamp(lo, hi)
        } else if self.cfg.infeasible == InfeasibleMode::Nominal {
            clipped
        } else {
            qp::least_violation(&self.terms, alpha, self.cfg.dt, lo, hi, inp.u_nominal)
        };
        if self.cfg.mode == FilterMode::Paper {
            self.paper_next_fea = self.paper_predict_alpha(inp, u);
        }
        FilterStep {
            u,
            alpha,
            alpha_min,
            feasible,
            active: u != clipped,
            alpha_dt_exceeds: alpha * self.cfg.dt > 1.0,
            lo,
            hi,
        }
    }

    /// Algorithm 1, as printed: predict the next state by forward kinematics (the ego with the
    /// applied u, the others with their known or predicted acceleration, zero by default; no
    /// noise), compute each vehicle's α_feasible there with the effective bounds at the
    /// predicted speed, and return max_m α_feasible (−∞ without one); the next step applies
    /// max(ᾱ, that). Vehicles with predicted h ≤ 0 have no boundary value and are skipped, as the
    /// paper does not treat them.
    fn paper_predict_alpha(&self, inp: &FilterInput<'_>, u: f64) -> f64 {
        let dt = self.cfg.dt;
        let mut ego = *inp.ego;
        ego.vel += inp.dir * (u * dt);
        ego.pos += ego.vel * dt;
        let (lo, hi) = self.effective_bounds(ego.vel.dot(&inp.dir));
        let mut next = f64::NEG_INFINITY;
        for m in inp.others {
            let mut mp = *m;
            mp.vel += m.acc * dt;
            mp.pos += mp.vel * dt;
            let term = pair_term(&ego, &inp.dir, &mp, dt, self.cfg.r_safe, self.kz);
            let (fea, _) = term.boundary_alphas(lo, hi);
            if fea.is_finite() {
                next = next.max(fea);
            }
        }
        next
    }

    /// The planar form (u ∈ R², per-axis bounds [U_min, U_max]; the paper's Theorem 1 before the
    /// reduction). The QP is solved by Clarabel and α* found by bisection on the monotone
    /// feasibility, each step checked exactly by [`qp::planar_feasible`]. Speed limits are not applied (they are defined along a lane).
    pub fn filter_planar(
        &mut self,
        ego: &Agent,
        others: &[Agent],
        u_nominal: Vec2,
        alpha_nominal: Option<f64>,
    ) -> Result<PlanarStep> {
        let mode = self.cfg.mode;
        if mode == FilterMode::Paper {
            return Err(Error::param(
                "mode",
                "\"paper\"",
                "\"none\", \"fixed\" or \"adaptive\" for the planar form",
            ));
        }
        // Terms with dir = x̂ give T and h; A's x component. A's y component is −2Δt·Δy.
        self.compute_terms(ego, &Vec2::x(), others);
        let dt = self.cfg.dt;
        let rows: Vec<[f64; 2]> = others
            .iter()
            .map(|m| {
                let d = ego.pos - m.pos;
                [-2.0 * dt * d.x, -2.0 * dt * d.y]
            })
            .collect();
        let alpha_nom = alpha_nominal.unwrap_or(self.cfg.alpha);
        let (lo, hi) = (self.cfg.u_min, self.cfg.u_max);
        let clipped = Vec2::new(u_nominal.x.clamp(lo, hi), u_nominal.y.clamp(lo, hi));
        let problem = |alpha: f64| QpProblem {
            x_nom: vec![u_nominal.x, u_nominal.y],
            lo: vec![lo; 2],
            hi: vec![hi; 2],
            g_rows: rows.iter().map(|r| r.to_vec()).collect(),
            g: self.terms.iter().map(|t| t.b(alpha)).collect(),
        };
        let mut g = vec![0.0; rows.len()];
        let mut feasible_at = |alpha: f64| {
            for (gk, t) in g.iter_mut().zip(&self.terms) {
                *gk = t.b(alpha);
            }
            qp::planar_feasible(&rows, &g, lo, hi)
        };
        let alpha_min = if self.terms.iter().any(|t| t.h <= 0.0) {
            f64::INFINITY
        } else {
            bisect_alpha_min(&mut feasible_at, alpha_nom)
        };
        let alpha = if mode == FilterMode::Adaptive && alpha_min.is_finite() {
            alpha_nom.max(alpha_min)
        } else {
            alpha_nom
        };
        // As in the 1-D filter: no α at all (some h ≤ 0) is infeasible in adaptive mode.
        let no_alpha = mode == FilterMode::Adaptive && !alpha_min.is_finite();
        let feasible = !no_alpha && feasible_at(alpha);
        let nominal = !feasible && self.cfg.infeasible == InfeasibleMode::Nominal;
        let u = if mode == FilterMode::None || nominal {
            clipped
        } else {
            // At α = α* the set can be a single point, where an interior-point solver may not
            // converge; least violation then finds that point.
            match feasible.then(|| qp::solve_clarabel(&problem(alpha))) {
                Some(QpOutcome::Solved(x)) => Vec2::new(x[0].clamp(lo, hi), x[1].clamp(lo, hi)),
                _ => planar_least_violation(&rows, &self.terms, alpha, dt, lo, hi, u_nominal),
            }
        };
        Ok(PlanarStep {
            u,
            alpha,
            alpha_min,
            feasible,
            active: (u - clipped).norm() > 1e-7,
            alpha_dt_exceeds: alpha * dt > 1.0,
        })
    }
}

/// The smallest α ≥ 0 with `feasible(α)`, for a monotone predicate; +∞ when even α = 1e12 fails.
pub fn bisect_alpha_min(mut feasible: impl FnMut(f64) -> bool, start: f64) -> f64 {
    if feasible(0.0) {
        return 0.0;
    }
    let mut hi = start.max(1.0);
    while !feasible(hi) {
        hi *= 4.0;
        if hi > 1e12 {
            return f64::INFINITY;
        }
    }
    let mut lo = 0.0;
    for _ in 0..200 {
        if hi - lo <= 1e-10 * (1.0 + hi) {
            break;
        }
        let mid = 0.5 * (lo + hi);
        if feasible(mid) {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    hi
}

/// Planar least violation: minimize s subject to (A_m·u − b_m)/w_m ≤ s and the box, with a tiny
/// pull toward ū so that the minimizer is unique. Solved by Clarabel; ū clipped if it fails.
fn planar_least_violation(
    rows: &[[f64; 2]],
    terms: &[PairTerm],
    alpha: f64,
    dt: f64,
    lo: f64,
    hi: f64,
    u_nom: Vec2,
) -> Vec2 {
    use clarabel::algebra::CscMatrix;
    use clarabel::solver::{
        DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
    };
    let clipped = Vec2::new(u_nom.x.clamp(lo, hi), u_nom.y.clamp(lo, hi));
    let reg = 1e-6;
    let pm = CscMatrix::new(
        3,
        3,
        vec![0, 1, 2, 2],
        vec![0, 1],
        vec![2.0 * reg, 2.0 * reg],
    );
    let q = [-2.0 * reg * u_nom.x, -2.0 * reg * u_nom.y, 1.0];
    let mut dense: Vec<Vec<f64>> = Vec::new();
    let mut b = Vec::new();
    for (r, t) in rows.iter().zip(terms) {
        let w = (2.0 * dt * t.dist).max(f64::MIN_POSITIVE);
        dense.push(vec![r[0] / w, r[1] / w, -1.0]);
        b.push(t.b(alpha) / w);
    }
    for i in 0..2 {
        let mut up = vec![0.0; 3];
        up[i] = 1.0;
        dense.push(up);
        b.push(hi);
        let mut down = vec![0.0; 3];
        down[i] = -1.0;
        dense.push(down);
        b.push(-lo);
    }
    let am = CscMatrix::from(&dense);
    let cones = [SupportedConeT::NonnegativeConeT(b.len())];
    let Ok(settings) = DefaultSettingsBuilder::default().verbose(false).build() else {
        return clipped;
    };
    let Ok(mut solver) = DefaultSolver::new(&pm, &q, &am, &b, &cones, settings) else {
        return clipped;
    };
    solver.solve();
    match solver.solution.status {
        SolverStatus::Solved | SolverStatus::AlmostSolved => {
            let x = &solver.solution.x;
            Vec2::new(x[0].clamp(lo, hi), x[1].clamp(lo, hi))
        }
        _ => clipped,
    }
}

/// Partial filter settings layered over a scenario's (e.g. from `gymnasium.make` keywords).
/// Enums are strings here so that a bad value is reported with its field name.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FilterOverrides {
    #[serde(skip_serializing_if = "Option::is_none")]
    pub r_safe: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub eta: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dt: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub u_min: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub u_max: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub alpha: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mode: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub chance: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub v_min: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub v_max: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub infeasible: Option<String>,
}

impl FilterOverrides {
    /// `base` with every given field replaced, validated.
    pub fn apply(&self, base: FilterConfig) -> Result<FilterConfig> {
        let mut c = base;
        let set = |dst: &mut f64, src: Option<f64>| {
            if let Some(x) = src {
                *dst = x;
            }
        };
        set(&mut c.r_safe, self.r_safe);
        set(&mut c.eta, self.eta);
        set(&mut c.dt, self.dt);
        set(&mut c.u_min, self.u_min);
        set(&mut c.u_max, self.u_max);
        set(&mut c.alpha, self.alpha);
        set(&mut c.v_min, self.v_min);
        set(&mut c.v_max, self.v_max);
        if let Some(m) = &self.mode {
            c.mode = FilterMode::parse(m)?;
        }
        if let Some(k) = &self.chance {
            c.chance = ChanceMode::parse(k)?;
        }
        if let Some(k) = &self.infeasible {
            c.infeasible = InfeasibleMode::parse(k)?;
        }
        c.validate()?;
        Ok(c)
    }
}
