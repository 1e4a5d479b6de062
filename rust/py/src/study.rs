//! Bindings of `safemerge_core::study`: the batched validity study and recorded runs.

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::Duration;

use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::convert::{columns_dict, fields_dict, opt_unsigned, scenario_from_py, unsigned};
use crate::error::py_err;
use crate::sim::rollout_dict;
use safemerge_core as smc;
use smc::study::{self as st, ValidityConfig};

fn validity_config(
    scenario: &Bound<'_, PyAny>,
    alpha_range: (f64, f64),
    u_nominal_range: Option<(f64, f64)>,
    chunk: usize,
) -> PyResult<ValidityConfig> {
    let mut cfg = ValidityConfig::new(scenario_from_py(scenario)?);
    cfg.alpha_range = [alpha_range.0, alpha_range.1];
    if let Some((a, b)) = u_nominal_range {
        cfg.u_nominal_range = [a, b];
    }
    cfg.chunk = chunk;
    cfg.validate().map_err(py_err)?;
    Ok(cfg)
}

/// The validity study (see `safemerge_core::study::validity`); the filter is the scenario's
/// (`filter.infeasible = "nominal"`: a traditional CBF-QP that fails and hands ū through).
/// Runs on a worker thread with the GIL released; `progress(n)` is called on the calling thread with the number of trials finished
/// since its last call, and Ctrl-C stops the study (KeyboardInterrupt).
/// `first` runs trials `first..first + trials` of the same study (row j is trial first + j), so
/// ranges run apart (on Ray, `safemerge.scale`) reproduce the whole study.
/// Returns {"summary": dict, "columns": dict of (trials,) arrays}.
#[pyfunction]
#[pyo3(signature = (scenario, trials, seed=None, alpha_range=(0.1, 1.0), u_nominal_range=None, chunk=None, progress=None, first=None),
       text_signature = "(scenario, trials, seed=0, alpha_range=(0.1, 1.0), u_nominal_range=None, chunk=500, progress=None, first=0)")]
#[allow(clippy::too_many_arguments)]
fn validity_study<'py>(
    py: Python<'py>,
    scenario: &Bound<'py, PyAny>,
    trials: &Bound<'py, PyAny>,
    seed: Option<&Bound<'py, PyAny>>,
    alpha_range: (f64, f64),
    u_nominal_range: Option<(f64, f64)>,
    chunk: Option<&Bound<'py, PyAny>>,
    progress: Option<&Bound<'py, PyAny>>,
    first: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    let trials: usize = unsigned("trials", trials)?;
    let seed = opt_unsigned("seed", seed)?.unwrap_or(0);
    let chunk = opt_unsigned("chunk", chunk)?.unwrap_or(500);
    let first: u64 = opt_unsigned("first", first)?.unwrap_or(0);
    let cfg = validity_config(scenario, alpha_range, u_nominal_range, chunk)?;
    let done = AtomicUsize::new(0);
    let stop = AtomicBool::new(false);
    let mut reported = 0usize;
    let mut py_error: Option<PyErr> = None;
    let result = std::thread::scope(|s| {
        let worker = s.spawn(|| {
            st::run_validity_range(&cfg, seed, first, trials, &|n| {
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
    out.set_item("summary", fields_dict(py, &st::summarize(&stats))?)?;
    out.set_item("columns", columns_dict(py, &stats)?)?;
    Ok(out)
}

/// Replays trial `index` of a validity study: {"stats": dict, "trace": dict of arrays}. The
/// trace is a recorded run as `trace` returns it.
#[pyfunction]
#[pyo3(signature = (scenario, index, seed=None, alpha_range=(0.1, 1.0), u_nominal_range=None),
       text_signature = "(scenario, index, seed=0, alpha_range=(0.1, 1.0), u_nominal_range=None)")]
fn validity_trial_trace<'py>(
    py: Python<'py>,
    scenario: &Bound<'py, PyAny>,
    index: &Bound<'py, PyAny>,
    seed: Option<&Bound<'py, PyAny>>,
    alpha_range: (f64, f64),
    u_nominal_range: Option<(f64, f64)>,
) -> PyResult<Bound<'py, PyDict>> {
    let index: u64 = unsigned("index", index)?;
    let seed = opt_unsigned("seed", seed)?.unwrap_or(0);
    let cfg = validity_config(scenario, alpha_range, u_nominal_range, 1)?;
    let (stats, tr) = py
        .allow_threads(|| st::validity_trace(&cfg, seed, index))
        .map_err(py_err)?;
    let d = PyDict::new(py);
    d.set_item("stats", fields_dict(py, &stats)?)?;
    d.set_item("trace", rollout_dict(py, &tr)?)?;
    Ok(d)
}

/// One recorded run with a constant ū (default: the scenario's `ego.u_nominal`) and ᾱ
/// (default: the scenario's `filter.alpha`), under the scenario's filter: the simulator's
/// rollout (`Simulator(scenario, seed=seed).rollout(u_nominal, steps, alpha_nominal, ...)`).
/// It stops at a collision unless `stop_at_collision=False`, and also at the end of the merge
/// zone with `stop_at_end=True`. Its dict is `Simulator.rollout`'s: the states have T + 1 rows
/// (row 0 the start), the decisions T rows (row k the decision taken in state k, which led to
/// state k + 1); no column holds a placeholder.
#[pyfunction]
#[pyo3(signature = (scenario, u_nominal=None, alpha_nominal=None, steps=None, stop_at_end=false, seed=None, stop_at_collision=true),
       text_signature = "(scenario, u_nominal=None, alpha_nominal=None, steps=None, stop_at_end=False, seed=0, stop_at_collision=True)")]
#[allow(clippy::too_many_arguments)]
fn trace<'py>(
    py: Python<'py>,
    scenario: &Bound<'py, PyAny>,
    u_nominal: Option<f64>,
    alpha_nominal: Option<f64>,
    steps: Option<&Bound<'py, PyAny>>,
    stop_at_end: bool,
    seed: Option<&Bound<'py, PyAny>>,
    stop_at_collision: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let steps = opt_unsigned("steps", steps)?;
    let seed = opt_unsigned("seed", seed)?.unwrap_or(0);
    let cfg = st::TraceConfig {
        u_nominal,
        alpha_nominal,
        steps,
        stop_at_end,
        stop_at_collision,
        seed,
        ..st::TraceConfig::new(scenario_from_py(scenario)?)
    };
    let tr = py.allow_threads(|| st::run_trace(&cfg)).map_err(py_err)?;
    rollout_dict(py, &tr)
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(validity_study, m)?)?;
    m.add_function(wrap_pyfunction!(validity_trial_trace, m)?)?;
    m.add_function(wrap_pyfunction!(trace, m)?)?;
    Ok(())
}
