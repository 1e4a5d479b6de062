//! PyO3 bindings of safemerge-core. Type conversion only: every decision is made in the core.

use numpy::{PyArray1, PyArray2, PyArrayMethods};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyString, PyTuple};

use core::{Agent, Mat2, Vec2};
use safemerge_core as core;

mod convert;
mod experiments;
use convert::*;

/// Maps the core's error to Python: `ValueError` naming the field and value, `RuntimeError` for
/// calls in the wrong state.
fn py_err(e: core::Error) -> PyErr {
    match e {
        core::Error::State(m) => PyRuntimeError::new_err(m),
        other => PyValueError::new_err(other.to_string()),
    }
}

// ---------------------------------------------------------------------------------------------
// SafetyFilter

#[pyclass(module = "safemerge._core", name = "FilterResult", frozen, get_all)]
pub struct FilterResult {
    /// The applied acceleration (float; a (2,) array for the planar form).
    u: PyObject,
    alpha: f64,
    alpha_min: f64,
    feasible: bool,
    active: bool,
    alpha_dt_exceeds: bool,
    /// Effective bounds on the acceleration (1-D form).
    lo: f64,
    hi: f64,
    a: Py<PyArray1<f64>>,
    b: Py<PyArray1<f64>>,
    h: Py<PyArray1<f64>>,
    alpha_feasible: Py<PyArray1<f64>>,
    alpha_active: Py<PyArray1<f64>>,
}

#[pymethods]
impl FilterResult {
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
    inner: core::SafetyFilter,
}

impl FilterResult {
    /// The result of one call: `u` is the applied action (float or (2,) array), `step` the
    /// decision, `terms` the per-vehicle terms (b at the α used, boundary values on [lo, hi]).
    fn new(py: Python<'_>, u: PyObject, step: &core::FilterStep, terms: &[core::PairTerm]) -> Self {
        let col = |f: &dyn Fn(&core::PairTerm) -> f64| {
            PyArray1::from_iter(py, terms.iter().map(f)).unbind()
        };
        let (alpha, lo, hi) = (step.alpha, step.lo, step.hi);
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
        }
    }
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
        let cfg = core::FilterConfig {
            r_safe,
            eta,
            dt,
            u_min,
            u_max,
            alpha,
            mode: core::FilterMode::parse(mode).map_err(py_err)?,
            chance: core::ChanceMode::parse(chance).map_err(py_err)?,
            v_min,
            v_max,
            infeasible: core::InfeasibleMode::parse(infeasible).map_err(py_err)?,
        };
        Ok(PySafetyFilter {
            inner: core::SafetyFilter::new(cfg).map_err(py_err)?,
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
        let dir = vec2("ego_dir", ego_dir)?;
        let norm = dir.norm();
        if norm <= 1e-12 {
            return Err(PyValueError::new_err(format!(
                "invalid value for `ego_dir`: [{}, {}] (expected a non-zero vector)",
                dir.x, dir.y
            )));
        }
        check_scalar("u_nominal", u_nominal)?;
        check_alpha(alpha_nominal)?;
        let step = self.inner.filter(&core::FilterInput {
            ego: &ego,
            dir: dir / norm,
            others: &others,
            u_nominal,
            alpha_nominal,
        });
        let u = step.u.into_pyobject(py)?.into_any().unbind();
        Ok(FilterResult::new(py, u, &step, self.inner.terms()))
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
        check_alpha(alpha_nominal)?;
        let step = self
            .inner
            .filter_planar(&ego, &others, u_nom, alpha_nominal)
            .map_err(py_err)?;
        let u = PyArray1::from_slice(py, &[step.u.x, step.u.y])
            .into_any()
            .unbind();
        let c = self.inner.config();
        // The planar decision in the 1-D record's shape; `u` is passed separately.
        let decision = core::FilterStep {
            u: f64::NAN,
            alpha: step.alpha,
            alpha_min: step.alpha_min,
            feasible: step.feasible,
            active: step.active,
            alpha_dt_exceeds: step.alpha_dt_exceeds,
            lo: c.u_min,
            hi: c.u_max,
        };
        Ok(FilterResult::new(py, u, &decision, self.inner.terms()))
    }

    /// Forgets the state of `paper` mode (the α predicted for the next step).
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

    fn __repr__(&self) -> String {
        let c = self.inner.config();
        format!(
            "SafetyFilter(r_safe={}, eta={}, dt={}, u_min={}, u_max={}, alpha={}, mode={:?}, chance={:?}, v_min={}, v_max={}, infeasible={:?})",
            c.r_safe, c.eta, c.dt, c.u_min, c.u_max, c.alpha, c.mode.name(), c.chance.name(), c.v_min, c.v_max, c.infeasible.name()
        )
    }
}

