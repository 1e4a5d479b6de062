//! Bindings of `safemerge_core::env::batch`: `BatchEnv`, N envs stepped in one call.

use numpy::{PyArray1, PyArray2, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::convert::{
    batch_actions, bools, columns_dict, names, opt_unsigned, seed_value, to_py, unsigned,
};
use crate::env::{env_parts, render_array};
use crate::error::py_err;
use crate::sim::record_dict;
use safemerge_core as smc;

/// N envs stepped in one call into the core, in parallel, with the GIL released (the core of
/// the Gymnasium vector env and the SB3 VecEnv). Env i of a batch seeded with s is the single
/// env `MergeEnv(..., seed=s + i)`. The arguments are `MergeEnv`'s, with `num_envs` and
/// `autoreset` ("next_step", Gymnasium's default, or "same_step", SB3's).
#[pyclass(module = "safemerge._core", name = "BatchEnv")]
pub struct PyBatchEnv {
    inner: smc::BatchEnv,
    buf: smc::BatchBuffers,
}

#[pymethods]
impl PyBatchEnv {
    #[new]
    #[pyo3(signature = (num_envs, scenario, filter=None, env=None, seed=None, autoreset="next_step"),
           text_signature = "(num_envs, scenario, filter=None, env=None, seed=0, autoreset='next_step')")]
    fn new(
        num_envs: &Bound<'_, PyAny>,
        scenario: &Bound<'_, PyAny>,
        filter: Option<&Bound<'_, PyAny>>,
        env: Option<&Bound<'_, PyAny>>,
        seed: Option<&Bound<'_, PyAny>>,
        autoreset: &str,
    ) -> PyResult<Self> {
        let num_envs: usize = unsigned("num_envs", num_envs)?;
        let seed = opt_unsigned("seed", seed)?.unwrap_or(0);
        let mode = smc::Autoreset::parse(autoreset).map_err(py_err)?;
        let (scn, cfg) = env_parts(scenario, filter, env)?;
        let inner = smc::BatchEnv::new(num_envs, scn, cfg, seed, mode).map_err(py_err)?;
        let buf = inner.buffers();
        Ok(PyBatchEnv { inner, buf })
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
                smc::Autoreset::SameStep => {
                    Some(PyArray1::from_slice(py, &b.final_obs).reshape([n, d])?)
                }
                smc::Autoreset::NextStep => None,
            },
            PyArray1::from_slice(py, &b.reset_flag),
            columns_dict(py, &b.info)?,
        ))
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
    fn obs_array<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f32>>> {
        PyArray1::from_slice(py, &self.buf.obs).reshape([self.inner.len(), self.inner.obs_dim()])
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyBatchEnv>()?;
    m.add("AUTORESET_MODES", names(m.py(), smc::Autoreset::NAMES)?)?;
    Ok(())
}
