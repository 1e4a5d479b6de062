//! Bindings of `safemerge_core::filter`: `SafetyFilter`, `FilterResult`, the filter's names.

use numpy::PyArray1;
use pyo3::exceptions::PyAttributeError;
use pyo3::prelude::*;
use pyo3::types::PyType;

use crate::convert::{
    deep_copy, from_state, ints, mat2, mats2, names, reduce, rows2, saved, to_py, value, vec2,
    Reduced,
};
use crate::error::py_err;
use safemerge_core as smc;
use smc::filter::{
    check_alpha_nominal, check_others_bounds, check_others_id, unit_direction, Step,
};
use smc::{AccBounds, Agent, Ids, Mat2, Value, Vec2};

/// One filter call's result: the applied action, the α used, the decision's flags, and the
/// per-vehicle terms of the constraints A_m·a ≤ α·h_m − T_m (arrays of shape (M,), in the order
/// of `others_pos`). Fields a filter rule adds to its decision are attributes too: `backup`,
/// `backup_accepted`, `backup_min_distance` (mode "backup"; see docs/env.md, "The filter alone"), `cost_nominal`.
#[pyclass(module = "safemerge._core", name = "FilterResult", frozen)]
pub struct FilterResult {
    /// The applied acceleration (float; a (2,) array for the planar form).
    #[pyo3(get)]
    u: PyObject,
    /// The α used at this call.
    #[pyo3(get)]
    alpha: f64,
    /// The exact smallest feasible α at this state (inf when none exists).
    #[pyo3(get)]
    alpha_min: f64,
    /// The constraint set at `alpha` was non-empty (in "adaptive" mode also: alpha_min < inf).
    #[pyo3(get)]
    feasible: bool,
    /// `u` differs from ū clipped to the bounds.
    #[pyo3(get)]
    active: bool,
    /// α·Δt > 1: the continuous-time condition no longer implies discrete-time safety.
    #[pyo3(get)]
    alpha_dt_exceeds: bool,
    /// Lower bound on the acceleration (1-D: the effective bound; planar: U_min).
    #[pyo3(get)]
    lo: f64,
    /// Upper bound on the acceleration (1-D: the effective bound; planar: U_max).
    #[pyo3(get)]
    hi: f64,
    /// A_m per vehicle (planar: the x components of A_em).
    #[pyo3(get)]
    a: Py<PyArray1<f64>>,
    /// b_m = α·h_m − T_m per vehicle, at the α used.
    #[pyo3(get)]
    b: Py<PyArray1<f64>>,
    /// The barrier per vehicle: h_m = ‖Δx‖² − R_safe² (circle), ΔxᵀQΔx − 1 (ellipse).
    #[pyo3(get)]
    h: Py<PyArray1<f64>>,
    /// Per vehicle: the paper's α_feasible, this vehicle alone against the bounds (NaN if h ≤ 0).
    #[pyo3(get)]
    alpha_feasible: Py<PyArray1<f64>>,
    /// Per vehicle: the paper's α_active, this vehicle alone against the bounds (NaN if h ≤ 0).
    #[pyo3(get)]
    alpha_active: Py<PyArray1<f64>>,
    /// Every field of the decision by its record name (those a rule adds included).
    decision: Vec<(&'static str, Value)>,
}

impl FilterResult {
    /// The result of one call: `u` the applied action (float or (2,) array), the decision, and
    /// the filter's terms and bounds of that call (b at the α used, boundary values on the bounds).
    fn new<U>(py: Python<'_>, u: PyObject, step: &Step<U>, flt: &smc::SafetyFilter) -> Self {
        let ((lo, hi), terms, alpha) = (flt.bounds(), flt.terms(), step.alpha);
        let col = |f: &dyn Fn(&smc::PairTerm) -> f64| {
            PyArray1::from_iter(py, terms.iter().map(f)).unbind()
        };
        let mut decision = Vec::new();
        step.visit_decision(&mut |key, _, v| decision.push((key, v)));
        FilterResult {
            u,
            alpha,
            alpha_min: step.alpha_min,
            feasible: step.feasible,
            active: step.active,
            alpha_dt_exceeds: step.alpha_dt_exceeds,
            lo,
            hi,
            a: col(&|t| t.a),
            b: col(&|t| t.b(alpha)),
            h: col(&|t| t.h),
            alpha_feasible: col(&|t| t.boundary_alphas(lo, hi).0),
            alpha_active: col(&|t| t.boundary_alphas(lo, hi).1),
            decision,
        }
    }
}

#[pymethods]
impl FilterResult {
    /// Fields of the decision without an attribute of their own (added by a rule).
    fn __getattr__<'py>(&self, py: Python<'py>, name: &str) -> PyResult<Bound<'py, PyAny>> {
        match self.decision.iter().find(|(k, _)| *k == name) {
            Some((_, v)) => value(py, *v),
            None => Err(PyAttributeError::new_err(format!(
                "'FilterResult' object has no attribute '{name}'"
            ))),
        }
    }

    fn __repr__(&self, py: Python<'_>) -> String {
        format!(
            "FilterResult(u={}, alpha={}, alpha_min={}, feasible={}, active={})",
            self.u
                .bind(py)
                .repr()
                .map(|r| r.to_string())
                .unwrap_or_default(),
            self.alpha,
            self.alpha_min,
            self.feasible,
            self.active
        )
    }
}

