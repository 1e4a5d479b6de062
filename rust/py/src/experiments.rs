//! Bindings of `safemerge_core::experiments`: the batched validity study and recorded rollouts.
//! Type conversion only.

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::Duration;

use numpy::{PyArray1, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use core::experiments::{self as ex, Fallback, ValidityConfig};
use safemerge_core as core;

use super::convert::{columns_dict, fields_dict, scenario_from_py};
use super::py_err;

fn validity_config(
    scenario: &Bound<'_, PyAny>,
    alpha_range: (f64, f64),
    u_nominal_range: Option<(f64, f64)>,
    fallback: &str,
    chunk: usize,
) -> PyResult<ValidityConfig> {
    let mut cfg = ValidityConfig::new(scenario_from_py(scenario)?);
    cfg.alpha_range = [alpha_range.0, alpha_range.1];
    if let Some((a, b)) = u_nominal_range {
        cfg.u_nominal_range = [a, b];
    }
    cfg.fallback = Fallback::parse(fallback).map_err(py_err)?;
    cfg.chunk = chunk;
    cfg.validate().map_err(py_err)?;
    Ok(cfg)
}

/// The validity study (see `safemerge_core::experiments`). Runs on a worker thread with the GIL
/// released; `progress(n)` is called on the calling thread with the number of trials finished
/// since its last call, and Ctrl-C stops the study (KeyboardInterrupt).
/// Returns {"summary": dict, "columns": dict of (trials,) arrays}.
#[pyfunction]
#[pyo3(signature = (scenario, trials, seed=0, alpha_range=(0.1, 1.0), u_nominal_range=None, fallback="least_violation", chunk=500, progress=None))]
#[allow(clippy::too_many_arguments)]
fn validity_study<'py>(
    py: Python<'py>,
    scenario: &Bound<'py, PyAny>,
    trials: usize,
    seed: u64,
    alpha_range: (f64, f64),
    u_nominal_range: Option<(f64, f64)>,
    fallback: &str,
    chunk: usize,
    progress: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    let cfg = validity_config(scenario, alpha_range, u_nominal_range, fallback, chunk)?;
    let done = AtomicUsize::new(0);
    let stop = AtomicBool::new(false);
    let mut reported = 0usize;
    let mut py_error: Option<PyErr> = None;
    let result = std::thread::scope(|s| {
        let worker = s.spawn(|| {
            ex::run_validity(&cfg, seed, trials, &|n| {
                done.fetch_add(n, Ordering::Relaxed);
                !stop.load(Ordering::Relaxed)
            })
        });
        loop {
            let finished = py.allow_threads(|| {
                for _ in 0..10 {
                    if worker.is_finished() {
                        return true;
                    }
                    std::thread::sleep(Duration::from_millis(20));
                }
                worker.is_finished()
            });
            let now = done.load(Ordering::Relaxed);
            if py_error.is_none() {
                let report = match progress {
                    Some(cb) if now > reported => cb.call1((now - reported,)).map(|_| ()),
                    _ => Ok(()),
                };
                if let Err(e) = report.and_then(|_| py.check_signals()) {
                    py_error = Some(e);
                    stop.store(true, Ordering::Relaxed);
                }
            }
            reported = now;
            if finished {
                break;
            }
        }
        worker.join()
    });
    if let Some(e) = py_error {
        return Err(e);
    }
    let stats = match result {
        Ok(r) => r.map_err(py_err)?,
        Err(_) => {
            return Err(pyo3::exceptions::PyRuntimeError::new_err(
                "validity study worker panicked",
            ))
        }
    };
    let out = PyDict::new(py);
    out.set_item("summary", fields_dict(py, &ex::summarize(&stats))?)?;
    out.set_item("columns", columns_dict(py, &stats)?)?;
    Ok(out)
}

