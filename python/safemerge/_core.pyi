"""Type stubs of the Rust extension module safemerge._core."""

import os
from typing import Any, Callable, Optional, Sequence, Union

import numpy as np
import numpy.typing as npt

ArrayLike = npt.ArrayLike
Scenario = Union[str, "os.PathLike[str]", dict]

__version__: str

# Names and layouts defined once in the Rust core.
FILTER_MODES: tuple[str, ...]
#: `collision_kind` k of a step record or an info dict is COLLISION_KINDS[k]: "none", "ahead"
#: (the ego hit a vehicle ahead on its path), "behind" (hit from behind), "side" (merge or side).
COLLISION_KINDS: tuple[str, ...]
"""The filter modes, core order: ("none", "fixed", "paper", "adaptive", "backup")."""
CHANCE_MODES: tuple[str, ...]
"""The chance-constraint forms: ("exact", "paper")."""
INFEASIBLE_MODES: tuple[str, ...]
"""What the filter applies when its constraint set is empty (`SafetyFilter(infeasible=...)`,
the scenario's `filter.infeasible`): ("least_violation", "nominal"); "nominal" is ū clipped to the
bounds, a traditional CBF-QP that fails and hands ū through."""
SAFE_SETS: tuple[str, ...]
"""The filter's safe-set shapes (`SafetyFilter(safe_set=...)`, the scenario's `filter.safe_set`):
("circle", "ellipse"); "ellipse" is h = ΔxᵀQΔx − 1 in the ego's frame with semi-axes
`safe_radii` = (r_lon, r_lat), refused with mode "backup"."""
ACTION_MODES: tuple[str, ...]
"""The env's action layouts: ("accel", "accel_alpha")."""
AUTORESET_MODES: tuple[str, ...]
"""`BatchEnv`'s autoreset modes: ("next_step", "same_step")."""
INFO_KEYS: tuple[str, ...]
"""The keys of an env's `info` dict, in order (the vector env's info adds a "_" + key mask each)."""
FILTER_KEYWORDS: tuple[str, ...]
"""The `gymnasium.make` keywords that set the filter: ("filter", "alpha", "eta", "r_safe", "chance",
"others_acc_bounds", "safe_set", "safe_radii")."""
ENV_KEYWORDS: tuple[str, ...]
"""The `gymnasium.make` keywords that set the env: ("action", "alpha_range", "k_nearest", "reward")."""
OBS_EGO_FIELDS: tuple[tuple[str, str, str], ...]
"""The ego's observation elements, indices 0..3: (name, description, scale)."""
OBS_VEHICLE_FIELDS: tuple[tuple[str, str, str], ...]
"""The elements of the k-th nearest other vehicle, indices 4 + 5k + 0..4: (name, description, scale)."""
POS_SCALE: float
"""Observation scale of positions (m)."""
VEL_SCALE: float
"""Observation scale of velocities (m/s)."""
LAT_SCALE: float
"""Observation scale of the ego's lateral offset (m)."""
MAX_K_NEAREST: int
"""The largest `k_nearest`."""

class FilterResult:
    """One filter call's result. Fields a filter rule adds to its decision are attributes too:
    `backup` (mode "backup": the committed backup maneuver, 0 none, 1 stop, 2 fastest, 3 + m
    follow vehicle m), `backup_accepted` (the adaptive action was applied unchanged) and
    `backup_min_distance` (the smallest predicted distance along the applied plan; +inf in
    other modes); and `cost_nominal` (1.0 when ū itself, clipped to the bounds, would break
    the filter's condition at `alpha` or come within r_safe under the mean one-step
    prediction, else 0.0)."""

    u: Union[float, npt.NDArray[np.float64]]
    alpha: float
    alpha_min: float
    feasible: bool
    active: bool
    alpha_dt_exceeds: bool
    lo: float
    hi: float
    a: npt.NDArray[np.float64]
    b: npt.NDArray[np.float64]
    h: npt.NDArray[np.float64]
    alpha_feasible: npt.NDArray[np.float64]
    alpha_active: npt.NDArray[np.float64]