/// Lets the core's rollout carry both its own errors and the Python policy's.
struct WrappedErr(PyErr);

impl From<core::Error> for WrappedErr {
    fn from(e: core::Error) -> Self {
        WrappedErr(py_err(e))
    }
}

impl From<PyErr> for WrappedErr {
    fn from(e: PyErr) -> Self {
        WrappedErr(e)
    }
}

fn check_scalar(name: &str, x: f64) -> PyResult<()> {
    core::error::check_finite(name, x).map_err(py_err)
}

fn check_alpha(alpha: Option<f64>) -> PyResult<()> {
    if let Some(a) = alpha {
        check_scalar("alpha_nominal", a)?;
        if a < 0.0 {
            return Err(py_err(core::Error::param(
                "alpha_nominal",
                a,
                "alpha_nominal >= 0",
            )));
        }
    }
    Ok(())
}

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

// ---------------------------------------------------------------------------------------------
// Simulator

#[pyclass(module = "safemerge._core", name = "Simulator")]
pub struct PySimulator {
    inner: core::Simulator,
}

fn record_dict<'py>(
    py: Python<'py>,
    sim: &core::Simulator,
    r: &core::StepRecord,
) -> PyResult<Bound<'py, PyDict>> {
    let d = fields_dict(py, r)?;
    d.set_item("distances", PyArray1::from_slice(py, sim.distances()))?;
    let n = 1 + sim.others().len();
    let road = sim.road();
    let mut pos = Vec::with_capacity(2 * n);
    let mut vel = Vec::with_capacity(2 * n);
    for v in std::iter::once(sim.ego()).chain(sim.others()) {
        let p = v.position(road);
        let w = v.tangent(road) * v.v;
        pos.extend([p.x, p.y]);
        vel.extend([w.x, w.y]);
    }
    d.set_item("positions", PyArray1::from_vec(py, pos).reshape([n, 2])?)?;
    d.set_item("velocities", PyArray1::from_vec(py, vel).reshape([n, 2])?)?;
    Ok(d)
}

#[pymethods]
impl PySimulator {
    /// `scenario`: an embedded name, a path to a TOML file, or a dict; `filter` (a SafetyFilter)
    /// replaces the scenario's filter settings.
    #[new]
    #[pyo3(signature = (scenario=None, filter=None, seed=0))]
    fn new(
        py: Python<'_>,
        scenario: Option<&Bound<'_, PyAny>>,
        filter: Option<PyRef<'_, PySafetyFilter>>,
        seed: u64,
    ) -> PyResult<Self> {
        let scn = match scenario {
            Some(s) => scenario_from_py(s)?,
            None => scenario_from_py(PyString::new(py, "default").as_any())?,
        };
        let f = filter.map(|f| *f.inner.config());
        Ok(PySimulator {
            inner: core::Simulator::new(scn, f, seed).map_err(py_err)?,
        })
    }

