//! Bindings of `safemerge_core::env` (the single env): `MergeEnv`, the env's names and layouts,
//! and the `gymnasium.make` keywords.

use numpy::{PyArray1, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple, PyType};

use crate::convert::{
    deep_copy, from_py, from_state, names, opt_unsigned, reduce, saved, scenario_from_py,
    seed_or_entropy, to_py, FieldKeys, Reduced,
};
use crate::error::py_err;
use crate::sim::record_dict;
use safemerge_core as smc;
use smc::env::{self as env, ObsField};
use smc::{EnvConfig, Fields, Scenario};

/// The (scenario, filter overrides, env config) arguments of `MergeEnv` and `BatchEnv`, as the
/// scenario with the overrides applied and the env configuration.
pub fn env_parts(
    scenario: &Bound<'_, PyAny>,
    filter: Option<&Bound<'_, PyAny>>,
    cfg: Option<&Bound<'_, PyAny>>,
) -> PyResult<(Scenario, EnvConfig)> {
    let mut scn = scenario_from_py(scenario)?;
    if let Some(f) = filter {
        scn.override_filter(&from_py("filter", f)?)
            .map_err(py_err)?;
    }
    let cfg = match cfg {
        Some(e) => from_py("env", e)?,
        None => EnvConfig::default(),
    };
    Ok((scn, cfg))
}

/// A top-down RGB picture of a simulator, shape (H, W, 3), uint8.
pub fn render_array<'py>(
    py: Python<'py>,
    sim: &smc::Simulator,
) -> PyResult<Bound<'py, numpy::PyArray3<u8>>> {
    use smc::render::{render, HEIGHT, WIDTH};
    PyArray1::from_vec(py, render(sim)).reshape([HEIGHT as usize, WIDTH as usize, 3])
}

/// The keys of the info dict a step returns.
static INFO_KEYS: FieldKeys = FieldKeys::new();

/// (obs, reward, terminated, truncated, info), Gymnasium's step tuple.
type EnvStep<'py> = (
    Bound<'py, PyArray1<f32>>,
    f64,
    bool,
    bool,
    Bound<'py, PyDict>,
);

/// One merging env, the core of the Gymnasium env `SafeMerge-v0` (which adds the spaces,
/// seeding and rendering): the action is the nominal acceleration ū (and, with
/// `action="accel_alpha"`, ᾱ), the built-in safety filter makes it safe.
///
/// `scenario`: an embedded name, a path to a TOML file, or a dict. `filter`: a dict of filter
/// overrides (mode, alpha, eta, r_safe, chance, ...) layered over the scenario's; `env`: a dict
/// of EnvConfig fields (action, alpha_range, k_nearest, reward, time_limit);
/// `configs_from_keywords` makes both from `gymnasium.make` keywords. `seed` seeds the RNG
/// stream (an int: the same run every time; None: fresh entropy from the OS, Gymnasium's
/// convention). Copies (`copy.deepcopy`,
/// `pickle`) hold the whole state, the RNG stream included, and continue bit for bit as the
/// original.
#[pyclass(module = "safemerge._core", name = "MergeEnv")]
pub struct PyMergeEnv {
    inner: smc::MergeEnv,
    obs: Vec<f32>,
}

#[pymethods]
impl PyMergeEnv {
    #[new]
    #[pyo3(signature = (scenario, filter=None, env=None, seed=None), text_signature = "(scenario, filter=None, env=None, seed=None)")]
    fn new(
        scenario: &Bound<'_, PyAny>,
        filter: Option<&Bound<'_, PyAny>>,
        env: Option<&Bound<'_, PyAny>>,
        seed: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let seed = seed_or_entropy("seed", seed)?;
        let (scn, cfg) = env_parts(scenario, filter, env)?;
        let inner = smc::MergeEnv::new(scn, cfg, seed).map_err(py_err)?;
        let obs = vec![0.0; inner.obs_dim()];
        Ok(PyMergeEnv { inner, obs })
    }

    /// Starts an episode and returns the first observation, shape (obs_dim,), float32. With a
    /// seed the RNG stream is re-seeded; without, it continues.
    #[pyo3(signature = (seed=None), text_signature = "($self, seed=None)")]
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        seed: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArray1<f32>>> {
        self.inner.reset(opt_unsigned("seed", seed)?, &mut self.obs);
        Ok(PyArray1::from_slice(py, &self.obs))
    }

