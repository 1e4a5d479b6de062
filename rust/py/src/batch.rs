//! Bindings of `safemerge_core::env::batch`: `BatchEnv`, N envs stepped in one call.

use numpy::{PyArray1, PyArray2, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyString, PyTuple};

use crate::convert::{
    batch_actions, bools, names, opt_unsigned, repr, seed_or_entropy, seed_value, to_py, unsigned,
};
use crate::env::{env_parts, render_array};
use crate::error::py_err;
use crate::sim::record_dict;
use safemerge_core as smc;
use smc::env::{Column, ColumnKind, InfoKeys, InfoOut};

/// N envs stepped in one call into the core, in parallel, with the GIL released (the core of
/// the Gymnasium vector env and the SB3 VecEnv). Env i of a batch seeded with s is the single
/// env `MergeEnv(..., seed=s + i)`; `seed=None` draws s from the OS's entropy. The arguments
/// are `MergeEnv`'s, with `num_envs` and `autoreset` ("next_step", Gymnasium's default, or
/// "same_step", SB3's).
#[pyclass(module = "safemerge._core", name = "BatchEnv")]
pub struct PyBatchEnv {
    inner: smc::BatchEnv,
    /// The core's buffers of what does not go to Python as it is: `final_obs` (returned only
    /// under "same_step") and the observation of a reset. A step writes the rest, the chosen
    /// info keys' columns included, straight into the numpy arrays it returns.
    buf: smc::BatchBuffers,
    keys: InfoKeys,
    /// The keys' Python strings (a key made from a `&str` is a new string every step).
    key_strings: Vec<Py<PyString>>,
}

/// The memory of a numpy array this binding has just made, to write into without numpy's borrow
/// tracking (whose global registry costs more per array than a small batch's step).
///
/// # Safety
/// `array` must be one the caller made and has not handed out yet, so that nothing else can
/// read or write it while the slice lives.
#[allow(clippy::mut_from_ref)] // numpy's own `as_slice_mut` has this shape, under the same contract
unsafe fn fresh<'a, T: numpy::Element, D: numpy::ndarray::Dimension>(
    array: &'a Bound<'_, numpy::PyArray<T, D>>,
) -> PyResult<&'a mut [T]> {
    Ok(array.as_slice_mut()?)
}

/// The memory of `arrays` (made by [`PyBatchEnv::info_arrays`] for `keys`) as the core's columns.
///
/// # Safety
/// As [`fresh`], for every array.
unsafe fn info_columns<'a, 'py>(
    arrays: &'a [Bound<'py, PyAny>],
    keys: &InfoKeys,
) -> PyResult<Vec<Column<'a>>> {
    arrays
        .iter()
        .zip(keys.kinds())
        .map(|(a, k)| {
            Ok(match k {
                ColumnKind::F64 => Column::F64(fresh(a.downcast::<PyArray1<f64>>()?)?),
                ColumnKind::Bool => Column::Bool(fresh(a.downcast::<PyArray1<bool>>()?)?),
                ColumnKind::Int => Column::Int(fresh(a.downcast::<PyArray1<i64>>()?)?),
            })
        })
        .collect()
}

