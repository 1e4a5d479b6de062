//! Bindings of `safemerge_core::world`: `Simulator`, its step records and rollouts, scenarios.

use numpy::{PyArray1, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyString};

use crate::convert::{
    columns_dict_skipping, deep_copy, fields_dict, from_state, opt_unsigned, reduce, repr, saved,
    scenario_from_py, seed_or_entropy, to_py, Reduced,
};
use crate::error::{py_err, CallbackErr};
use crate::filter::PySafetyFilter;
use safemerge_core as smc;
use smc::{Error, Rollout, RolloutConfig, Simulator, StepRecord};

/// The ramp-merging simulator: the ego driven through the safety filter, human drivers around
/// it, every velocity with Gaussian noise.
///
/// `scenario`: an embedded name (`scenario_names()`), a path to a TOML file, or a dict; None is
/// "default". `filter` (a SafetyFilter) replaces the scenario's filter settings. `seed` seeds the
/// simulator's RNG stream (an int: the same run every time; None: fresh entropy from the OS,
/// Gymnasium's convention). Copies (`copy.deepcopy`, `pickle`) hold the whole state, the stream
/// included, and continue bit for bit as the original.
#[pyclass(module = "safemerge._core", name = "Simulator")]
pub struct PySimulator {
    inner: Simulator,
}

/// A step record with the state it left: the record's fields, `distances` (M,), `positions` and
/// `velocities` (1 + M, 2), the ego first.
pub fn record_dict<'py>(
    py: Python<'py>,
    sim: &Simulator,
    r: &StepRecord,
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

/// A rollout of T steps as a dict of arrays: the step records' state fields as (T + 1,)
/// columns, their decision fields (ū and the filter's) as (T,) columns, row k the decision taken
/// in state k (the core's row 0 placeholders, where no decision led to the start, stay out),
/// `positions` and `velocities` (T + 1, 1 + M, 2), `others_s`, `others_v`, `distances` and `h`
/// (T + 1, M). The one layout of `Simulator.rollout`, `trace` and `validity_trial_trace`.
pub fn rollout_dict<'py>(py: Python<'py>, tr: &Rollout) -> PyResult<Bound<'py, PyDict>> {
    let d = columns_dict_skipping(py, &tr.records, StepRecord::is_decision_field)?;
    let (n, m) = (tr.len(), tr.n_others);
    for (k, v) in [("positions", &tr.positions), ("velocities", &tr.velocities)] {
        d.set_item(k, PyArray1::from_slice(py, v).reshape([n, m + 1, 2])?)?;
    }
    for (k, v) in [
        ("others_s", &tr.others_s),
        ("others_v", &tr.others_v),
        ("distances", &tr.distances),
        ("h", &tr.h),
    ] {
        d.set_item(k, PyArray1::from_slice(py, v).reshape([n, m])?)?;
    }
    Ok(d)
}

#[pymethods]
impl PySimulator {
    #[new]
    #[pyo3(signature = (scenario=None, filter=None, seed=None), text_signature = "(scenario=None, filter=None, seed=None)")]
    fn new(
        py: Python<'_>,
        scenario: Option<&Bound<'_, PyAny>>,
        filter: Option<PyRef<'_, PySafetyFilter>>,
        seed: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let seed = seed_or_entropy("seed", seed)?;
        let mut scn = match scenario {
            Some(s) => scenario_from_py(s)?,
            None => scenario_from_py(PyString::new(py, "default").as_any())?,
        };
        if let Some(f) = filter {
            scn.filter = *f.inner.config();
        }
        Ok(PySimulator {
            inner: Simulator::new(scn, seed).map_err(py_err)?,
        })
    }

    /// Starts an episode and returns its state as a dict (the fields of `step`'s record). With a
    /// seed the RNG stream is re-seeded; without, it continues.
    #[pyo3(signature = (seed=None), text_signature = "($self, seed=None)")]
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        seed: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyDict>> {
        self.inner.reset(opt_unsigned("seed", seed)?);
        record_dict(py, &self.inner, self.inner.last())
    }

