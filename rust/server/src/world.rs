//! A world: N envs of the core's batch env, created from settings that are the `gym.make`
//! keywords plus `num_envs` and `seed`, stepped through the protocol's step and reset.
//!
//! Sequence semantics (the protocol's): after join, reset or reset_world the next step starts a
//! sequence: it returns the current observation and ignores the actions. Sub-envs autoreset as
//! in the in-process vector env (Gymnasium's NEXT_STEP): the step after an env's last one resets
//! it, ignores its action, and reports `reset` for it.

use std::collections::HashMap;

use safemerge_core as smc;
use smc::env::{Column, ColumnKind, InfoKeys};
use smc::env::{ENV_KEYWORDS, FILTER_KEYWORDS};
use smc::{Autoreset, BatchBuffers, BatchEnv, Scenario, StepInfo};

use crate::error::{Code, RpcError};
use crate::proto::{
    ActionObservationSpecs, DataType, EnvironmentStateType, Settings, StepRequest, StepResponse,
    Tensor, TensorSpec,
};
use crate::tensor::{self, setting_value};

/// How much one server may hold, so that no client can exhaust its memory.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Limits {
    /// Worlds alive at once, over all clients.
    pub max_worlds: usize,
    /// Envs in one world (`num_envs`).
    pub max_num_envs: usize,
    /// The largest message (request or response) in bytes.
    pub max_message_bytes: usize,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            max_worlds: 64,
            max_num_envs: 8192,
            max_message_bytes: 16 << 20,
        }
    }
}

/// The settings of create_world besides the `gym.make` keywords.
pub const WORLD_SETTINGS: [&str; 5] = [
    "num_envs",
    "seed",
    "scenario",
    "max_episode_steps",
    "time_limit",
];
/// The settings of reset and reset_world.
pub const RESET_SETTINGS: [&str; 3] = ["seed", "seeds", "reset_mask"];

/// The uid of the one action (N × action dim, float64 in [-1, 1]).
pub const ACTION: u64 = 1;
/// The observation uids before the info keys (which follow from 7 on, in the core's order).
pub const OBSERVATION: u64 = 1;
pub const REWARD: u64 = 2;
pub const DISCOUNT: u64 = 3;
pub const TERMINATED: u64 = 4;
pub const TRUNCATED: u64 = 5;
pub const RESET: u64 = 6;
const FIRST_INFO: u64 = 7;

pub struct World {
    batch: BatchEnv,
    buf: BatchBuffers,
    specs: ActionObservationSpecs,
    /// Every info key, in the core's order (uids from `FIRST_INFO` on).
    info_keys: InfoKeys,
    /// The next step starts a sequence (returns the current observation, ignores the actions).
    pending: bool,
}

fn setting_err(name: &str, value: &toml::Value, expected: &str) -> RpcError {
    RpcError::invalid(format!(
        "invalid value for setting `{name}`: {value} (expected {expected})"
    ))
}

fn int_in(name: &str, v: &toml::Value, lo: i64, hi: i64) -> Result<i64, RpcError> {
    match v.as_integer() {
        Some(i) if (lo..=hi).contains(&i) => Ok(i),
        _ => Err(setting_err(name, v, &format!("an int in {lo}..={hi}"))),
    }
}

fn known_settings() -> String {
    let mut all: Vec<&str> = WORLD_SETTINGS.to_vec();
    all.extend(FILTER_KEYWORDS);
    all.extend(ENV_KEYWORDS);
    format!("{}, reward.<weight>", all.join(", "))
}

fn scenario_from(v: &toml::Value) -> Result<Scenario, RpcError> {
    let Some(s) = v.as_str() else {
        return Err(setting_err("scenario", v, "a string"));
    };
    // A TOML document is inline text; otherwise a name. The server reads no client-named files.
    if s.contains('=') {
        return Scenario::from_toml(s).map_err(RpcError::from);
    }
    match smc::world::scenario::EMBEDDED.iter().find(|(n, _)| *n == s) {
        Some(_) => Scenario::named(s).map_err(RpcError::from),
        None => Err(setting_err(
            "scenario",
            v,
            &format!(
                "one of {:?} or a scenario's TOML text",
                smc::world::scenario::EMBEDDED
                    .iter()
                    .map(|(n, _)| *n)
                    .collect::<Vec<_>>()
            ),
        )),
    }
}

