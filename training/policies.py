"""Baseline policies and a loader for trained SB3 models, all batched: obs (N, 24) -> actions (N, act_dim).

Each policy carries the env action mode it was built for (`accel` or `accel_alpha`), so the
evaluation builds the matching env. Baselines act in `accel` mode: one component in [-1, 1]
mapped linearly to the nominal acceleration u_bar in [U_MIN, U_MAX].
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

U_MIN, U_MAX = -5.0, 3.0  # m/s^2, the filter bounds of every shipped scenario
V_SCALE, POS_SCALE, REL_V_SCALE, LAT_SCALE = 40.0, 150.0, 30.0, 4.0  # observation scales
RAMP_ANGLE = np.deg2rad(15.0)
BASELINES = ("random", "constant", "gap")


@dataclass
class Policy:
    """A named batched policy and the env action mode it expects."""

    name: str
    act: Callable[[np.ndarray], np.ndarray]
    action: str = "accel"

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return self.act(np.asarray(obs, dtype=np.float32))


def accel_to_action(u: np.ndarray) -> np.ndarray:
    """Acceleration [m/s^2] -> the action in [-1, 1] (shape (N, 1))."""
    a = (np.asarray(u, dtype=np.float64) - U_MIN) / (U_MAX - U_MIN) * 2.0 - 1.0
    return np.clip(a, -1.0, 1.0).reshape(-1, 1).astype(np.float32)


def random_policy(seed: int = 0) -> Policy:
    """Uniform actions in [-1, 1], reproducible from `seed`."""
    rng = np.random.default_rng(seed)
    return Policy("random", lambda obs: rng.uniform(-1.0, 1.0, (len(obs), 1)).astype(np.float32))


def constant_policy() -> Policy:
    """Keep the current speed: u_bar = 0 (action 0.25)."""
    return Policy("constant", lambda obs: accel_to_action(np.zeros(len(obs))))


def gap_policy(
    v_target: float = 25.0,
    k_speed: float = 0.5,
    conflict_s: float = 2.0,
    brake: float = -3.0,
    headway_s: float = 1.5,
    min_gap: float = 10.0,
    comfort_brake: float = 2.0,
) -> Policy:
    """Rule-based gap seeking from the observation alone.

    * Merge conflicts: for every vehicle still on the ramp (below the main road), the merge point
      x = 0 is located from the ramp geometry (the ramp is the line y = x tan 15deg, x < 0), which
      gives both arrival times t_ego = d_ego / v_ego and t_ramp = d_ramp / v_ramp (the ego's own
      position is clipped in the observation while it is more than 30 m before the merge point).
      The vehicle with the smallest |t_ego - t_ramp| < `conflict_s` decides: if the ego would
      arrive first it accelerates at U_MAX to clear the gap, otherwise it brakes at `brake` to
      merge behind it.
    * Otherwise it tracks `v_target` (u = k_speed (v_target - v)).
    * Main-road vehicles ahead (including merged ones) cap u by the IDM law with desired gap
      min_gap + v headway_s (+ the IDM closing-speed term with `comfort_brake`).
    """

    def act(obs: np.ndarray) -> np.ndarray:
        v = np.maximum(obs[:, 0] * V_SCALE, 0.1)
        y_ego = obs[:, 3] * LAT_SCALE
        others = obs[:, 4:].reshape(len(obs), -1, 5)
        dx, dy = others[..., 0] * POS_SCALE, others[..., 1] * POS_SCALE
        vx, vy = v[:, None] + others[..., 2] * REL_V_SCALE, others[..., 3] * REL_V_SCALE
        present = others[..., 4] > 0.5
        y_abs = y_ego[:, None] + dy

        on_ramp = present & (y_abs < -0.5)
        d_ego = dx - y_abs / np.tan(RAMP_ANGLE)  # ego distance to the merge point
        d_ramp = -y_abs / np.sin(RAMP_ANGLE)
        t_ego = d_ego / v[:, None]
        t_ramp = d_ramp / np.maximum(np.hypot(vx, vy), 0.1)
        dt = np.where(on_ramp & (d_ego > 0.0), t_ego - t_ramp, np.inf)
        k = np.argmin(np.abs(dt), axis=1)
        closest = dt[np.arange(len(obs)), k]
        conflict = np.abs(closest) < conflict_s

        u = np.clip(k_speed * (v_target - v), U_MIN, U_MAX)
        u = np.where(conflict, np.where(closest < 0.0, U_MAX, brake), u)

        ahead = present & ~on_ramp & (dx > 0.0)
        gap = np.where(ahead, dx - 5.0, np.inf)  # bumper gap, 5 m vehicle length
        dv = -others[..., 2] * REL_V_SCALE  # closing speed
        s_star = min_gap + v[:, None] * headway_s + v[:, None] * dv / (2.0 * np.sqrt(U_MAX * comfort_brake))
        u_idm = U_MAX * (1.0 - (v[:, None] / v_target) ** 4 - (np.maximum(s_star, 0.0) / np.maximum(gap, 0.1)) ** 2)
        u = np.minimum(u, np.where(ahead, u_idm, np.inf).min(axis=1))
        return accel_to_action(u)

    return Policy("gap", act)


def load_model(path: str | Path) -> Policy:
    """A trained SB3 model (PPO or SAC) acting deterministically; reads `config.json` beside it."""
    path = Path(path)
    config = json.loads((path.parent / "config.json").read_text())
    from stable_baselines3 import PPO, SAC

    cls = {"ppo": PPO, "sac": SAC}[config["algo"]]
    model = cls.load(path, device="cpu")
    return Policy(config.get("name", path.parent.name), lambda obs: model.predict(obs, deterministic=True)[0], config["action"])


def make_policy(spec: str, seed: int = 0) -> Policy:
    """A baseline by name (random, constant, gap) or a trained model by path."""
    if spec == "random":
        return random_policy(seed)
    if spec == "constant":
        return constant_policy()
    if spec == "gap":
        return gap_policy()
    if Path(spec).exists():
        return load_model(spec)
    raise ValueError(f"invalid policy {spec!r} (expected one of {BASELINES} or a path to a model.zip)")
