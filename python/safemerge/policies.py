"""Batched policies, obs (N, obs_dim) -> actions (N, act_dim): the baselines that the evaluation
(training/evaluate.py) and `safemerge experiment lookahead` drive, and the `Policy` that a trained
model becomes (training/policies.py loads models).

Each policy carries the env action mode it was built for (`accel` or `accel_alpha`), so the
evaluation builds the matching env. Baselines act in `accel` mode: one component in [-1, 1]
mapped linearly to the nominal acceleration u_bar in [U_min, U_max]. They read the bounds and the
geometry of the scenario they drive (`Scales`) and the observation layout of the core
(`safemerge._core.OBS_EGO_FIELDS`, `OBS_VEHICLE_FIELDS` and their scales).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Optional, Union

import numpy as np

from . import _core
from ._config import core_configs
from ._core import MergeEnv, load_scenario

BASELINES = ("random", "constant", "gap")
#: Baselines beyond the evaluation matrix's: `full` (full throttle, u_bar = U_max) probes the filter.
EXTRA_BASELINES = ("full",)
# Observation indices by field name: the ego's, and within each other vehicle's slot.
EGO = {name: i for i, (name, _, _) in enumerate(_core.OBS_EGO_FIELDS)}
VEHICLE = {name: i for i, (name, _, _) in enumerate(_core.OBS_VEHICLE_FIELDS)}


@dataclass(frozen=True)
class Scales:
    """What a baseline knows of the env it drives: the filter's acceleration bounds and speed
    limit (the observation's speed scale), R_safe, and the road's ramp angle and vehicle length."""

    u_min: float
    u_max: float
    v_max: float
    r_safe: float
    ramp_angle: float  # rad
    vehicle_length: float

    @classmethod
    def of(cls, scenario: Union[str, dict] = "random") -> "Scales":
        """The scales of `scenario` (an embedded name, a TOML path or a dict), from the filter
        configuration an env of it runs with."""
        f = MergeEnv(scenario, *core_configs(), 0).filter_config
        road = load_scenario(scenario)["road"]
        return cls(f["u_min"], f["u_max"], f["v_max"], f["r_safe"], np.deg2rad(road["ramp_angle_deg"]), road["vehicle_length"])

    @property
    def speed_scale(self) -> float:
        """The observed ego speed times this is the speed (m/s): the core divides by v_max, at least 1."""
        return max(self.v_max, 1.0)

    def to_action(self, u: np.ndarray) -> np.ndarray:
        """Acceleration [m/s^2] -> the action in [-1, 1] (shape (N, 1))."""
        a = (np.asarray(u, dtype=np.float64) - self.u_min) / (self.u_max - self.u_min) * 2.0 - 1.0
        return np.clip(a, -1.0, 1.0).reshape(-1, 1).astype(np.float32)


@dataclass
class Policy:
    """A named batched policy, the env action mode it expects, and the other env keywords it was
    trained with (a model's `alpha`, say), which the evaluation applies under every filter mode."""

    name: str
    act: Callable[[np.ndarray], np.ndarray]
    action: str = "accel"
    env_kwargs: dict = field(default_factory=dict)

    def env_configs(self, filter_mode: str) -> tuple[dict, dict]:
        """The (filter, env) dicts of the core for this policy under `filter_mode`."""
        return core_configs(filter=filter_mode, action=self.action, **self.env_kwargs)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return self.act(np.asarray(obs, dtype=np.float32))


def random_policy(seed: int = 0, window: Optional[tuple[int, int, int]] = None) -> Policy:
    """Uniform actions in [-1, 1], reproducible from `seed`. With `window` = (n, first, count),
    the rows first..first + count of the actions for n envs: a range of a batch split apart
    (`training/evaluate.py --ray`) acts as it does inside the whole batch."""
    rng = np.random.default_rng(seed)
    if window is None:
        return Policy("random", lambda obs: rng.uniform(-1.0, 1.0, (len(obs), 1)).astype(np.float32))
    n, first, count = window
    return Policy("random", lambda obs: rng.uniform(-1.0, 1.0, (n, 1)).astype(np.float32)[first : first + count])


def constant_policy(scales: Scales) -> Policy:
    """Keep the current speed: u_bar = 0."""
    return Policy("constant", lambda obs: scales.to_action(np.zeros(len(obs))))


def full_throttle_policy(scales: Scales) -> Policy:
    """Full throttle: u_bar = U_max, whatever happens (the filter must do all the braking)."""
    return Policy("full", lambda obs: scales.to_action(np.full(len(obs), scales.u_max)))


def _arrival_accel(d: np.ndarray, v: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The constant acceleration that covers distance d >= 0 in time t from speed v > 0:
    2 (d - v t) / t^2, or -v^2 / (2 d) (stop at d, then wait) when the ego cannot take that long
    without stopping (t > 2 d / v)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        a = np.where(t * v > 2.0 * d, -(v**2) / (2.0 * d), 2.0 * (d - v * t) / t**2)
    return np.where(t <= 0.0, np.inf, a)


def _arrival_time(d: np.ndarray, v: np.ndarray, a: float) -> np.ndarray:
    """When distance d >= 0 is covered from speed v > 0 at constant acceleration a (inf if it stops first)."""
    if a == 0.0:
        return d / v
    disc = v**2 + 2.0 * a * d
    return np.where(disc < 0.0, np.inf, (np.sqrt(np.maximum(disc, 0.0)) - v) / a)


def gap_policy(
    scales: Scales,
    v_target: float = 25.0,
    k_speed: float = 0.5,
    margin_s: float = 1.0,
    r_zone: Optional[float] = None,
    headway_s: float = 1.5,
    min_gap: float = 10.0,
    comfort_brake: float = 2.0,
) -> Policy:
    """Rule-based gap seeking from the observation alone.

    1. Cruise: u = k_speed (v_target - v).
    2. Merge slot: the ramp is the line y = x tan(theta) (x < 0, theta the ramp angle); it comes
       within `r_zone` (default R_safe) of the main road at x_c = -r_zone / tan(theta), the entry
       of the merge zone. Every vehicle still on
       the ramp before x_c gives its arrival time t_k at x_c and, from its relative position, the
       ego's distance d to x_c (the ego's own position is clipped in the observation until
       x = -30 m). The free slots are the time intervals before the first arrival, between two
       arrivals and after the last one, each shrunk by `margin_s` at a vehicle. Arriving inside
       [t_lo, t_hi] from speed v means a constant acceleration in [a(t_hi), a(t_lo)],
       a(t) = 2 (d - v t) / t^2. The ego takes the slot it can reach (arrival times between full
       acceleration and full braking) or, if none, the one it misses by the least time; among
       reachable ones the one whose range is closest to the cruise u. It clips u into that range
       (accelerate to go ahead, brake to merge behind).
    3. Every other vehicle behind the ego pushes: u >= dv^2 / (2 gap) for one closing at dv.
    4. Every other vehicle ahead caps u by the IDM law with desired gap min_gap + v headway_s + the
       closing-speed term with `comfort_brake`.
    """
    u_min, u_max = scales.u_min, scales.u_max
    tan, cos = np.tan(scales.ramp_angle), np.cos(scales.ramp_angle)
    x_zone = -(scales.r_safe if r_zone is None else r_zone) / tan
    pos, vel = _core.POS_SCALE, _core.VEL_SCALE
    n_ego, n_vehicle = len(EGO), len(VEHICLE)

    def act(obs: np.ndarray) -> np.ndarray:
        n = len(obs)
        v = np.maximum(obs[:, EGO["v"]] * scales.speed_scale, 0.1)[:, None]
        others = obs[:, n_ego:].reshape(n, -1, n_vehicle)
        dx, dy = others[..., VEHICLE["dx"]] * pos, others[..., VEHICLE["dy"]] * pos
        dvx, dvy = others[..., VEHICLE["dvx"]] * vel, others[..., VEHICLE["dvy"]] * vel
        present = others[..., VEHICLE["present"]] > 0.5
        y = obs[:, EGO["d"], None] * _core.LAT_SCALE + dy
        on_ramp = present & (y < -0.5)
        x = y / tan  # on the ramp line
        d_ego = x_zone - obs[:, EGO["s"], None] * pos
        merging = on_ramp & (x < x_zone) & (d_ego > 0.0)
        t_ramp = np.where(merging, (x_zone - x) / cos / np.maximum(np.hypot(v + dvx, dvy), 0.1), np.inf)

        u_cruise = np.clip(k_speed * (v_target - v), u_min, u_max)
        t_sorted = np.sort(t_ramp, axis=1)
        t_lo = np.concatenate([np.zeros((n, 1)), t_sorted + margin_s], axis=1)
        t_hi = np.concatenate([t_sorted - margin_s, np.full((n, 1), np.inf)], axis=1)
        valid = (t_lo < t_hi) & np.concatenate([np.ones((n, 1), bool), np.isfinite(t_sorted)], axis=1)
        d = np.maximum(d_ego, 0.0)
        u_slot = np.clip(u_cruise, _arrival_accel(d, v, t_hi), _arrival_accel(d, v, t_lo))
        with np.errstate(invalid="ignore"):  # inf - inf in invalid slots
            miss = np.maximum(np.maximum(_arrival_time(d, v, u_max) - t_hi, t_lo - _arrival_time(d, v, u_min)), 0.0)
        cost = np.where(valid, 1e3 * miss + np.abs(u_slot - u_cruise), np.inf)
        best = np.argmin(cost, axis=1)
        u = np.where(merging.any(axis=1), u_slot[np.arange(n), best], u_cruise[:, 0])

        near = present & ~merging
        gap = np.hypot(dx, dy) - scales.vehicle_length  # bumper gap
        behind = near & (dx < 0.0) & (dvx > 0.0)
        u = np.maximum(u, np.where(behind, dvx**2 / (2.0 * np.maximum(gap, 0.1)), -np.inf).max(axis=1))
        ahead = near & (dx > 0.0)
        s_star = min_gap + v * headway_s - v * dvx / (2.0 * np.sqrt(u_max * comfort_brake))
        u_idm = u_max * (1.0 - (v / v_target) ** 4 - (np.maximum(s_star, 0.0) / np.maximum(gap, 0.1)) ** 2)
        u = np.minimum(u, np.where(ahead, u_idm, np.inf).min(axis=1))
        return scales.to_action(u)

    return Policy("gap", act)


#: Rows of every forward pass of a trained network (the batch is padded to a multiple of it).
NET_ROWS = 256


def fixed_batches(act: Callable[[np.ndarray], np.ndarray], rows: int = NET_ROWS) -> Callable[[np.ndarray], np.ndarray]:
    """`act` run on blocks of exactly `rows` observations (the last one zero-padded): a network's
    matrix products pick their kernels by batch size, which moves the last bits of the actions
    (measured: 7 of 12 rows differ between one batch of 12 and 12 batches of 1). With one block
    shape, row i's action does not depend on the batch around it, so an evaluation split into
    ranges (`training/evaluate.py --ray`) acts as the whole batch does."""

    def blocked(obs: np.ndarray) -> np.ndarray:
        n = len(obs)
        padded = np.concatenate([obs, np.zeros((-n % rows, *obs.shape[1:]), obs.dtype)])
        return np.concatenate([act(padded[i : i + rows]) for i in range(0, len(padded), rows)])[:n]

    return blocked


def baseline(spec: str, seed: int = 0, scenario: Union[str, dict] = "random", window: Optional[tuple[int, int, int]] = None) -> Policy:
    """A baseline by name (`BASELINES`, `EXTRA_BASELINES`) for `scenario`. `window`: see
    `random_policy` (the other baselines act on each row alone)."""
    if spec == "random":
        return random_policy(seed, window)
    if spec == "constant":
        return constant_policy(Scales.of(scenario))
    if spec == "gap":
        return gap_policy(Scales.of(scenario))
    if spec == "full":
        return full_throttle_policy(Scales.of(scenario))
    raise ValueError(f"invalid policy {spec!r} (expected one of {BASELINES + EXTRA_BASELINES})")