impl World {
    /// A world from create_world's settings; no settings: `SafeMerge-v0`, one env, seed 0.
    pub fn create(settings: &Settings, limits: &Limits) -> Result<World, RpcError> {
        let mut keywords = toml::Table::new();
        let mut reward = toml::Table::new();
        let mut world: HashMap<&str, toml::Value> = HashMap::new();
        let mut names: Vec<&String> = settings.keys().collect();
        names.sort();
        for name in names {
            let v = setting_value(name, &settings[name])?;
            if let Some(w) = WORLD_SETTINGS.iter().find(|w| **w == name) {
                world.insert(w, v);
            } else if let Some(weight) = name.strip_prefix("reward.") {
                reward.insert(weight.to_string(), v);
            } else if name == "reward" {
                // A table in TOML's inline syntax, e.g. "{w_speed = 0.2}".
                let text = v.as_str().ok_or_else(|| {
                    setting_err(name, &v, "a TOML inline table such as \"{w_speed = 0.2}\"")
                })?;
                let t: toml::Table = toml::from_str(&format!("reward = {text}"))
                    .map_err(|e| RpcError::invalid(format!("setting `reward`: {e}")))?;
                if let Some(toml::Value::Table(t)) = t.get("reward") {
                    reward.extend(t.clone());
                }
            } else if FILTER_KEYWORDS.contains(&name.as_str())
                || ENV_KEYWORDS.contains(&name.as_str())
            {
                keywords.insert(name.clone(), v);
            } else {
                return Err(RpcError::invalid(format!(
                    "unknown setting `{name}` (the settings: {})",
                    known_settings()
                )));
            }
        }
        if !reward.is_empty() {
            keywords.insert("reward".into(), toml::Value::Table(reward));
        }
        let kw: smc::Keywords = smc::error::deserialize("", toml::Value::Table(keywords))?;
        let (overrides, mut cfg) = kw.configs()?;
        let num_envs = match world.get("num_envs") {
            Some(v) => int_in("num_envs", v, 1, limits.max_num_envs as i64)? as usize,
            None => 1,
        };
        let seed = match world.get("seed") {
            Some(v) => int_in("seed", v, 0, i64::MAX)? as u64,
            None => 0,
        };
        let mut scenario = match world.get("scenario") {
            Some(v) => scenario_from(v)?,
            None => Scenario::named("random")?,
        };
        if let Some(v) = world.get("max_episode_steps") {
            scenario.steps = int_in("max_episode_steps", v, 1, i64::MAX)? as usize;
        }
        if let Some(v) = world.get("time_limit") {
            cfg.time_limit = v
                .as_bool()
                .ok_or_else(|| setting_err("time_limit", v, "a bool"))?;
        }
        scenario.override_filter(&overrides)?;
        let mut batch = BatchEnv::new(num_envs, scenario, cfg, seed, Autoreset::NextStep)?;
        let mut buf = batch.buffers();
        batch.reset(Some(seed), &mut buf.obs)?;
        let info_keys = InfoKeys::all();
        let specs = specs_of(&batch, &info_keys);
        let mut w = World {
            batch,
            buf,
            specs,
            info_keys,
            pending: true,
        };
        w.start_sequence(None);
        Ok(w)
    }

    pub fn num_envs(&self) -> usize {
        self.batch.len()
    }
    pub fn specs(&self) -> &ActionObservationSpecs {
        &self.specs
    }

    /// The next step starts a sequence (after join): it returns the current observation, with
    /// `reset` set only for envs reset since the last step.
    pub fn restart_sequence(&mut self) {
        if !self.pending {
            let none = vec![false; self.batch.len()];
            self.start_sequence(Some(&none));
        }
    }

    /// Marks the envs in `mask` (all when None) as reset: the next step returns the current
    /// observation with reward 0 and `reset` set for them.
    fn start_sequence(&mut self, mask: Option<&[bool]>) {
        let b = &mut self.buf;
        b.reward.fill(0.0);
        b.terminated.fill(false);
        b.truncated.fill(false);
        b.info.fill(StepInfo::default());
        match mask {
            Some(m) => b.reset_flag.copy_from_slice(m),
            None => b.reset_flag.fill(true),
        }
        self.pending = true;
    }