    /// Starts an episode; returns the state as a dict.
    #[pyo3(signature = (seed=None))]
    fn reset<'py>(&mut self, py: Python<'py>, seed: Option<u64>) -> PyResult<Bound<'py, PyDict>> {
        self.inner.reset(seed);
        let rec = *self.inner.last();
        record_dict(py, &self.inner, &rec)
    }

    /// One step with nominal acceleration ū (and optionally ᾱ); returns the step record.
    #[pyo3(signature = (u_nominal, alpha_nominal=None))]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        u_nominal: f64,
        alpha_nominal: Option<f64>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let rec = self.inner.step(u_nominal, alpha_nominal).map_err(py_err)?;
        record_dict(py, &self.inner, &rec)
    }

    /// Runs `steps` steps. `policy`: a number (constant ū), None (the scenario's `ego.u_nominal`),
    /// or a callable taking the state dict and returning ū. Returns a dict of arrays.
    #[pyo3(signature = (policy=None, steps=None))]
    fn rollout<'py>(
        &mut self,
        py: Python<'py>,
        policy: Option<&Bound<'py, PyAny>>,
        steps: Option<usize>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let steps = steps.unwrap_or(self.inner.scenario().steps);
        let constant = match policy {
            None => Some(self.inner.scenario_u_nominal()),
            Some(p) if !p.is_callable() => Some(p.extract::<f64>().map_err(|_| {
                PyValueError::new_err(format!(
                    "invalid value for `policy`: {} (expected a number, None or a callable)",
                    p.repr().map(|r| r.to_string()).unwrap_or_default()
                ))
            })?),
            Some(_) => None,
        };
        let tr = self
            .inner
            .rollout(
                |sim| -> Result<f64, WrappedErr> {
                    match (constant, policy) {
                        (Some(u), _) => Ok(u),
                        (None, Some(p)) => {
                            let state = record_dict(py, sim, sim.last())?;
                            Ok(p.call1((state,))?.extract::<f64>()?)
                        }
                        (None, None) => Ok(0.0), // not reached: `constant` is set whenever policy is None
                    }
                },
                steps,
            )
            .map_err(|e| e.0)?;
        trajectory_dict(py, &tr)
    }

    /// Centre distances from the ego to each other vehicle.
    fn distances<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, self.inner.distances())
    }

    /// The scenario as TOML text.
    fn scenario_toml(&self) -> PyResult<String> {
        self.inner.scenario().to_toml().map_err(py_err)
    }

    #[getter]
    fn dt(&self) -> f64 {
        self.inner.dt()
    }
    #[getter]
    fn steps_done(&self) -> usize {
        self.inner.steps_done()
    }
    #[getter]
    fn n_others(&self) -> usize {
        self.inner.others().len()
    }
}

fn trajectory_dict<'py>(py: Python<'py>, tr: &core::Trajectory) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let (n, m) = (tr.len(), tr.n_others);
    d.set_item("time", PyArray1::from_slice(py, &tr.time))?;
    d.set_item(
        "positions",
        PyArray1::from_slice(py, &tr.positions).reshape([n, m + 1, 2])?,
    )?;
    d.set_item(
        "velocities",
        PyArray1::from_slice(py, &tr.velocities).reshape([n, m + 1, 2])?,
    )?;
    d.set_item(
        "distances",
        PyArray1::from_slice(py, &tr.distances).reshape([n, m])?,
    )?;
    d.set_item("h", PyArray1::from_slice(py, &tr.h).reshape([n, m])?)?;
    for (k, v) in [
        ("u_nominal", &tr.u_nominal),
        ("u", &tr.u),
        ("alpha", &tr.alpha),
        ("alpha_min", &tr.alpha_min),
    ] {
        d.set_item(k, PyArray1::from_slice(py, v))?;
    }
    for (k, v) in [
        ("active", &tr.active),
        ("feasible", &tr.feasible),
        ("alpha_dt_exceeds", &tr.alpha_dt_exceeds),
        ("collision", &tr.collision),
        ("violation", &tr.violation),
    ] {
        d.set_item(k, PyArray1::from_slice(py, v))?;
    }
    Ok(d)
}

// ---------------------------------------------------------------------------------------------
// Envs

fn env_parts(
    scenario: &Bound<'_, PyAny>,
    filter: Option<&Bound<'_, PyAny>>,
    env: Option<&Bound<'_, PyAny>>,
) -> PyResult<(core::Scenario, core::FilterConfig, core::EnvConfig)> {
    let scn = scenario_from_py(scenario)?;
    let overrides: core::FilterOverrides = match filter {
        Some(f) => from_py("filter", f)?,
        None => Default::default(),
    };
    let fcfg = overrides.apply(scn.filter).map_err(py_err)?;
    let ecfg: core::EnvConfig = match env {
        Some(e) => from_py("env", e)?,
        None => Default::default(),
    };
    ecfg.validate().map_err(py_err)?;
    Ok((scn, fcfg, ecfg))
}

fn render_array<'py>(
    py: Python<'py>,
    sim: &core::Simulator,
) -> PyResult<Bound<'py, numpy::PyArray3<u8>>> {
    let img = core::render::render(sim);
    PyArray1::from_vec(py, img).reshape([
        core::render::HEIGHT as usize,
        core::render::WIDTH as usize,
        3,
    ])
}