fn trace_dict<'py>(py: Python<'py>, tr: &ex::Trace) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let (n, m) = (tr.len(), tr.n_others);
    for (k, v) in [
        ("time", &tr.time),
        ("ego_s", &tr.ego_s),
        ("ego_v", &tr.ego_v),
        ("u_nominal", &tr.u_nominal),
        ("u", &tr.u),
        ("alpha", &tr.alpha),
        ("alpha_min", &tr.alpha_min),
    ] {
        d.set_item(k, PyArray1::from_slice(py, v))?;
    }
    for (k, v) in [
        ("others_s", &tr.others_s),
        ("others_v", &tr.others_v),
        ("distances", &tr.distances),
    ] {
        d.set_item(k, PyArray1::from_slice(py, v).reshape([n, m])?)?;
    }
    for (k, v) in [
        ("feasible", &tr.feasible),
        ("active", &tr.active),
        ("alpha_dt_exceeds", &tr.alpha_dt_exceeds),
        ("violation", &tr.violation),
        ("collision", &tr.collision),
    ] {
        d.set_item(k, PyArray1::from_slice(py, v))?;
    }
    Ok(d)
}

/// Replays trial `index` of a validity study: {"stats": dict, "trace": dict of arrays}.
#[pyfunction]
#[pyo3(signature = (scenario, index, seed=0, alpha_range=(0.1, 1.0), u_nominal_range=None, fallback="least_violation"))]
fn validity_trial_trace<'py>(
    py: Python<'py>,
    scenario: &Bound<'py, PyAny>,
    index: u64,
    seed: u64,
    alpha_range: (f64, f64),
    u_nominal_range: Option<(f64, f64)>,
    fallback: &str,
) -> PyResult<Bound<'py, PyDict>> {
    let cfg = validity_config(scenario, alpha_range, u_nominal_range, fallback, 1)?;
    let (stats, tr) = py
        .allow_threads(|| ex::validity_trace(&cfg, seed, index))
        .map_err(py_err)?;
    let d = PyDict::new(py);
    d.set_item("stats", fields_dict(py, &stats)?)?;
    d.set_item("trace", trace_dict(py, &tr)?)?;
    Ok(d)
}

/// One recorded rollout with a constant ū (default: the scenario's `ego.u_nominal`) and ᾱ
/// (default: the scenario's `filter.alpha`). `fallback="nominal"`: apply ū whenever the
/// constraint set is empty (a CBF-QP that just fails). Returns a dict of arrays; row 0 is the
/// start, per-vehicle arrays are (rows, n_others). The rollout stops at a collision unless
/// `stop_at_collision=False`, and also at the end of the merge zone with `stop_at_end=True`.
#[pyfunction]
#[pyo3(signature = (scenario, u_nominal=None, alpha_nominal=None, fallback="least_violation", steps=None, stop_at_end=false, seed=0, stop_at_collision=true))]
#[allow(clippy::too_many_arguments)]
fn trace<'py>(
    py: Python<'py>,
    scenario: &Bound<'py, PyAny>,
    u_nominal: Option<f64>,
    alpha_nominal: Option<f64>,
    fallback: &str,
    steps: Option<usize>,
    stop_at_end: bool,
    seed: u64,
    stop_at_collision: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let mut cfg = ex::TraceConfig::new(scenario_from_py(scenario)?);
    cfg.u_nominal = u_nominal;
    cfg.alpha_nominal = alpha_nominal;
    cfg.fallback = Fallback::parse(fallback).map_err(py_err)?;
    cfg.steps = steps;
    cfg.stop_at_end = stop_at_end;
    cfg.stop_at_collision = stop_at_collision;
    cfg.seed = seed;
    let tr = py.allow_threads(|| ex::run_trace(&cfg)).map_err(py_err)?;
    trace_dict(py, &tr)
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(validity_study, m)?)?;
    m.add_function(wrap_pyfunction!(validity_trial_trace, m)?)?;
    m.add_function(wrap_pyfunction!(trace, m)?)?;
    Ok(())
}