    /// reset and reset_world: `seed` (env i gets seed + i), or `seeds` (one per env, negative:
    /// its stream goes on), and `reset_mask` (only these envs). On an error nothing changes.
    pub fn reset(&mut self, settings: &Settings) -> Result<(), RpcError> {
        let n = self.batch.len();
        let mut seed = None;
        let mut seeds = None;
        let mut mask = None;
        for (name, t) in settings {
            let v = setting_value(name, t)?;
            match name.as_str() {
                "seed" => seed = Some(int_in("seed", &v, 0, i64::MAX)? as u64),
                "seeds" => {
                    let list = v.as_array().filter(|a| a.len() == n).ok_or_else(|| {
                        setting_err(name, &v, &format!("{n} ints (negative: no seed)"))
                    })?;
                    seeds = Some(
                        list.iter()
                            .map(|s| match s.as_integer() {
                                Some(i) if i >= 0 => Ok(Some(i as u64)),
                                Some(_) => Ok(None),
                                None => Err(setting_err(name, s, "an int")),
                            })
                            .collect::<Result<Vec<_>, _>>()?,
                    );
                }
                "reset_mask" => {
                    let list = v
                        .as_array()
                        .filter(|a| a.len() == n)
                        .and_then(|a| {
                            a.iter()
                                .map(toml::Value::as_bool)
                                .collect::<Option<Vec<_>>>()
                        })
                        .ok_or_else(|| setting_err(name, &v, &format!("{n} bools")))?;
                    mask = Some(list);
                }
                _ => {
                    return Err(RpcError::invalid(format!(
                        "unknown reset setting `{name}` (the settings: {})",
                        RESET_SETTINGS.join(", ")
                    )))
                }
            }
        }
        if seed.is_some() && seeds.is_some() {
            return Err(RpcError::invalid(
                "reset settings `seed` and `seeds` exclude each other",
            ));
        }
        let obs = &mut self.buf.obs;
        match (&seeds, &mask) {
            (Some(s), m) => self.batch.reset_seeds(s, m.as_deref(), obs)?,
            (None, Some(m)) => self.batch.reset_masked(seed, m, obs)?,
            (None, None) => self.batch.reset(seed, obs)?,
        }
        self.start_sequence(mask.as_deref());
        Ok(())
    }

    /// One step of every env, or the start of a sequence; only the requested observations are
    /// in the response. On an error nothing changes.
    pub fn step(&mut self, req: &StepRequest) -> Result<StepResponse, RpcError> {
        for uid in &req.requested_observations {
            if !self.specs.observations.contains_key(uid) {
                return Err(RpcError::new(
                    Code::NotFound,
                    format!(
                        "requested observation uid {uid} is not in the specs (uids 1..={})",
                        self.specs.observations.len()
                    ),
                ));
            }
        }
        if self.pending {
            // The start of a sequence: the actions are ignored.
            self.pending = false;
        } else {
            if let Some(uid) = req.actions.keys().find(|&&u| u != ACTION) {
                return Err(RpcError::new(
                    Code::NotFound,
                    format!(
                        "unknown action uid {uid} (the one action is uid {ACTION}, \"action\")"
                    ),
                ));
            }
            let t = req.actions.get(&ACTION).ok_or_else(|| {
                RpcError::invalid(format!("step needs the action, uid {ACTION} (\"action\")"))
            })?;
            let shape = [self.batch.len(), self.batch.action_dim()];
            let a = tensor::action_values("action", t, &shape, (-1.0, 1.0))?;
            let (batch, buf) = (&mut self.batch, &mut self.buf);
            batch.step(&a, buf.out())?;
        }
        Ok(StepResponse {
            state: self.state() as i32,
            observations: self.observations(&req.requested_observations)?,
        })
    }

    /// TERMINATED when every env's episode ended by termination at this step, INTERRUPTED when
    /// every env's ended and some by truncation, RUNNING otherwise (with N = 1: env 0's state).
    fn state(&self) -> EnvironmentStateType {
        let b = &self.buf;
        let ended = b.terminated.iter().zip(&b.truncated).all(|(a, b)| *a || *b);
        match (ended, b.terminated.iter().all(|t| *t)) {
            (true, true) => EnvironmentStateType::Terminated,
            (true, false) => EnvironmentStateType::Interrupted,
            _ => EnvironmentStateType::Running,
        }
    }