/// (obs, reward, terminated, truncated, info), Gymnasium's step tuple.
type EnvStep<'py> = (
    Bound<'py, PyArray1<f32>>,
    f64,
    bool,
    bool,
    Bound<'py, PyDict>,
);

/// One merging env (the core of the Gymnasium `Env`).
#[pyclass(module = "safemerge._core", name = "MergeEnv")]
pub struct PyMergeEnv {
    inner: core::MergeEnv,
    obs: Vec<f32>,
}

#[pymethods]
impl PyMergeEnv {
    /// `filter`: dict of filter overrides (mode, alpha, eta, r_safe, chance, …); `env`: dict of
    /// EnvConfig fields (action, alpha_range, k_nearest, reward).
    #[new]
    #[pyo3(signature = (scenario, filter=None, env=None, seed=0))]
    fn new(
        scenario: &Bound<'_, PyAny>,
        filter: Option<&Bound<'_, PyAny>>,
        env: Option<&Bound<'_, PyAny>>,
        seed: u64,
    ) -> PyResult<Self> {
        let (scn, f, e) = env_parts(scenario, filter, env)?;
        let inner = core::MergeEnv::new(scn, Some(f), e, seed).map_err(py_err)?;
        let obs = vec![0.0; inner.obs_dim()];
        Ok(PyMergeEnv { inner, obs })
    }

    #[pyo3(signature = (seed=None))]
    fn reset<'py>(&mut self, py: Python<'py>, seed: Option<u64>) -> Bound<'py, PyArray1<f32>> {
        self.inner.reset(seed, &mut self.obs);
        PyArray1::from_slice(py, &self.obs)
    }

    /// Returns (obs, reward, terminated, truncated, info). A non-finite action raises and leaves
    /// the env as it was.
    fn step<'py>(&mut self, py: Python<'py>, action: &Bound<'py, PyAny>) -> PyResult<EnvStep<'py>> {
        let a = flat("action", action)?;
        let tr = self.inner.step(&a, &mut self.obs).map_err(py_err)?;
        Ok((
            PyArray1::from_slice(py, &self.obs),
            tr.reward,
            tr.terminated,
            tr.truncated,
            fields_dict(py, &tr.info)?,
        ))
    }

    /// A top-down RGB picture of the current state, shape (H, W, 3), uint8.
    fn render<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, numpy::PyArray3<u8>>> {
        render_array(py, self.inner.sim())
    }

    /// The current state as a simulator record dict (positions, distances, …).
    fn state<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        record_dict(py, self.inner.sim(), self.inner.sim().last())
    }

    #[getter]
    fn obs_dim(&self) -> usize {
        self.inner.obs_dim()
    }
    #[getter]
    fn action_dim(&self) -> usize {
        self.inner.action_dim()
    }
    #[getter]
    fn max_episode_steps(&self) -> usize {
        self.inner.max_episode_steps()
    }
    #[getter]
    fn dt(&self) -> f64 {
        self.inner.sim().dt()
    }
    #[getter]
    fn alpha_range(&self) -> (f64, f64) {
        let r = self.inner.config().alpha_range;
        (r[0], r[1])
    }
    /// The filter settings in force, as a dict.
    fn filter_config<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        to_py(py, self.inner.sim().filter().config())
    }
}

/// N envs stepped in one call into the core, in parallel, with the GIL released.
#[pyclass(module = "safemerge._core", name = "BatchEnv")]
pub struct PyBatchEnv {
    inner: core::BatchEnv,
    buf: core::BatchBuffers,
}

#[pymethods]
impl PyBatchEnv {
    /// `autoreset`: "next_step" (Gymnasium's default) or "same_step" (SB3).
    #[new]
    #[pyo3(signature = (num_envs, scenario, filter=None, env=None, seed=0, autoreset="next_step"))]
    fn new(
        num_envs: usize,
        scenario: &Bound<'_, PyAny>,
        filter: Option<&Bound<'_, PyAny>>,
        env: Option<&Bound<'_, PyAny>>,
        seed: u64,
        autoreset: &str,
    ) -> PyResult<Self> {
        let mode = core::Autoreset::parse(autoreset).map_err(py_err)?;
        let (scn, f, e) = env_parts(scenario, filter, env)?;
        let inner = core::BatchEnv::new(num_envs, scn, Some(f), e, seed, mode).map_err(py_err)?;
        let buf = inner.buffers();
        Ok(PyBatchEnv { inner, buf })
    }

