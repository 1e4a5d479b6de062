"""Seeded episodes of a batched policy (`safemerge.policies`) on the Rust batch env: the
per-episode outcomes (`run_episodes`; `run_sumo_episodes` in SafeMerge-SUMO-v0) and a cell's
metrics from them (`cell_metrics`). Shared by the evaluation (training/evaluate.py and its Ray
split, training/ray_eval.py), the safety study and `safemerge experiment lookahead`.
"""

from __future__ import annotations

import math

import numpy as np

from . import _core
from ._core import BatchEnv, load_scenario
from .policies import EGO, Policy, Scales

# Evaluation starts are seeded from here (env i: EVAL_SEED + i), apart from the training envs'
# first starts (seed + i for the training seed).
EVAL_SEED = 10_000
# The collision the ego is responsible for: it hit a vehicle ahead on its path.
EGO_RESPONSIBLE = _core.COLLISION_KINDS.index("ahead")


def _outcomes(episodes: int) -> dict:
    """Zeroed per-episode outcomes: what `_add_step` accumulates."""
    out = {
        "steps": np.zeros(episodes),
        "return": np.zeros(episodes),
        "collision": np.zeros(episodes, dtype=bool),
        # The kind of the collision (an index into safemerge._core.COLLISION_KINDS; 0: none) and
        # whether the filter's plan was valid at the step that led to it.
        "collision_kind": np.zeros(episodes, dtype=np.int64),
        "plan_valid": np.zeros(episodes, dtype=bool),
        "success": np.zeros(episodes, dtype=bool),
        "violation": np.zeros(episodes, dtype=bool),
        "min_distance": np.full(episodes, np.inf),
    }
    for key in ("speed_sum", "abs_du_sum", "filter_active_sum", "infeasible_sum"):
        out[key] = np.zeros(episodes)
    return out


def _add_step(out: dict, a: np.ndarray, reward, info: dict, after: np.ndarray, speed_scale: float) -> None:
    """Adds one step of the episodes still running (`a`, per episode) to `out`; `after` is the
    observation the step left (before any autoreset), `info` a dict of arrays per episode."""
    out["steps"] += a
    out["return"] += np.where(a, reward, 0.0)
    hit = a & info["collision"]
    out["collision"] |= hit
    out["collision_kind"] = np.where(hit, info["collision_kind"], out["collision_kind"])
    out["plan_valid"] |= hit & info["feasible"]
    out["success"] |= a & info["success"]
    out["violation"] |= a & (info["cost"] > 0.0)
    out["min_distance"] = np.where(a, np.minimum(out["min_distance"], info["min_distance"]), out["min_distance"])
    out["speed_sum"] += np.where(a, after[:, EGO["v"]] * speed_scale, 0.0)
    out["abs_du_sum"] += np.where(a, np.abs(info["u_safe"] - info["u_nominal"]), 0.0)
    out["filter_active_sum"] += a & info["filter_active"]
    out["infeasible_sum"] += a & ~info["feasible"]


def run_episodes(policy: Policy, filter_mode: str, episodes: int, seed: int, scenario: str = "random") -> dict:
    """Per-episode outcomes of `policy` under `filter_mode` over `episodes` seeded episodes (env i
    seeded seed + i, its first episode only), with each episode's sums of the per-step values the
    metrics pool. Every array is per episode, so a range of episodes run apart (evaluate --ray)
    gives the same rows as inside the whole batch."""
    env = BatchEnv(episodes, scenario, *policy.env_configs(filter_mode), seed, "same_step")
    speed_scale = Scales.of(scenario).speed_scale
    obs = env.reset(seed)
    active = np.ones(episodes, dtype=bool)
    out = _outcomes(episodes)
    while active.any():
        obs, reward, terminated, truncated, final_obs, was_reset, info = env.step(policy(obs))
        _add_step(out, active, reward, info, np.where(was_reset[:, None], final_obs, obs), speed_scale)
        active = active & ~(terminated | truncated)
    return out


def run_sumo_episodes(policy: Policy, filter_mode: str, episodes: int, seed: int, **keywords) -> dict:
    """`run_episodes` in `SafeMerge-SUMO-v0` (docs/sumo.md; `keywords` are the env's): one env in
    this process, episode i reset with seed + i, the policy called on one observation at a time.
    Adds per episode `failed_merge` (stopped at the acceleration lane's end) and `sumo_collision`
    (SUMO itself reported the ego in a collision)."""
    import gymnasium as gym

    from .sumo_env import SUMO_ID

    env = gym.make(SUMO_ID, filter=filter_mode, action=policy.action, **policy.env_kwargs, **keywords)
    speed_scale = Scales.of("random").speed_scale
    out = _outcomes(episodes)
    out["failed_merge"] = np.zeros(episodes, dtype=bool)
    out["sumo_collision"] = np.zeros(episodes, dtype=bool)
    one = np.ones(1, dtype=bool)
    try:
        for i in range(episodes):
            obs, _ = env.reset(seed=seed + i)
            mine = _outcomes(1)
            while True:
                obs, reward, terminated, truncated, info = env.step(policy(obs[None])[0])
                _add_step(mine, one, reward, {k: np.asarray([v]) for k, v in info.items()}, obs[None], speed_scale)
                if terminated or truncated:
                    break
            for k, v in mine.items():
                out[k][i] = v[0]
            out["failed_merge"][i] = terminated and not info["success"] and not info["collision"]
            out["sumo_collision"][i] = env.unwrapped.sumo_collisions > 0
    finally:
        env.close()
    return out


def cell_metrics(name: str, filter_mode: str, r: dict, scenario: str = "random") -> dict:
    """The metrics of one cell from the per-episode outcomes of `run_episodes`."""
    dt = float(load_scenario(scenario)["filter"]["dt"])
    steps, success = r["steps"], r["success"]
    episodes = len(steps)
    total = steps.sum()
    return {
        "policy": name,
        "filter": filter_mode,
        "episodes": episodes,
        "collision_rate": float(r["collision"].mean()),
        "ego_collision_rate": float((r["collision_kind"] == EGO_RESPONSIBLE).mean()),
        "violation_rate": float(r["violation"].mean()),
        "success_rate": float(success.mean()),
        "time_to_pass_s": float(steps[success].mean() * dt) if success.any() else math.nan,
        "mean_speed": float(r["speed_sum"].sum() / total),
        "mean_abs_du": float(r["abs_du_sum"].sum() / total),
        "filter_active_share": float(r["filter_active_sum"].sum() / total),
        "infeasible_share": float(r["infeasible_sum"].sum() / total),
        "mean_return": float(r["return"].mean()),
    }