    fn observations(&mut self, uids: &[u64]) -> Result<HashMap<u64, Tensor>, RpcError> {
        let (n, b) = (self.batch.len(), &self.buf);
        let mut out = HashMap::with_capacity(uids.len());
        let mut columns: Option<Vec<InfoColumn>> = None;
        for &uid in uids {
            if out.contains_key(&uid) {
                continue;
            }
            let t = match uid {
                OBSERVATION => tensor::floats(&[n, self.batch.obs_dim()], b.obs.clone()),
                REWARD => tensor::doubles(&[n], b.reward.clone()),
                DISCOUNT => tensor::doubles(
                    &[n],
                    b.terminated
                        .iter()
                        .map(|&t| if t { 0.0 } else { 1.0 })
                        .collect(),
                ),
                TERMINATED => tensor::bools(&[n], b.terminated.clone()),
                TRUNCATED => tensor::bools(&[n], b.truncated.clone()),
                RESET => tensor::bools(&[n], b.reset_flag.clone()),
                _ => {
                    let j = (uid - FIRST_INFO) as usize;
                    let cols = match &mut columns {
                        Some(c) => c,
                        None => columns.insert(info_columns(&self.info_keys, &b.info)?),
                    };
                    match std::mem::replace(&mut cols[j], InfoColumn::F64(Vec::new())) {
                        InfoColumn::F64(x) => tensor::doubles(&[n], x),
                        InfoColumn::Bool(x) => tensor::bools(&[n], x),
                        InfoColumn::Int(x) => tensor::int64s(&[n], x),
                    }
                }
            };
            out.insert(uid, t);
        }
        Ok(out)
    }
}

/// One info key's values, a tensor's contents.
enum InfoColumn {
    F64(Vec<f64>),
    Bool(Vec<bool>),
    Int(Vec<i64>),
}

/// Every info key's column, written by the core's [`InfoKeys::write`] (row by row, as the batch
/// step writes the bindings' columns).
fn info_columns(keys: &InfoKeys, rows: &[StepInfo]) -> Result<Vec<InfoColumn>, RpcError> {
    let n = rows.len();
    let mut owned: Vec<InfoColumn> = keys
        .kinds()
        .iter()
        .map(|k| match k {
            ColumnKind::F64 => InfoColumn::F64(vec![0.0; n]),
            ColumnKind::Bool => InfoColumn::Bool(vec![false; n]),
            ColumnKind::Int => InfoColumn::Int(vec![0; n]),
        })
        .collect();
    let mut cols: Vec<Column<'_>> = owned
        .iter_mut()
        .map(|c| match c {
            InfoColumn::F64(x) => Column::F64(x),
            InfoColumn::Bool(x) => Column::Bool(x),
            InfoColumn::Int(x) => Column::Int(x),
        })
        .collect();
    keys.write(rows, &mut cols)?;
    Ok(owned)
}

fn specs_of(batch: &BatchEnv, info: &InfoKeys) -> ActionObservationSpecs {
    use DataType as D;
    let n = batch.len();
    let actions = HashMap::from([(
        ACTION,
        tensor::spec(
            "action",
            D::Double,
            &[n, batch.action_dim()],
            Some((-1.0, 1.0)),
        ),
    )]);
    let mut obs: HashMap<u64, TensorSpec> = HashMap::from([
        (
            OBSERVATION,
            tensor::spec(
                "observation",
                D::Float,
                &[n, batch.obs_dim()],
                Some((-1.0, 1.0)),
            ),
        ),
        (REWARD, tensor::spec("reward", D::Double, &[n], None)),
        (
            DISCOUNT,
            tensor::spec("discount", D::Double, &[n], Some((0.0, 1.0))),
        ),
        (TERMINATED, tensor::spec("terminated", D::Bool, &[n], None)),
        (TRUNCATED, tensor::spec("truncated", D::Bool, &[n], None)),
        (RESET, tensor::spec("reset", D::Bool, &[n], None)),
    ]);
    for (j, (name, kind)) in info.names().iter().zip(info.kinds()).enumerate() {
        let dtype = match kind {
            ColumnKind::F64 => D::Double,
            ColumnKind::Bool => D::Bool,
            ColumnKind::Int => D::Int64,
        };
        obs.insert(FIRST_INFO + j as u64, tensor::spec(name, dtype, &[n], None));
    }
    ActionObservationSpecs {
        actions,
        observations: obs,
    }
}
