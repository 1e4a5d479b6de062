//! Bindings of `safemerge_core::world`: `Simulator`, its step records and rollouts, scenarios.

use numpy::{PyArray1, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyString};

use crate::convert::{columns_dict, fields_dict, repr, scenario_from_py, to_py};
use crate::error::{py_err, CallbackErr};
use crate::filter::PySafetyFilter;
use safemerge_core as smc;
use smc::{Error, Rollout, RolloutConfig, Simulator, StepRecord};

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

/// A rollout as a dict of arrays: the step records' fields as (rows,) columns, `positions` and
/// `velocities` (rows, 1 + M, 2), `others_s`, `others_v`, `distances` and `h` (rows, M).
pub fn rollout_dict<'py>(py: Python<'py>, tr: &Rollout) -> PyResult<Bound<'py, PyDict>> {
    let d = columns_dict(py, &tr.records)?;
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

    /// Starts an episode; returns the state as a dict.
    #[pyo3(signature = (seed=None))]
    fn reset<'py>(&mut self, py: Python<'py>, seed: Option<u64>) -> PyResult<Bound<'py, PyDict>> {
        self.inner.reset(seed);
        record_dict(py, &self.inner, self.inner.last())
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

    /// Runs up to `steps` steps (default: the scenario's). `policy`: a number (constant ū),
    /// None (the scenario's `ego.u_nominal`), or a callable taking the state dict and returning
    /// ū; `alpha_nominal` for every step; stops after the episode's end or a collision when asked.
    /// Returns a dict of arrays, row 0 the start.
    #[pyo3(signature = (policy=None, steps=None, alpha_nominal=None, stop_at_end=false, stop_at_collision=false))]
    fn rollout<'py>(
        &mut self,
        py: Python<'py>,
        policy: Option<&Bound<'py, PyAny>>,
        steps: Option<usize>,
        alpha_nominal: Option<f64>,
        stop_at_end: bool,
        stop_at_collision: bool,
    ) -> PyResult<Bound<'py, PyDict>> {
        let cfg = RolloutConfig {
            steps: steps.unwrap_or(self.inner.scenario().steps),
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
    Ok(())
}