/// The chance-constrained CBF safety filter (Lyu, Luo, Dolan): minimally modifies a nominal
/// acceleration ū so that Pr(ḣ + α·h ≥ 0) ≥ `eta` for every other vehicle, with
/// h = ‖p_e − p_m‖² − `r_safe`², within [`u_min`, `u_max`] and the speed limits
/// [`v_min`, `v_max`] over a step of `dt`. `mode`: one of FILTER_MODES ("adaptive": the exact
/// smallest feasible α over all vehicles, α = max(ᾱ, α*)); `alpha`: the nominal ᾱ; `chance`:
/// one of CHANCE_MODES; `infeasible`: one of INFEASIBLE_MODES, what is applied when no α works;
/// `backup_horizon` (s) and `backup_margin` (m): the look-ahead of mode "backup". Bad values
/// raise ValueError naming the parameter. Mode "backup" also reads `others_acc_bounds` (the
/// envelope [lo, hi] of the other vehicles' accelerations it assumes, m/s²), `response_time`
/// (s) and `response_brake` (m/s²): how a vehicle behind the ego on its path responds (RSS).
/// `safe_set`: one of SAFE_SETS, "circle" (default) or "ellipse", h = ΔxᵀQΔx − 1 in the ego's
/// frame with the semi-axes `safe_radii` = (r_lon, r_lat) (m, default (8.0, 2.5)), so that a car
/// one lane over is outside; not with mode "backup" (its look-ahead checks circles).
/// Copies (`copy.deepcopy`, `pickle`) keep the rule's state (mode "paper": the α predicted for
/// the next step; "backup": the committed maneuver).
#[pyclass(module = "safemerge._core", name = "SafetyFilter")]
pub struct PySafetyFilter {
    pub inner: smc::SafetyFilter,
}

/// A call's inputs: the agents (with their optional noise and accelerations) and the checked ᾱ;
/// the one extraction of `filter` and `filter_planar`. Their parameter lists stay written out in
/// each method, and each hands its arguments here by name: PyO3 takes a method's parameters
/// from its own signature (no struct of keyword arguments, no macro expanded inside the one
/// `#[pymethods]` block). `tests/test_filter_api.py` checks that the two lists agree.
#[allow(clippy::too_many_arguments)]
fn inputs(
    ego_pos: &Bound<'_, PyAny>,
    ego_vel: &Bound<'_, PyAny>,
    others_pos: &Bound<'_, PyAny>,
    others_vel: &Bound<'_, PyAny>,
    ego_noise_mean: Option<&Bound<'_, PyAny>>,
    ego_noise_cov: Option<&Bound<'_, PyAny>>,
    others_noise_mean: Option<&Bound<'_, PyAny>>,
    others_noise_cov: Option<&Bound<'_, PyAny>>,
    others_acc: Option<&Bound<'_, PyAny>>,
    alpha_nominal: Option<f64>,
) -> PyResult<(Agent, Vec<Agent>)> {
    let mut ego = Agent::new(vec2("ego_pos", ego_pos)?, vec2("ego_vel", ego_vel)?);
    if let Some(x) = ego_noise_mean {
        ego.noise_mean = vec2("ego_noise_mean", x)?;
    }
    if let Some(x) = ego_noise_cov {
        ego.noise_cov = mat2("ego_noise_cov", x)?;
    }
    let pos = rows2("others_pos", others_pos, None)?;
    let m = pos.len();
    let vel = rows2("others_vel", others_vel, Some(m))?;
    let mean = others_noise_mean
        .map(|x| rows2("others_noise_mean", x, Some(m)))
        .transpose()?;
    let cov = others_noise_cov
        .map(|x| mats2("others_noise_cov", x, m))
        .transpose()?;
    let acc = others_acc
        .map(|x| rows2("others_acc", x, Some(m)))
        .transpose()?;
    check_alpha_nominal(alpha_nominal).map_err(py_err)?;
    let others = (0..m)
        .map(|i| Agent {
            pos: pos[i],
            vel: vel[i],
            noise_mean: mean.as_ref().map_or(Vec2::zeros(), |v| v[i]),
            noise_cov: cov.as_ref().map_or(Mat2::zeros(), |v| v[i]),
            acc: acc.as_ref().map_or(Vec2::zeros(), |v| v[i]),
        })
        .collect();
    Ok((ego, others))
}

