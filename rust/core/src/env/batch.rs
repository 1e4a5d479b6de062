//! N envs stepped together, in parallel across cores (rayon), writing into caller-owned buffers.
//! Env i of a batch seeded with s is the single env seeded with s + i.

use rayon::prelude::*;

use super::config::EnvConfig;
use super::info_columns::{Column, InfoKeys};
use super::merge::{MergeEnv, StepInfo, Transition};
use crate::error::{Error, Result};
use crate::world::Scenario;

crate::names::named_enum! {
    /// When a finished sub-env starts its next episode (Gymnasium's `AutoresetMode`).
    pub enum Autoreset: "autoreset" {
        /// Gymnasium's default: the step after the last one resets (action ignored, reward 0).
        NextStep = "next_step",
        /// SB3's convention: reset within the same step; the last observation goes to `final_obs`.
        SameStep = "same_step",
    }
}

/// Caller-owned output buffers of one batch step (row i belongs to env i).
pub struct BatchOut<'a> {
    /// N × obs_dim.
    pub obs: &'a mut [f32],
    pub reward: &'a mut [f64],
    pub terminated: &'a mut [bool],
    pub truncated: &'a mut [bool],
    /// SameStep only: N × obs_dim, the last observation of an episode that ended this step.
    pub final_obs: &'a mut [f32],
    /// Whether row i of `final_obs` is set (SameStep), or whether env i was reset at this step (NextStep).
    pub reset_flag: &'a mut [bool],
    pub info: InfoOut<'a>,
}

/// Where a batch step writes each env's [`StepInfo`].
pub enum InfoOut<'a> {
    /// Row i is env i's info.
    Rows(&'a mut [StepInfo]),
    /// The chosen keys' columns (in the order of [`InfoKeys::names`], N rows each), written by
    /// the thread that steps each env: what a vector env returns. One pass over the rows after
    /// the step, on one thread, cost about a quarter of the bindings' step at N = 4096
    /// (BENCHMARKS.md, "The info columns, written where each env steps").
    Columns(&'a InfoKeys, Vec<Column<'a>>),
}

impl<'a> InfoOut<'a> {
    fn check(&self, n: usize) -> Result<()> {
        match self {
            InfoOut::Rows(r) if r.len() != n => Err(Error::shape(
                "info",
                format!("{} rows", r.len()),
                format!("{n} rows"),
            )),
            InfoOut::Rows(_) => Ok(()),
            InfoOut::Columns(keys, cols) => keys.check_columns(cols, n),
        }
    }

    /// Row `i` := `info`.
    #[inline]
    fn set(&mut self, i: usize, info: &StepInfo) {
        match self {
            InfoOut::Rows(r) => r[i] = *info,
            InfoOut::Columns(keys, cols) => keys.write_row(info, cols, i),
        }
    }

    /// Cut into consecutive pieces of `size` rows, `pieces` of them (the batch's chunks).
    fn into_chunks(self, size: usize, pieces: usize) -> Vec<InfoOut<'a>> {
        match self {
            InfoOut::Rows(r) => r.chunks_mut(size).map(InfoOut::Rows).collect(),
            InfoOut::Columns(keys, cols) => {
                let mut parts: Vec<Vec<Column<'a>>> = (0..pieces)
                    .map(|_| Vec::with_capacity(cols.len()))
                    .collect();
                for col in cols {
                    for (part, piece) in parts.iter_mut().zip(col.into_chunks(size)) {
                        part.push(piece);
                    }
                }
                parts
                    .into_iter()
                    .map(|c| InfoOut::Columns(keys, c))
                    .collect()
            }
        }
    }
}

/// Owned output buffers sized for one batch; [`BatchBuffers::out`] lends them to [`BatchEnv::step`].
#[derive(Debug, Clone, Default, PartialEq)]
pub struct BatchBuffers {
    pub obs: Vec<f32>,
    pub final_obs: Vec<f32>,
    pub reward: Vec<f64>,
    pub terminated: Vec<bool>,
    pub truncated: Vec<bool>,
    pub reset_flag: Vec<bool>,
    pub info: Vec<StepInfo>,
}

impl BatchBuffers {
    pub fn new(n: usize, obs_dim: usize) -> Self {
        BatchBuffers {
            obs: vec![0.0; n * obs_dim],
            final_obs: vec![0.0; n * obs_dim],
            reward: vec![0.0; n],
            terminated: vec![false; n],
            truncated: vec![false; n],
            reset_flag: vec![false; n],
            info: vec![StepInfo::default(); n],
        }
    }