    /// One step with nominal acceleration ū (and optionally ᾱ for this step). Returns the
    /// record: time, u_nominal, the filter's decision (u, alpha, alpha_min, active, feasible,
    /// alpha_dt_exceeds, backup, ...), min_distance, collision, violation, ego_s, ego_v, and the
    /// state it left: distances (M,), positions and velocities (1 + M, 2), the ego first.
    #[pyo3(signature = (u_nominal, alpha_nominal=None), text_signature = "($self, u_nominal, alpha_nominal=None)")]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        u_nominal: f64,
        alpha_nominal: Option<f64>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let rec = self.inner.step(u_nominal, alpha_nominal).map_err(py_err)?;
        record_dict(py, &self.inner, &rec)
    }

    /// Runs T ≤ `steps` steps (default: the scenario's) and returns them as a dict of numpy
    /// arrays. `policy`: a number (constant ū), None (the scenario's `ego.u_nominal`), or a
    /// callable taking the state dict and returning ū; `alpha_nominal` for every step; it stops
    /// after the episode's end (`stop_at_end`) or a collision (`stop_at_collision`) when asked.
    ///
    /// Rows: the states have T + 1 rows, row 0 the start and row k the state after step k
    /// (time, min_distance, collision, violation, ego_s, ego_v; positions, velocities
    /// (T + 1, 1 + M, 2); others_s, others_v, distances, h (T + 1, M)). The decisions have T
    /// rows, row k the decision taken in state k that led to state k + 1 (u_nominal, u, alpha,
    /// alpha_min, active, feasible, alpha_dt_exceeds, backup, backup_accepted,
    /// backup_min_distance, cost_nominal). No column holds a placeholder: `traj["u"].mean()` is
    /// the mean applied acceleration.
    #[pyo3(signature = (policy=None, steps=None, alpha_nominal=None, stop_at_end=false, stop_at_collision=false), text_signature = "($self, policy=None, steps=None, alpha_nominal=None, stop_at_end=False, stop_at_collision=False)")]
    fn rollout<'py>(
        &mut self,
        py: Python<'py>,
        policy: Option<&Bound<'py, PyAny>>,
        steps: Option<&Bound<'py, PyAny>>,
        alpha_nominal: Option<f64>,
        stop_at_end: bool,
        stop_at_collision: bool,
    ) -> PyResult<Bound<'py, PyDict>> {
        let cfg = RolloutConfig {
            steps: opt_unsigned("steps", steps)?.unwrap_or(self.inner.scenario().steps),
            alpha_nominal,
            stop_at_end,
            stop_at_collision,
        };
        let callable = policy.filter(|p| p.is_callable());
        let constant = match policy {
            None => self.inner.scenario_u_nominal(),
            Some(p) if callable.is_none() => p.extract::<f64>().map_err(|_| {
                py_err(Error::param(
                    "policy",
                    repr(p),
                    "a number, None or a callable",
                ))
            })?,
            Some(_) => f64::NAN, // unused: the callable decides
        };
        let tr = self
            .inner
            .rollout(
                |sim| -> Result<f64, CallbackErr> {
                    match callable {
                        None => Ok(constant),
                        Some(p) => {
                            let state = record_dict(py, sim, sim.last())?;
                            Ok(p.call1((state,))?.extract::<f64>()?)
                        }
                    }
                },
                &cfg,
            )
            .map_err(|e| e.0)?;
        rollout_dict(py, &tr)
    }

    /// Centre distances from the ego to each other vehicle, shape (M,).
    fn distances<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, self.inner.distances())
    }

    /// The scenario as TOML text.
    fn scenario_toml(&self) -> PyResult<String> {
        self.inner.scenario().to_toml().map_err(py_err)
    }

    /// The time step Δt (s).
    #[getter]
    fn dt(&self) -> f64 {
        self.inner.dt()
    }
    /// Steps since the last reset.
    #[getter]
    fn steps_done(&self) -> usize {
        self.inner.steps_done()
    }
    /// The number M of other vehicles.
    #[getter]
    fn n_others(&self) -> usize {
        self.inner.others().len()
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
    /// A simulator from the state `pickle` saved (`__reduce__`); a damaged state raises
    /// ValueError.
    #[classmethod]
    fn _from_state(
        _cls: &Bound<'_, pyo3::types::PyType>,
        state: &Bound<'_, PyAny>,
    ) -> PyResult<Self> {
        from_state(state)
    }
}

saved!(PySimulator, Simulator, "Simulator", |inner| PySimulator {
    inner
});

/// Names of the embedded scenarios.
#[pyfunction]
fn scenario_names() -> Vec<&'static str> {
    smc::world::scenario::EMBEDDED
        .iter()
        .map(|(n, _)| *n)
        .collect()
}

/// A scenario (name, path or dict), validated, as a dict with every default filled in.
#[pyfunction]
fn load_scenario<'py>(
    py: Python<'py>,
    scenario: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyAny>> {
    to_py(py, &scenario_from_py(scenario)?)
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PySimulator>()?;
    m.add_function(wrap_pyfunction!(scenario_names, m)?)?;
    m.add_function(wrap_pyfunction!(load_scenario, m)?)?;
    // `collision_kind` k of a step record or info is COLLISION_KINDS[k] (0: "none").
    m.add(
        "COLLISION_KINDS",
        crate::convert::names(m.py(), smc::Contact::NAMES)?,
    )?;
    Ok(())
}