    /// Resets all envs (env i with seed + i), or only those in `mask`. Returns obs (N, obs_dim).
    #[pyo3(signature = (seed=None, mask=None))]
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        seed: Option<u64>,
        mask: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArray2<f32>>> {
        match mask {
            None => {
                let (inner, obs) = (&mut self.inner, &mut self.buf.obs);
                py.allow_threads(|| inner.reset(seed, obs))
                    .map_err(py_err)?;
            }
            Some(m) => {
                let m: Vec<bool> = m.extract().map_err(|_| {
                    PyValueError::new_err(
                        "invalid value for `reset_mask`: expected a sequence of bools",
                    )
                })?;
                self.inner
                    .reset_masked(seed, &m, &mut self.buf.obs)
                    .map_err(py_err)?;
            }
        }
        self.obs_array(py)
    }

    /// Steps all envs. Returns (obs, reward, terminated, truncated, final_obs, reset_flag, info),
    /// info a dict of arrays; final_obs is None under "next_step" autoreset, where it is unused.
    #[allow(clippy::type_complexity)]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        actions: &Bound<'py, PyAny>,
    ) -> PyResult<(
        Bound<'py, PyArray2<f32>>,
        Bound<'py, PyArray1<f64>>,
        Bound<'py, PyArray1<bool>>,
        Bound<'py, PyArray1<bool>>,
        Option<Bound<'py, PyArray2<f32>>>,
        Bound<'py, PyArray1<bool>>,
        Bound<'py, PyDict>,
    )> {
        let (n, d) = (self.inner.len(), self.inner.action_dim());
        let a = batch_actions("actions", actions, n, d)?;
        let PyBatchEnv { inner, buf } = self;
        py.allow_threads(|| inner.step(&a, buf.out()))
            .map_err(py_err)?;
        let (n, d) = (self.inner.len(), self.inner.obs_dim());
        let b = &self.buf;
        Ok((
            self.obs_array(py)?,
            PyArray1::from_slice(py, &b.reward),
            PyArray1::from_slice(py, &b.terminated),
            PyArray1::from_slice(py, &b.truncated),
            match self.inner.autoreset() {
                core::Autoreset::SameStep => {
                    Some(PyArray1::from_slice(py, &b.final_obs).reshape([n, d])?)
                }
                core::Autoreset::NextStep => None,
            },
            PyArray1::from_slice(py, &b.reset_flag),
            columns_dict(py, &b.info)?,
        ))
    }

    /// A top-down RGB picture of env `index`, shape (H, W, 3), uint8.
    fn render_env<'py>(
        &self,
        py: Python<'py>,
        index: usize,
    ) -> PyResult<Bound<'py, numpy::PyArray3<u8>>> {
        render_array(py, self.env(index)?.sim())
    }

    /// Env `index`'s current state as a simulator record dict (as `MergeEnv.state`).
    fn state_env<'py>(&self, py: Python<'py>, index: usize) -> PyResult<Bound<'py, PyDict>> {
        let sim = self.env(index)?.sim();
        record_dict(py, sim, sim.last())
    }

    /// The filter settings in force (the same for every env), as a dict.
    fn filter_config<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        to_py(py, self.env(0)?.sim().filter().config())
    }

    /// Resets env i with `seeds[i]` (None: its stream continues), only where `mask` is true.
    #[pyo3(signature = (seeds, mask=None))]
    fn reset_seeds<'py>(
        &mut self,
        py: Python<'py>,
        seeds: Vec<Option<Bound<'py, PyAny>>>,
        mask: Option<Vec<bool>>,
    ) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let seeds = seeds
            .iter()
            .enumerate()
            .map(|(i, s)| {
                s.as_ref()
                    .map(|s| seed_value(&format!("seed[{i}]"), s))
                    .transpose()
            })
            .collect::<PyResult<Vec<_>>>()?;
        self.inner
            .reset_seeds(&seeds, mask.as_deref(), &mut self.buf.obs)
            .map_err(py_err)?;
        self.obs_array(py)
    }

    #[getter]
    fn num_envs(&self) -> usize {
        self.inner.len()
    }
    #[getter]
    fn obs_dim(&self) -> usize {
        self.inner.obs_dim()
    }
    #[getter]
    fn action_dim(&self) -> usize {
        self.inner.action_dim()
    }
    #[getter]
    fn max_episode_steps(&self) -> usize {
        self.inner.envs()[0].max_episode_steps()
    }
}