class SafetyFilter:
    """The chance-constrained CBF safety filter. Copies (`copy.deepcopy`, `pickle`) keep the
    rule's state (mode "paper": the α predicted for the next step; "backup": the committed
    maneuver)."""

    mode: str
    chance: str
    infeasible: str
    safe_set: str
    config: dict[str, Any]
    """The configuration as a dict (a property, like `MergeEnv.filter_config`)."""
    def __init__(
        self,
        r_safe: float = 8.0,
        eta: float = 0.99,
        dt: float = 0.1,
        u_min: float = -5.0,
        u_max: float = 3.0,
        alpha: float = 1.0,
        mode: str = "adaptive",
        chance: str = "exact",
        v_min: float = 0.0,
        v_max: float = 40.0,
        infeasible: str = "least_violation",
        backup_horizon: float = 12.0,
        backup_margin: float = 0.5,
        others_acc_bounds: ArrayLike = (-8.0, 0.0),
        response_time: float = 1.0,
        response_brake: float = 4.0,
        safe_set: str = "circle",
        safe_radii: ArrayLike = (8.0, 2.5),
    ) -> None: ...
    def filter(
        self,
        ego_pos: ArrayLike,
        ego_vel: ArrayLike,
        ego_dir: ArrayLike,
        others_pos: ArrayLike,
        others_vel: ArrayLike,
        u_nominal: float,
        ego_noise_mean: Optional[ArrayLike] = None,
        ego_noise_cov: Optional[ArrayLike] = None,
        others_noise_mean: Optional[ArrayLike] = None,
        others_noise_cov: Optional[ArrayLike] = None,
        others_acc: Optional[ArrayLike] = None,
        alpha_nominal: Optional[float] = None,
        others_acc_bounds: Optional[ArrayLike] = None,
        others_id: Optional[Sequence[int]] = None,
    ) -> FilterResult: ...
    def filter_planar(
        self,
        ego_pos: ArrayLike,
        ego_vel: ArrayLike,
        others_pos: ArrayLike,
        others_vel: ArrayLike,
        u_nominal: ArrayLike,
        ego_noise_mean: Optional[ArrayLike] = None,
        ego_noise_cov: Optional[ArrayLike] = None,
        others_noise_mean: Optional[ArrayLike] = None,
        others_noise_cov: Optional[ArrayLike] = None,
        others_acc: Optional[ArrayLike] = None,
        alpha_nominal: Optional[float] = None,
    ) -> FilterResult: ...
    def reset(self) -> None: ...

class Simulator:
    """The ramp-merging simulator. `seed`: an int seeds the RNG stream (the same run every
    time); None draws a fresh seed from the OS's entropy (Gymnasium's convention). Copies
    (`copy.deepcopy`, `pickle`) hold the whole state, the RNG stream included, and continue bit
    for bit as the original."""

    dt: float
    steps_done: int
    n_others: int
    def __init__(self, scenario: Optional[Scenario] = None, filter: Optional[SafetyFilter] = None, seed: Optional[int] = None) -> None: ...
    def reset(self, seed: Optional[int] = None) -> dict[str, Any]: ...
    def step(self, u_nominal: float, alpha_nominal: Optional[float] = None) -> dict[str, Any]:
        """One step; the record: time, u_nominal, u, alpha, alpha_min, active, feasible,
        alpha_dt_exceeds, min_distance, collision, violation, ego_s, ego_v, and the state it left:
        distances (M,), positions and velocities (1 + M, 2), the ego first."""
        ...
    def rollout(
        self,
        policy: Union[None, float, Callable[[dict[str, Any]], float]] = None,
        steps: Optional[int] = None,
        alpha_nominal: Optional[float] = None,
        stop_at_end: bool = False,
        stop_at_collision: bool = False,
    ) -> dict[str, npt.NDArray[Any]]:
        """T ≤ `steps` steps (default: the scenario's) as a dict of arrays. The states have T + 1
        rows, row 0 the start and row k the state after step k: time, min_distance, collision,
        violation, ego_s, ego_v (T + 1,); positions and velocities (T + 1, 1 + M, 2); others_s,
        others_v, distances and h (T + 1, M). The decisions have T rows, row k the decision taken
        in state k that led to state k + 1: u_nominal, u, alpha, alpha_min, active, feasible,
        alpha_dt_exceeds, backup, backup_accepted, backup_min_distance, cost_nominal (T,). No placeholder
        rows: no column holds NaN for want of a decision."""
        ...
    def distances(self) -> npt.NDArray[np.float64]: ...
    def scenario_toml(self) -> str: ...