    pub fn out(&mut self) -> BatchOut<'_> {
        BatchOut {
            obs: &mut self.obs,
            reward: &mut self.reward,
            terminated: &mut self.terminated,
            truncated: &mut self.truncated,
            final_obs: &mut self.final_obs,
            reset_flag: &mut self.reset_flag,
            info: InfoOut::Rows(&mut self.info),
        }
    }
}

/// Below this many envs per thread the batch steps sequentially (rayon's overhead would dominate).
const MIN_PER_TASK: usize = 128;

#[derive(Debug, Clone)]
pub struct BatchEnv {
    envs: Vec<MergeEnv>,
    autoreset: Autoreset,
    obs_dim: usize,
    act_dim: usize,
}

impl BatchEnv {
    /// `n` envs of `scenario` and `cfg`; env i is the single env seeded with `seed + i`.
    pub fn new(
        n: usize,
        scenario: Scenario,
        cfg: EnvConfig,
        seed: u64,
        autoreset: Autoreset,
    ) -> Result<Self> {
        if n == 0 {
            return Err(Error::param("num_envs", 0, "num_envs >= 1"));
        }
        let first = MergeEnv::new(scenario, cfg, seed)?;
        let (obs_dim, act_dim) = (first.obs_dim(), first.action_dim());
        let mut envs = Vec::with_capacity(n);
        envs.push(first);
        for i in 1..n {
            let mut e = envs[0].clone();
            let mut scratch = vec![0.0; obs_dim];
            e.reset(Some(seed.wrapping_add(i as u64)), &mut scratch);
            envs.push(e);
        }
        Ok(BatchEnv {
            envs,
            autoreset,
            obs_dim,
            act_dim,
        })
    }