impl PyBatchEnv {
    fn env(&self, index: usize) -> PyResult<&core::MergeEnv> {
        self.inner.envs().get(index).ok_or_else(|| {
            PyValueError::new_err(format!(
                "invalid value for `index`: {index} (expected index < {})",
                self.inner.len()
            ))
        })
    }

    fn obs_array<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f32>>> {
        PyArray1::from_slice(py, &self.buf.obs).reshape([self.inner.len(), self.inner.obs_dim()])
    }
}

// ---------------------------------------------------------------------------------------------

/// Names of the embedded scenarios.
#[pyfunction]
fn scenario_names() -> Vec<&'static str> {
    core::scenario::EMBEDDED.iter().map(|(n, _)| *n).collect()
}

/// A scenario (name, path or dict), validated, as a dict with every default filled in.
#[pyfunction]
fn load_scenario<'py>(
    py: Python<'py>,
    scenario: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyAny>> {
    let s = scenario_from_py(scenario)?;
    to_py(py, &s)
}

/// The keywords of `gymnasium.make("SafeMerge-v0", ...)` but `scenario` and `render_mode`
/// (`FILTER_KEYWORDS` and `ENV_KEYWORDS`), as the (filter, env) dicts that `MergeEnv` and
/// `BatchEnv` take. An absent or None keyword keeps its default; errors name the keyword.
#[pyfunction]
fn configs_from_keywords<'py>(
    py: Python<'py>,
    keywords: &Bound<'py, PyAny>,
) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
    let k: core::keywords::Keywords = from_py("", keywords)?;
    let (f, e) = k.configs().map_err(py_err)?;
    Ok((to_py(py, &f)?, to_py(py, &e)?))
}

/// The names and layouts defined in the core, as module constants.
fn add_names(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    let names = |xs: &[&str]| PyTuple::new(py, xs);
    m.add("FILTER_MODES", names(core::FilterMode::NAMES)?)?;
    m.add("CHANCE_MODES", names(core::ChanceMode::NAMES)?)?;
    m.add("INFEASIBLE_MODES", names(core::InfeasibleMode::NAMES)?)?;
    m.add("ACTION_MODES", names(core::ActionMode::NAMES)?)?;
    m.add("AUTORESET_MODES", names(core::Autoreset::NAMES)?)?;
    m.add(
        "INFO_KEYS",
        names(&<core::StepInfo as core::Fields>::names())?,
    )?;
    m.add("FILTER_KEYWORDS", names(&core::keywords::FILTER_KEYWORDS)?)?;
    m.add("ENV_KEYWORDS", names(&core::keywords::ENV_KEYWORDS)?)?;
    let fields = |fs: &[core::env::ObsField]| {
        PyTuple::new(py, fs.iter().map(|f| (f.name, f.description, f.scale)))
    };
    m.add("OBS_EGO_FIELDS", fields(&core::env::OBS_EGO_FIELDS)?)?;
    m.add(
        "OBS_VEHICLE_FIELDS",
        fields(&core::env::OBS_VEHICLE_FIELDS)?,
    )?;
    m.add("POS_SCALE", core::env::POS_SCALE)?;
    m.add("VEL_SCALE", core::env::VEL_SCALE)?;
    m.add("LAT_SCALE", core::env::LAT_SCALE)?;
    m.add("MAX_K_NEAREST", core::env::MAX_K_NEAREST)?;
    Ok(())
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PySafetyFilter>()?;
    m.add_class::<FilterResult>()?;
    m.add_class::<PySimulator>()?;
    m.add_class::<PyMergeEnv>()?;
    m.add_class::<PyBatchEnv>()?;
    m.add_function(wrap_pyfunction!(scenario_names, m)?)?;
    m.add_function(wrap_pyfunction!(load_scenario, m)?)?;
    m.add_function(wrap_pyfunction!(configs_from_keywords, m)?)?;
    experiments::register(m)?;
    add_names(m)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