class MergeEnv:
    """One merging env (the core of `SafeMerge-v0`). `seed`: an int seeds the RNG stream (the
    same run every time); None draws a fresh seed from the OS's entropy (Gymnasium's
    convention). Copies (`copy.deepcopy`, `pickle`) hold the whole state, the RNG stream
    included, and continue bit for bit as the original."""

    obs_dim: int
    action_dim: int
    max_episode_steps: int
    dt: float
    alpha_range: tuple[float, float]
    filter_config: dict[str, Any]
    """The filter settings in force, as a dict (a property, like `SafetyFilter.config`)."""
    def __init__(self, scenario: Scenario, filter: Optional[dict] = None, env: Optional[dict] = None, seed: Optional[int] = None) -> None: ...
    def reset(self, seed: Optional[int] = None) -> npt.NDArray[np.float32]: ...
    def step(self, action: ArrayLike) -> tuple[npt.NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        """`action`: an array-like of shape (action_dim,), as Gymnasium's `Box` holds it (a list
        is cast; a 0-d scalar, shape (1, 1) or another length raises ValueError naming the
        shape). A refused action leaves the env as it was."""
        ...
    def render(self) -> npt.NDArray[np.uint8]: ...
    def state(self) -> dict[str, Any]: ...

class BatchEnv:
    """N envs stepped in one call; env i of a batch seeded s is `MergeEnv(..., seed=s + i)`, and
    `seed=None` draws s from the OS's entropy (Gymnasium's convention)."""

    num_envs: int
    obs_dim: int
    action_dim: int
    max_episode_steps: int
    filter_config: dict[str, Any]
    """The filter settings in force (the same for every env), as a dict."""
    info_keys: tuple[str, ...]
    """The info keys `step` returns, in order."""
    def __init__(
        self,
        num_envs: int,
        scenario: Scenario,
        filter: Optional[dict] = None,
        env: Optional[dict] = None,
        seed: Optional[int] = None,
        autoreset: str = "next_step",
        info_keys: Optional[Sequence[str]] = None,
    ) -> None: ...
    def reset(self, seed: Optional[int] = None, mask: Optional[Sequence[bool]] = None) -> npt.NDArray[np.float32]: ...
    def reset_seeds(
        self, seeds: Sequence[Optional[int]], mask: Optional[Sequence[bool]] = None
    ) -> npt.NDArray[np.float32]: ...
    def render_env(self, index: int) -> npt.NDArray[np.uint8]: ...
    def state_env(self, index: int) -> dict[str, Any]: ...
    def step(
        self, actions: ArrayLike
    ) -> tuple[
        npt.NDArray[np.float32],
        npt.NDArray[np.float64],
        npt.NDArray[np.bool_],
        npt.NDArray[np.bool_],
        Optional[npt.NDArray[np.float32]],
        npt.NDArray[np.bool_],
        dict[str, npt.NDArray[Any]],
    ]: ...

def scenario_names() -> list[str]: ...
def configs_from_keywords(keywords: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """The `gymnasium.make` keywords (FILTER_KEYWORDS + ENV_KEYWORDS; None keeps a default) as the
    (filter, env) dicts that MergeEnv and BatchEnv take. `filter` absent: "adaptive". Errors name
    the keyword (ValueError); an unknown keyword raises too."""
    ...
def load_scenario(scenario: Scenario) -> dict[str, Any]: ...

# Experiments (docs/experiments.md)
def validity_study(
    scenario: Scenario,
    trials: int,
    seed: int = 0,
    alpha_range: tuple[float, float] = (0.1, 1.0),
    u_nominal_range: Optional[tuple[float, float]] = None,
    chunk: int = 500,
    progress: Optional[Callable[[int], Any]] = None,
    first: int = 0,
) -> dict[str, Any]:
    """{"summary": dict, "columns": dict of (trials,) arrays}; the filter is the scenario's
    (`filter.infeasible = "nominal"` for a CBF-QP that fails and hands ū through). `first` runs
    trials first..first + trials of the same study."""
    ...
def validity_trial_trace(
    scenario: Scenario,
    index: int,
    seed: int = 0,
    alpha_range: tuple[float, float] = (0.1, 1.0),
    u_nominal_range: Optional[tuple[float, float]] = None,
) -> dict[str, Any]:
    """{"stats": dict, "trace": a recorded run as `trace` returns it}."""
    ...
def trace(
    scenario: Scenario,
    u_nominal: Optional[float] = None,
    alpha_nominal: Optional[float] = None,
    steps: Optional[int] = None,
    stop_at_end: bool = False,
    seed: int = 0,
    stop_at_collision: bool = True,
) -> dict[str, npt.NDArray[Any]]:
    """`Simulator(scenario, seed=seed).rollout(u_nominal, steps, alpha_nominal, stop_at_end,
    stop_at_collision)`, the same dict: the states have T + 1 rows (row 0 the start), the
    decisions T rows (row k the decision taken in state k, which led to state k + 1); no
    column holds a placeholder."""
    ...

# The dm_env_rpc server (rust/server; docs/server.md)
def serve(
    host: str = "127.0.0.1",
    port: int = 50051,
    *,
    max_worlds: Optional[int] = None,
    max_num_envs: Optional[int] = None,
    max_message_bytes: Optional[int] = None,
) -> None:
    """Serves dm_env_rpc v1 on host:port (0: a free port; the address is printed first) until
    Ctrl-C (KeyboardInterrupt) or a signal whose Python handler raises. GIL released."""
    ...
def client_step_seconds(addr: str, num_envs: int = 1, warmup: int = 100, steps: int = 1000) -> float:
    """Seconds per step round trip of the Rust client on a new world of num_envs envs at addr
    (host:port), every observation requested (the benchmark's Rust row)."""
    ...
