//! Bindings of `safemerge_core::filter`: `SafetyFilter`, `FilterResult`, the filter's names.

use numpy::PyArray1;
use pyo3::exceptions::PyAttributeError;
use pyo3::prelude::*;

use crate::convert::{mat2, mats2, names, rows2, to_py, value, vec2};
use crate::error::py_err;
use safemerge_core as smc;
use smc::filter::{check_alpha_nominal, unit_direction, Step};
use smc::{Agent, Mat2, Value, Vec2};

#[pyclass(module = "safemerge._core", name = "FilterResult", frozen)]
pub struct FilterResult {
    /// The applied acceleration (float; a (2,) array for the planar form).
    #[pyo3(get)]
    u: PyObject,
    #[pyo3(get)]
    alpha: f64,
    #[pyo3(get)]
    alpha_min: f64,
    #[pyo3(get)]
    feasible: bool,
    #[pyo3(get)]
    active: bool,
    #[pyo3(get)]
    alpha_dt_exceeds: bool,
    /// Bounds on the acceleration (1-D: the effective bounds; planar: U_min/U_max).
    #[pyo3(get)]
    lo: f64,
    #[pyo3(get)]
    hi: f64,
    #[pyo3(get)]
    a: Py<PyArray1<f64>>,
    #[pyo3(get)]
    b: Py<PyArray1<f64>>,
    #[pyo3(get)]
    h: Py<PyArray1<f64>>,
    #[pyo3(get)]
    alpha_feasible: Py<PyArray1<f64>>,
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

#[pyclass(module = "safemerge._core", name = "SafetyFilter")]
pub struct PySafetyFilter {
    pub inner: smc::SafetyFilter,
}

/// The filter's inputs with their optional noise and accelerations, as the core's agents.
#[allow(clippy::too_many_arguments)]
fn agents(
    ego_pos: &Bound<'_, PyAny>,
    ego_vel: &Bound<'_, PyAny>,
    others_pos: &Bound<'_, PyAny>,
    others_vel: &Bound<'_, PyAny>,
    ego_noise_mean: Option<&Bound<'_, PyAny>>,
    ego_noise_cov: Option<&Bound<'_, PyAny>>,
    others_noise_mean: Option<&Bound<'_, PyAny>>,
    others_noise_cov: Option<&Bound<'_, PyAny>>,
    others_acc: Option<&Bound<'_, PyAny>>,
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
    #[pyo3(signature = (r_safe=8.0, eta=0.99, dt=0.1, u_min=-5.0, u_max=3.0, alpha=1.0, mode="adaptive", chance="exact", v_min=0.0, v_max=40.0, infeasible="least_violation"))]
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
    ) -> PyResult<Self> {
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
        };
        Ok(PySafetyFilter {
            inner: smc::SafetyFilter::new(cfg).map_err(py_err)?,
        })
    }

    /// The 1-D filter (u_e = a·t_e). See the package docs for shapes.
    #[pyo3(signature = (ego_pos, ego_vel, ego_dir, others_pos, others_vel, u_nominal, ego_noise_mean=None, ego_noise_cov=None, others_noise_mean=None, others_noise_cov=None, others_acc=None, alpha_nominal=None))]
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
    ) -> PyResult<FilterResult> {
        let (ego, others) = agents(
            ego_pos,
            ego_vel,
            others_pos,
            others_vel,
            ego_noise_mean,
            ego_noise_cov,
            others_noise_mean,
            others_noise_cov,
            others_acc,
        )?;
        let dir = unit_direction("ego_dir", vec2("ego_dir", ego_dir)?).map_err(py_err)?;
        smc::error::check_finite("u_nominal", u_nominal).map_err(py_err)?;
        check_alpha_nominal(alpha_nominal).map_err(py_err)?;
        let step = self.inner.filter(&smc::FilterInput {
            ego: &ego,
            dir,
            others: &others,
            u_nominal,
            alpha_nominal,
            routes: None,
        });
        let u = step.u.into_pyobject(py)?.into_any().unbind();
        Ok(FilterResult::new(py, u, &step, &self.inner))
    }

    /// The planar form (u ∈ R², per-axis bounds), Clarabel QP and bisection for α*.
    /// `a` holds the x components of A_em; `lo`/`hi` are U_min/U_max.
    #[pyo3(signature = (ego_pos, ego_vel, others_pos, others_vel, u_nominal, ego_noise_mean=None, ego_noise_cov=None, others_noise_mean=None, others_noise_cov=None, others_acc=None, alpha_nominal=None))]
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
        let (ego, others) = agents(
            ego_pos,
            ego_vel,
            others_pos,
            others_vel,
            ego_noise_mean,
            ego_noise_cov,
            others_noise_mean,
            others_noise_cov,
            others_acc,
        )?;
        let u_nom = vec2("u_nominal", u_nominal)?;
        check_alpha_nominal(alpha_nominal).map_err(py_err)?;
        let step = self
            .inner
            .filter_planar(&ego, &others, u_nom, alpha_nominal)
            .map_err(py_err)?;
        let u = PyArray1::from_slice(py, &[step.u.x, step.u.y])
            .into_any()
            .unbind();
        Ok(FilterResult::new(py, u, &step, &self.inner))
    }

    /// Forgets the rule's state (`paper` mode: the α predicted for the next step).
    fn reset(&mut self) {
        self.inner.reset();
    }

    /// The configuration as a dict.
    fn config<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        to_py(py, self.inner.config())
    }

    #[getter]
    fn mode(&self) -> &'static str {
        self.inner.config().mode.name()
    }
    #[getter]
    fn chance(&self) -> &'static str {
        self.inner.config().chance.name()
    }
    #[getter]
    fn infeasible(&self) -> &'static str {
        self.inner.config().infeasible.name()
    }

    fn __repr__(&self) -> String {
        let c = self.inner.config();
        format!(
            "SafetyFilter(r_safe={}, eta={}, dt={}, u_min={}, u_max={}, alpha={}, mode={:?}, chance={:?}, v_min={}, v_max={}, infeasible={:?})",
            c.r_safe, c.eta, c.dt, c.u_min, c.u_max, c.alpha, c.mode.name(), c.chance.name(), c.v_min, c.v_max, c.infeasible.name()
        )
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PySafetyFilter>()?;
    m.add_class::<FilterResult>()?;
    let py = m.py();
    m.add("FILTER_MODES", names(py, smc::FilterMode::NAMES)?)?;
    m.add("CHANCE_MODES", names(py, smc::ChanceMode::NAMES)?)?;
    m.add("INFEASIBLE_MODES", names(py, smc::InfeasibleMode::NAMES)?)?;
    Ok(())
}