#[pymethods]
impl PySafetyFilter {
    #[new]
    #[pyo3(signature = (r_safe=8.0, eta=0.99, dt=0.1, u_min=-5.0, u_max=3.0, alpha=1.0, mode="adaptive", chance="exact", v_min=0.0, v_max=40.0, infeasible="least_violation", backup_horizon=12.0, backup_margin=0.5, others_acc_bounds=None, response_time=1.0, response_brake=4.0, safe_set="circle", safe_radii=None),
           text_signature = "(r_safe=8.0, eta=0.99, dt=0.1, u_min=-5.0, u_max=3.0, alpha=1.0, mode='adaptive', chance='exact', v_min=0.0, v_max=40.0, infeasible='least_violation', backup_horizon=12.0, backup_margin=0.5, others_acc_bounds=(-8.0, 0.0), response_time=1.0, response_brake=4.0, safe_set='circle', safe_radii=(8.0, 2.5))")]
    #[allow(clippy::too_many_arguments)]
    fn new(
        r_safe: f64,
        eta: f64,
        dt: f64,
        u_min: f64,
        u_max: f64,
        alpha: f64,
        mode: &str,
        chance: &str,
        v_min: f64,
        v_max: f64,
        infeasible: &str,
        backup_horizon: f64,
        backup_margin: f64,
        others_acc_bounds: Option<&Bound<'_, PyAny>>,
        response_time: f64,
        response_brake: f64,
        safe_set: &str,
        safe_radii: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        // None: the default (the signature shows it; a tuple cannot be a default here).
        let defaults = smc::FilterConfig::default();
        let pair = |field: &str, given: Option<&Bound<'_, PyAny>>, [x, y]: [f64; 2]| {
            given.map_or(Ok([x, y]), |b| vec2(field, b).map(|v| [v.x, v.y]))
        };
        let others_acc_bounds = pair(
            "others_acc_bounds",
            others_acc_bounds,
            defaults.others_acc_bounds,
        )?;
        let safe_radii = pair("safe_radii", safe_radii, defaults.safe_radii)?;
        // The signature above and this literal are the bindings' copy of the core's one list
        // of settings (`filter_settings!`): a setting missing here does not compile, and
        // `tests/test_filter_api.py` fails when the signature's names or order differ.
        let cfg = smc::FilterConfig {
            r_safe,
            eta,
            dt,
            u_min,
            u_max,
            alpha,
            mode: smc::FilterMode::parse(mode).map_err(py_err)?,
            chance: smc::ChanceMode::parse(chance).map_err(py_err)?,
            v_min,
            v_max,
            infeasible: smc::InfeasibleMode::parse(infeasible).map_err(py_err)?,
            backup_horizon,
            backup_margin,
            others_acc_bounds,
            response_time,
            response_brake,
            safe_set: smc::SafeSet::parse(safe_set).map_err(py_err)?,
            safe_radii,
        };
        Ok(PySafetyFilter {
            inner: smc::SafetyFilter::new(cfg).map_err(py_err)?,
        })
    }

    /// The 1-D filter (the ego accelerates along its unit direction `ego_dir`: u_e = a·t_e).
    /// `ego_pos`, `ego_vel`, `ego_dir`: (2,); `others_pos`, `others_vel`: (M, 2) (an empty
    /// list: M = 0); `u_nominal`: ū. Optional: the velocity noise, its mean `ego_noise_mean`
    /// (2,) and `others_noise_mean` (M, 2) and covariance `ego_noise_cov` (2, 2) and
    /// `others_noise_cov` (M, 2, 2) (default zero), the others' known accelerations `others_acc`
    /// (M, 2) (default zero, as in the paper), and ᾱ for this call (`alpha_nominal`, default
    /// the configured `alpha`). Mode "backup" also reads `others_acc_bounds` (M, 2): each
    /// vehicle's acceleration bounds [lo, hi] along its direction of travel (m/s², clipped into
    /// the configured envelope; default the envelope for every vehicle), and `others_id` (M,):
    /// distinct ints that name the vehicles, so that a committed "follow vehicle m" keeps
    /// following the same vehicle however the arrays are ordered from call to call (without
    /// them, such a commitment is dropped at the next call rather than carried to whatever
    /// vehicle is then at that place). Returns a FilterResult; bad input raises ValueError
    /// naming the argument and leaves the filter's state unchanged.
    #[pyo3(signature = (ego_pos, ego_vel, ego_dir, others_pos, others_vel, u_nominal, ego_noise_mean=None, ego_noise_cov=None, others_noise_mean=None, others_noise_cov=None, others_acc=None, alpha_nominal=None, others_acc_bounds=None, others_id=None),
           text_signature = "($self, ego_pos, ego_vel, ego_dir, others_pos, others_vel, u_nominal, ego_noise_mean=None, ego_noise_cov=None, others_noise_mean=None, others_noise_cov=None, others_acc=None, alpha_nominal=None, others_acc_bounds=None, others_id=None)")]
    #[allow(clippy::too_many_arguments)]
    fn filter(
        &mut self,
        py: Python<'_>,
        ego_pos: &Bound<'_, PyAny>,
        ego_vel: &Bound<'_, PyAny>,
        ego_dir: &Bound<'_, PyAny>,
        others_pos: &Bound<'_, PyAny>,
        others_vel: &Bound<'_, PyAny>,
        u_nominal: f64,
        ego_noise_mean: Option<&Bound<'_, PyAny>>,
        ego_noise_cov: Option<&Bound<'_, PyAny>>,
        others_noise_mean: Option<&Bound<'_, PyAny>>,
        others_noise_cov: Option<&Bound<'_, PyAny>>,
        others_acc: Option<&Bound<'_, PyAny>>,
        alpha_nominal: Option<f64>,
        others_acc_bounds: Option<&Bound<'_, PyAny>>,
        others_id: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<FilterResult> {
        let (ego, others) = inputs(
            ego_pos,
            ego_vel,
            others_pos,
            others_vel,
            ego_noise_mean,
            ego_noise_cov,
            others_noise_mean,
            others_noise_cov,
            others_acc,
            alpha_nominal,
        )?;
        let dir = unit_direction("ego_dir", vec2("ego_dir", ego_dir)?).map_err(py_err)?;
        smc::error::check_finite("u_nominal", u_nominal).map_err(py_err)?;
        let m = others.len();
        let bounds = others_acc_bounds
            .map(|b| rows2("others_acc_bounds", b, Some(m)))
            .transpose()?
            .map(|rows| {
                rows.iter()
                    .map(|r| AccBounds::new(r.x, r.y))
                    .collect::<Vec<_>>()
            });
        if let Some(b) = &bounds {
            check_others_bounds(b).map_err(py_err)?;
        }
        let ids = others_id.map(|x| ints("others_id", x, m)).transpose()?;
        if let Some(ids) = &ids {
            check_others_id(ids).map_err(py_err)?;
        }
        let step = self.inner.filter(&smc::FilterInput {
            alpha_nominal,
            others_bounds: bounds.as_deref(),
            others_id: ids.as_deref().map_or(Ids::Unknown, Ids::Given),
            ..smc::FilterInput::new(&ego, dir, &others, u_nominal)
        });
        let u = step.u.into_pyobject(py)?.into_any().unbind();
        Ok(FilterResult::new(py, u, &step, &self.inner))
    }

    /// The planar form: u ∈ R² within the per-axis box [u_min, u_max]², a QP (Clarabel) with
    /// bisection for α*. The arguments are `filter`'s without `ego_dir`, `u_nominal` of shape
    /// (2,). In the result, `a` holds the x components of A_em and `lo`/`hi` are u_min/u_max.
    /// With safe_set "ellipse" the ellipse is aligned with the ego's heading (`ego_vel`'s
    /// direction; a standing ego raises ValueError).
    #[pyo3(signature = (ego_pos, ego_vel, others_pos, others_vel, u_nominal, ego_noise_mean=None, ego_noise_cov=None, others_noise_mean=None, others_noise_cov=None, others_acc=None, alpha_nominal=None),
           text_signature = "($self, ego_pos, ego_vel, others_pos, others_vel, u_nominal, ego_noise_mean=None, ego_noise_cov=None, others_noise_mean=None, others_noise_cov=None, others_acc=None, alpha_nominal=None)")]
    #[allow(clippy::too_many_arguments)]
    fn filter_planar(
        &mut self,
        py: Python<'_>,
        ego_pos: &Bound<'_, PyAny>,
        ego_vel: &Bound<'_, PyAny>,
        others_pos: &Bound<'_, PyAny>,
        others_vel: &Bound<'_, PyAny>,
        u_nominal: &Bound<'_, PyAny>,
        ego_noise_mean: Option<&Bound<'_, PyAny>>,
        ego_noise_cov: Option<&Bound<'_, PyAny>>,
        others_noise_mean: Option<&Bound<'_, PyAny>>,
        others_noise_cov: Option<&Bound<'_, PyAny>>,
        others_acc: Option<&Bound<'_, PyAny>>,
        alpha_nominal: Option<f64>,
    ) -> PyResult<FilterResult> {
        let (ego, others) = inputs(
            ego_pos,
            ego_vel,
            others_pos,
            others_vel,
            ego_noise_mean,
            ego_noise_cov,
            others_noise_mean,
            others_noise_cov,
            others_acc,
            alpha_nominal,
        )?;
        let u_nom = vec2("u_nominal", u_nominal)?;
        let step = self
            .inner
            .filter_planar(&ego, &others, u_nom, alpha_nominal)
            .map_err(py_err)?;
        let u = PyArray1::from_slice(py, &[step.u.x, step.u.y])
            .into_any()
            .unbind();
        Ok(FilterResult::new(py, u, &step, &self.inner))
    }

    /// Forgets the rule's state (mode "paper": the α predicted for the next step; "backup": the
    /// committed maneuver).
    fn reset(&mut self) {
        self.inner.reset();
    }

    /// The configuration as a dict (the constructor's arguments).
    #[getter]
    fn config<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        to_py(py, self.inner.config())
    }

    /// The filter mode (one of FILTER_MODES).
    #[getter]
    fn mode(&self) -> &'static str {
        self.inner.config().mode.name()
    }
    /// The chance-constraint form (one of CHANCE_MODES).
    #[getter]
    fn chance(&self) -> &'static str {
        self.inner.config().chance.name()
    }
    /// What is applied when no α works (one of INFEASIBLE_MODES).
    #[getter]
    fn infeasible(&self) -> &'static str {
        self.inner.config().infeasible.name()
    }
    /// The safe set's shape (one of SAFE_SETS).
    #[getter]
    fn safe_set(&self) -> &'static str {
        self.inner.config().safe_set.name()
    }

    fn __repr__(&self) -> String {
        let c = self.inner.config();
        format!(
            "SafetyFilter(r_safe={}, eta={}, dt={}, u_min={}, u_max={}, alpha={}, mode={:?}, chance={:?}, v_min={}, v_max={}, infeasible={:?}, safe_set={:?})",
            c.r_safe, c.eta, c.dt, c.u_min, c.u_max, c.alpha, c.mode.name(), c.chance.name(), c.v_min, c.v_max, c.infeasible.name(), c.safe_set.name()
        )
    }

    /// An independent copy (`copy.deepcopy`): the configuration and the rule's state.
    #[pyo3(signature = (memo), text_signature = "($self, memo)")]
    fn __deepcopy__(&self, memo: &Bound<'_, PyAny>) -> Self {
        let _ = memo;
        deep_copy(self)
    }
    /// The configuration and the rule's state, for `pickle` and `copy.copy`.
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<Reduced<'py>> {
        reduce(slf)
    }
    /// A filter from the state `pickle` saved (`__reduce__`); a damaged state raises ValueError.
    #[classmethod]
    fn _from_state(_cls: &Bound<'_, PyType>, state: &Bound<'_, PyAny>) -> PyResult<Self> {
        from_state(state)
    }
}

saved!(PySafetyFilter, smc::SafetyFilter, "SafetyFilter", |inner| {
    PySafetyFilter { inner }
});

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PySafetyFilter>()?;
    m.add_class::<FilterResult>()?;
    let py = m.py();
    m.add("FILTER_MODES", names(py, smc::FilterMode::NAMES)?)?;
    m.add("CHANCE_MODES", names(py, smc::ChanceMode::NAMES)?)?;
    m.add("INFEASIBLE_MODES", names(py, smc::InfeasibleMode::NAMES)?)?;
    m.add("SAFE_SETS", names(py, smc::SafeSet::NAMES)?)?;
    Ok(())
}