    pub fn len(&self) -> usize {
        self.envs.len()
    }
    pub fn is_empty(&self) -> bool {
        self.envs.is_empty()
    }
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }
    pub fn action_dim(&self) -> usize {
        self.act_dim
    }
    pub fn envs(&self) -> &[MergeEnv] {
        &self.envs
    }
    /// Env `index`; an error names the index and the batch's size.
    pub fn env(&self, index: usize) -> Result<&MergeEnv> {
        self.envs
            .get(index)
            .ok_or_else(|| Error::param("index", index, format!("index < {}", self.envs.len())))
    }
    pub fn autoreset(&self) -> Autoreset {
        self.autoreset
    }
    /// Output buffers of the right sizes for this batch.
    pub fn buffers(&self) -> BatchBuffers {
        BatchBuffers::new(self.envs.len(), self.obs_dim)
    }

    fn check_len(&self, field: &str, len: usize, per_env: usize) -> Result<()> {
        let want = self.envs.len() * per_env;
        if len != want {
            return Err(Error::shape(
                field,
                format!("{len} elements"),
                format!("{want} ({} × {per_env})", self.envs.len()),
            ));
        }
        Ok(())
    }

    /// Resets every env (env i with seed s + i when a seed is given) into `obs` (N × obs_dim).
    pub fn reset(&mut self, seed: Option<u64>, obs: &mut [f32]) -> Result<()> {
        self.check_len("obs", obs.len(), self.obs_dim)?;
        let d = self.obs_dim;
        self.envs
            .par_iter_mut()
            .zip(obs.par_chunks_mut(d))
            .with_min_len(MIN_PER_TASK)
            .enumerate()
            .for_each(|(i, (e, o))| {
                e.reset(seed.map(|s| s.wrapping_add(i as u64)), o);
            });
        Ok(())
    }

    /// Resets only the envs whose `mask` entry is true (Gymnasium's `reset(options={"reset_mask": …})`);
    /// the rows of the others get their current observation (the one their last step wrote).
    pub fn reset_masked(
        &mut self,
        seed: Option<u64>,
        mask: &[bool],
        obs: &mut [f32],
    ) -> Result<()> {
        self.check_len("reset_mask", mask.len(), 1)?;
        self.check_len("obs", obs.len(), self.obs_dim)?;
        let d = self.obs_dim;
        for (i, (e, o)) in self.envs.iter_mut().zip(obs.chunks_mut(d)).enumerate() {
            if mask[i] {
                e.reset(seed.map(|s| s.wrapping_add(i as u64)), o);
            } else {
                e.observe(o);
            }
        }
        Ok(())
    }

    /// Resets env i with its own `seeds[i]` (None: its stream continues), only where `mask` is
    /// true when given (Gymnasium's per-env seed lists); the rows of the others get their current
    /// observation. Every length is checked first: on an error no env is reset.
    pub fn reset_seeds(
        &mut self,
        seeds: &[Option<u64>],
        mask: Option<&[bool]>,
        obs: &mut [f32],
    ) -> Result<()> {
        self.check_len("seed", seeds.len(), 1)?;
        if let Some(m) = mask {
            self.check_len("reset_mask", m.len(), 1)?;
        }
        self.check_len("obs", obs.len(), self.obs_dim)?;
        let d = self.obs_dim;
        for (i, (e, o)) in self.envs.iter_mut().zip(obs.chunks_mut(d)).enumerate() {
            if mask.is_none_or(|m| m[i]) {
                e.reset(seeds[i], o);
            } else {
                e.observe(o);
            }
        }
        Ok(())
    }

    /// Steps every env with its row of `actions` (N × action_dim, each in [-1, 1], clipped).
    /// A non-finite action anywhere is an error and no env moves.
    pub fn step(&mut self, actions: &[f64], out: BatchOut<'_>) -> Result<()> {
        self.check_len("actions", actions.len(), self.act_dim)?;
        if let Some(k) = actions.iter().position(|a| !a.is_finite()) {
            return Err(Error::param(
                format!("actions[{}, {}]", k / self.act_dim, k % self.act_dim),
                actions[k],
                "a finite number",
            ));
        }
        let n = self.envs.len();
        for (f, len, per) in [
            ("obs", out.obs.len(), self.obs_dim),
            ("final_obs", out.final_obs.len(), self.obs_dim),
            ("reward", out.reward.len(), 1),
            ("terminated", out.terminated.len(), 1),
            ("truncated", out.truncated.len(), 1),
            ("reset_flag", out.reset_flag.len(), 1),
        ] {
            self.check_len(f, len, per)?;
        }
        out.info.check(n)?;
        let (d, a, mode) = (self.obs_dim, self.act_dim, self.autoreset);
        let threads = rayon::current_num_threads().max(1);
        let chunk = n.div_ceil(threads * 4).max(MIN_PER_TASK);
        let work =
            |(((((((envs, act), obs), fin), rew), term), trunc), (flag, mut info)): ChunkRefs<
                '_,
            >| {
                for (i, e) in envs.iter_mut().enumerate() {
                    let o = &mut obs[i * d..(i + 1) * d];
                    let row = step_one(
                        e,
                        &act[i * a..(i + 1) * a],
                        o,
                        &mut fin[i * d..(i + 1) * d],
                        mode,
                    );
                    rew[i] = row.0.reward;
                    term[i] = row.0.terminated;
                    trunc[i] = row.0.truncated;
                    info.set(i, &row.0.info);
                    flag[i] = row.1;
                }
            };
        if n <= chunk {
            // Too few envs to be worth a thread hop: step them here.
            let refs = (
                (
                    (
                        (
                            (
                                ((&mut self.envs[..], actions), &mut *out.obs),
                                &mut *out.final_obs,
                            ),
                            &mut *out.reward,
                        ),
                        &mut *out.terminated,
                    ),
                    &mut *out.truncated,
                ),
                (&mut *out.reset_flag, out.info),
            );
            work(refs);
            return Ok(());
        }
        let info = out.info.into_chunks(chunk, n.div_ceil(chunk));
        self.envs
            .par_chunks_mut(chunk)
            .zip(actions.par_chunks(chunk * a))
            .zip(out.obs.par_chunks_mut(chunk * d))
            .zip(out.final_obs.par_chunks_mut(chunk * d))
            .zip(out.reward.par_chunks_mut(chunk))
            .zip(out.terminated.par_chunks_mut(chunk))
            .zip(out.truncated.par_chunks_mut(chunk))
            .zip(
                out.reset_flag
                    .par_chunks_mut(chunk)
                    .zip(info.into_par_iter()),
            )
            .for_each(work);
        Ok(())
    }
}

type ChunkRefs<'a> = (
    (
        (
            (
                (
                    ((&'a mut [MergeEnv], &'a [f64]), &'a mut [f32]),
                    &'a mut [f32],
                ),
                &'a mut [f64],
            ),
            &'a mut [bool],
        ),
        &'a mut [bool],
    ),
    (&'a mut [bool], InfoOut<'a>),
);

/// One env's step under an autoreset mode; returns the transition and the reset flag.
fn step_one(
    e: &mut MergeEnv,
    action: &[f64],
    obs: &mut [f32],
    final_obs: &mut [f32],
    mode: Autoreset,
) -> (Transition, bool) {
    match mode {
        Autoreset::NextStep if e.done() => {
            e.reset(None, obs);
            (Transition::default(), true)
        }
        Autoreset::NextStep => (e.step_unchecked(action, obs), false),
        Autoreset::SameStep => {
            let tr = e.step_unchecked(action, obs);
            if tr.terminated || tr.truncated {
                final_obs.copy_from_slice(obs);
                e.reset(None, obs);
                (tr, true)
            } else {
                (tr, false)
            }
        }
    }
}