#[pymethods]
impl PyBatchEnv {
    /// `info_keys`: the names of the info keys `step` returns (a sequence of `INFO_KEYS`; None:
    /// all of them).
    #[new]
    #[pyo3(signature = (num_envs, scenario, filter=None, env=None, seed=None, autoreset="next_step", info_keys=None),
           text_signature = "(num_envs, scenario, filter=None, env=None, seed=None, autoreset='next_step', info_keys=None)")]
    fn new(
        num_envs: &Bound<'_, PyAny>,
        scenario: &Bound<'_, PyAny>,
        filter: Option<&Bound<'_, PyAny>>,
        env: Option<&Bound<'_, PyAny>>,
        seed: Option<&Bound<'_, PyAny>>,
        autoreset: &str,
        info_keys: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let num_envs: usize = unsigned("num_envs", num_envs)?;
        let seed = seed_or_entropy("seed", seed)?;
        let mode = smc::Autoreset::parse(autoreset).map_err(py_err)?;
        let keys = match info_keys {
            None => InfoKeys::all(),
            Some(k) => InfoKeys::select(&key_names(k)?).map_err(py_err)?,
        };
        let (scn, cfg) = env_parts(scenario, filter, env)?;
        let inner = smc::BatchEnv::new(num_envs, scn, cfg, seed, mode).map_err(py_err)?;
        let buf = inner.buffers();
        Ok(PyBatchEnv {
            inner,
            buf,
            key_strings: keys
                .names()
                .iter()
                .map(|n| PyString::intern(scenario.py(), n).unbind())
                .collect(),
            keys,
        })
    }

    /// Resets all envs (env i with seed + i), or only those in `mask`. Returns obs (N, obs_dim).
    #[pyo3(signature = (seed=None, mask=None), text_signature = "($self, seed=None, mask=None)")]
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        seed: Option<&Bound<'py, PyAny>>,
        mask: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let seed = opt_unsigned("seed", seed)?;
        match mask {
            None => {
                let (inner, obs) = (&mut self.inner, &mut self.buf.obs);
                py.allow_threads(|| inner.reset(seed, obs))
                    .map_err(py_err)?;
            }
            Some(m) => {
                let m = bools("reset_mask", m)?;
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
    #[pyo3(signature = (actions), text_signature = "($self, actions)")]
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
        let (n, d, od) = (
            self.inner.len(),
            self.inner.action_dim(),
            self.inner.obs_dim(),
        );
        let a = batch_actions("actions", actions, n, d)?;
        let obs = PyArray2::<f32>::zeros(py, [n, od], false);
        let reward = PyArray1::<f64>::zeros(py, n, false);
        let terminated = PyArray1::<bool>::zeros(py, n, false);
        let truncated = PyArray1::<bool>::zeros(py, n, false);
        let reset_flag = PyArray1::<bool>::zeros(py, n, false);
        let info = self.info_arrays(py);
        {
            // SAFETY (each `fresh`, here and in `info_columns`): the arrays were made just above
            // and are not yet returned.
            let out = smc::BatchOut {
                obs: unsafe { fresh(&obs) }?,
                reward: unsafe { fresh(&reward) }?,
                terminated: unsafe { fresh(&terminated) }?,
                truncated: unsafe { fresh(&truncated) }?,
                reset_flag: unsafe { fresh(&reset_flag) }?,
                final_obs: &mut self.buf.final_obs,
                info: InfoOut::Columns(&self.keys, unsafe { info_columns(&info, &self.keys) }?),
            };
            let inner = &mut self.inner;
            py.allow_threads(|| inner.step(&a, out)).map_err(py_err)?;
        }
        let final_obs = match self.inner.autoreset() {
            smc::Autoreset::SameStep => {
                Some(PyArray1::from_slice(py, &self.buf.final_obs).reshape([n, od])?)
            }
            smc::Autoreset::NextStep => None,
        };
        let d = PyDict::new(py);
        for (key, a) in self.key_strings.iter().zip(info) {
            d.set_item(key.bind(py), a)?;
        }
        Ok((obs, reward, terminated, truncated, final_obs, reset_flag, d))
    }

    /// A top-down RGB picture of env `index`, shape (H, W, 3), uint8.
    #[pyo3(signature = (index), text_signature = "($self, index)")]
    fn render_env<'py>(
        &self,
        py: Python<'py>,
        index: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, numpy::PyArray3<u8>>> {
        let index: usize = unsigned("index", index)?;
        render_array(py, self.inner.env(index).map_err(py_err)?.sim())
    }

    /// Env `index`'s current state as a simulator record dict (as `MergeEnv.state`).
    #[pyo3(signature = (index), text_signature = "($self, index)")]
    fn state_env<'py>(
        &self,
        py: Python<'py>,
        index: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let index: usize = unsigned("index", index)?;
        let sim = self.inner.env(index).map_err(py_err)?.sim();
        record_dict(py, sim, sim.last())
    }

    /// The filter settings in force (the same for every env), as a dict.
    #[getter]
    fn filter_config<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        to_py(
            py,
            self.inner.env(0).map_err(py_err)?.sim().filter().config(),
        )
    }

    /// Resets env i with `seeds[i]` (None: its stream continues), only where `mask` is true.
    #[pyo3(signature = (seeds, mask=None), text_signature = "($self, seeds, mask=None)")]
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

    /// The info keys `step` returns, in order.
    #[getter]
    fn info_keys<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyTuple>> {
        PyTuple::new(py, self.keys.names())
    }

    /// The number N of envs.
    #[getter]
    fn num_envs(&self) -> usize {
        self.inner.len()
    }
    /// The length of one env's observation.
    #[getter]
    fn obs_dim(&self) -> usize {
        self.inner.obs_dim()
    }
    /// The length of one env's action.
    #[getter]
    fn action_dim(&self) -> usize {
        self.inner.action_dim()
    }
    /// The scenario's `steps`: where each env truncates.
    #[getter]
    fn max_episode_steps(&self) -> PyResult<usize> {
        Ok(self.inner.env(0).map_err(py_err)?.max_episode_steps())
    }
}

impl PyBatchEnv {
    /// One fresh zeroed array per chosen info key, in key order, for the step to write.
    fn info_arrays<'py>(&self, py: Python<'py>) -> Vec<Bound<'py, PyAny>> {
        let n = self.inner.len();
        self.keys
            .kinds()
            .iter()
            .map(|k| match k {
                ColumnKind::F64 => PyArray1::<f64>::zeros(py, n, false).into_any(),
                ColumnKind::Bool => PyArray1::<bool>::zeros(py, n, false).into_any(),
                ColumnKind::Int => PyArray1::<i64>::zeros(py, n, false).into_any(),
            })
            .collect()
    }

    fn obs_array<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f32>>> {
        PyArray1::from_slice(py, &self.buf.obs).reshape([self.inner.len(), self.inner.obs_dim()])
    }
}

/// The names of a sequence of info keys (a lone string is refused: it is a sequence of letters).
fn key_names(obj: &Bound<'_, PyAny>) -> PyResult<Vec<String>> {
    let bad = || {
        py_err(smc::Error::param(
            "info_keys",
            repr(obj),
            "a sequence of info key names such as (\"cost\", \"collision\")",
        ))
    };
    if obj.is_instance_of::<PyString>() {
        return Err(bad());
    }
    obj.extract().map_err(|_| bad())
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyBatchEnv>()?;
    m.add("AUTORESET_MODES", names(m.py(), smc::Autoreset::NAMES)?)?;
    Ok(())
}