    /// One step; returns (obs, reward, terminated, truncated, info). `action`: an array-like of
    /// shape (action_dim,) in [-1, 1] (finite values outside are clipped), as Gymnasium's `Box`
    /// space holds it: a list is cast, a 0-d scalar or shape (1, 1) is refused. A bad action
    /// raises ValueError naming its shape or value and leaves the env as it was.
    #[pyo3(signature = (action), text_signature = "($self, action)")]
    fn step<'py>(&mut self, py: Python<'py>, action: &Bound<'py, PyAny>) -> PyResult<EnvStep<'py>> {
        let a = crate::convert::action("action", action, self.inner.action_dim())?;
        let tr = self.inner.step(&a, &mut self.obs).map_err(py_err)?;
        Ok((
            PyArray1::from_slice(py, &self.obs),
            tr.reward,
            tr.terminated,
            tr.truncated,
            INFO_KEYS.dict(py, &tr.info)?,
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

    /// The length of an observation.
    #[getter]
    fn obs_dim(&self) -> usize {
        self.inner.obs_dim()
    }
    /// The length of an action: 1 (`action="accel"`) or 2 (`"accel_alpha"`).
    #[getter]
    fn action_dim(&self) -> usize {
        self.inner.action_dim()
    }
    /// The scenario's `steps`: the episode length Gymnasium's TimeLimit is given.
    #[getter]
    fn max_episode_steps(&self) -> usize {
        self.inner.max_episode_steps()
    }
    /// The time step Δt (s).
    #[getter]
    fn dt(&self) -> f64 {
        self.inner.sim().dt()
    }
    /// The range (lo, hi) of ᾱ that `action="accel_alpha"` maps its second component onto.
    #[getter]
    fn alpha_range(&self) -> (f64, f64) {
        let r = self.inner.config().alpha_range;
        (r[0], r[1])
    }
    /// The filter settings in force, as a dict (a property, like `SafetyFilter.config`).
    #[getter]
    fn filter_config<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        to_py(py, self.inner.sim().filter().config())
    }

    /// An independent copy (`copy.deepcopy`): the whole state (the RNG stream included).
    #[pyo3(signature = (memo), text_signature = "($self, memo)")]
    fn __deepcopy__(&self, memo: &Bound<'_, PyAny>) -> Self {
        let _ = memo;
        deep_copy(self)
    }
    /// The whole state (the RNG stream included) for `pickle` and `copy.copy`.
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<Reduced<'py>> {
        reduce(slf)
    }
    /// An env from the state `pickle` saved (`__reduce__`); a damaged state raises ValueError.
    #[classmethod]
    fn _from_state(_cls: &Bound<'_, PyType>, state: &Bound<'_, PyAny>) -> PyResult<Self> {
        from_state(state)
    }
}

// `obs` is the scratch of the next step or reset (each writes all of it before it is read).
saved!(PyMergeEnv, smc::MergeEnv, "MergeEnv", |inner| {
    let obs = vec![0.0; inner.obs_dim()];
    PyMergeEnv { inner, obs }
});

/// The keywords of `gymnasium.make("SafeMerge-v0", ...)` but `scenario` and `render_mode`
/// (`FILTER_KEYWORDS` and `ENV_KEYWORDS`), as the (filter, env) dicts that `MergeEnv` and
/// `BatchEnv` take. An absent or None keyword keeps its default; errors name the keyword.
#[pyfunction]
fn configs_from_keywords<'py>(
    py: Python<'py>,
    keywords: &Bound<'py, PyAny>,
) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
    let k: smc::Keywords = from_py("", keywords)?;
    let (f, e) = k.configs().map_err(py_err)?;
    Ok((to_py(py, &f)?, to_py(py, &e)?))
}

fn obs_fields<'py>(py: Python<'py>, fields: &[ObsField]) -> PyResult<Bound<'py, PyTuple>> {
    PyTuple::new(py, fields.iter().map(|f| (f.name, f.description, f.scale)))
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyMergeEnv>()?;
    m.add_function(wrap_pyfunction!(configs_from_keywords, m)?)?;
    let py = m.py();
    m.add("ACTION_MODES", names(py, smc::ActionMode::NAMES)?)?;
    m.add("INFO_KEYS", names(py, &smc::StepInfo::names())?)?;
    m.add("FILTER_KEYWORDS", names(py, &env::FILTER_KEYWORDS)?)?;
    m.add("ENV_KEYWORDS", names(py, &env::ENV_KEYWORDS)?)?;
    m.add("OBS_EGO_FIELDS", obs_fields(py, &env::OBS_EGO_FIELDS)?)?;
    m.add(
        "OBS_VEHICLE_FIELDS",
        obs_fields(py, &env::OBS_VEHICLE_FIELDS)?,
    )?;
    m.add("POS_SCALE", env::POS_SCALE)?;
    m.add("VEL_SCALE", env::VEL_SCALE)?;
    m.add("LAT_SCALE", env::LAT_SCALE)?;
    m.add("MAX_K_NEAREST", env::MAX_K_NEAREST)?;
    Ok(())
}
