"""Gymnasium environments over the Rust core: one env, and a vector env stepped in Rust."""

from __future__ import annotations

import textwrap
from typing import Any, Optional, Sequence, Union

import numpy as np
import gymnasium as gym
from gymnasium import spaces
from gymnasium.error import ResetNeeded
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from . import _core
from ._config import check_keywords, core_configs

_DOC = """
    ## Description

    Highway on-ramp merging (Lyu, Luo, Dolan, "Probabilistic Safety-Assured Adaptive Merging
    Control for Autonomous Vehicles"). The ego drives on the main road (centre line y = 0, +x);
    human-driven vehicles come down a straight ramp that joins at the merge point x = 0 from below
    at {ramp_angle_deg:g} degrees, and continue on the main road. Every vehicle's velocity carries
    Gaussian noise. The agent chooses the *nominal* acceleration u_bar; the built-in
    chance-constrained CBF safety filter (`filter="adaptive"`: the exact smallest feasible alpha
    over all vehicles) minimally modifies it so that Pr(dh/dt + alpha*h >= 0) >= eta for every
    other vehicle, with h = |p_e - p_m|^2 - r_safe^2. The agent learns only the planner; safety
    comes from the filter (docs/design.md).

    ## Action Space

    `Box(-1, 1, (1,), float32)` with `action="accel"`: component 0 maps linearly to
    u_bar in [U_min, U_max] = [{u_min:g}, {u_max:g}] m/s^2. With `action="accel_alpha"` the shape
    is `(2,)` and component 1 maps linearly to the nominal alpha_bar in `alpha_range` (default
    {alpha_range} 1/s), the upper level of the paper's bi-level problem (the driving style). The
    range is kept small on purpose: with a large alpha_bar the filter acts late, alpha*dt can pass
    1 (the discrete-time guarantee no longer holds), and episodes end in collisions even behind the
    adaptive filter. Even in the default range the one-step CBF (`fixed`, `paper`, `adaptive`) is
    not collision-free: squeezes between a ramp vehicle coming from behind and a slower lead
    vehicle collide whatever the policy does. `filter="backup"` looks ahead and keeps a way out
    (the README's "Headline results" give the measured rates and the command behind them,
    docs/training.md how they were measured; docs/design.md, "Look-ahead", the rule). Finite
    values outside [-1, 1] are clipped; NaN or inf raise `ValueError` and leave the env unchanged. An action is what the
    `Box` holds: an array-like of shape `(1,)` (or `(2,)`), a list or tuple cast as `Box.contains`
    casts it; a 0-d scalar, shape `(1, 1)` or another length raises `ValueError` naming the
    shape, and leaves the env unchanged.

    ## Observation Space

    `Box(-1, 1, ({n_ego} + {n_vehicle}*K,), float32)`, K = `k_nearest` (default {k_nearest}), every
    element clipped to [-1, 1]:

{obs_table}

    ## Rewards

    Per step, with U = max(|U_min|, U_max) and the applied u:
    `w_speed*(1 - |v - target_speed|/target_speed) - w_accel*(u/U)^2 - w_jerk*((u - u_prev)/U)^2
    - w_intervention*|u - u_bar|/U`, minus `collision_penalty` on collision, plus
    `success_bonus` on success. Override any of the weights by these names with `reward={{...}}`
    (an unknown name raises `ValueError`). Defaults:

{reward}

    ## Starting State

    `SafeMerge-v0` (`envs/random.toml`): ego on the main road at s in {ego_s} m, v in {ego_v} m/s;
    {n_merging} merging vehicles, the first at s in {first_s} m, bumper gaps in {gap} m, a common
    speed in {merging_v} m/s (each +-1 m/s), noise standard deviation in {noise_std} m/s per axis;
    with probability {lead_prob:g} a main-road lead vehicle {lead_gap} m ahead at {lead_v} m/s.
    Starts are resampled until recoverable: some backup maneuver of `filter="backup"` (go to v_max,
    to another vehicle's speed, or stop) keeps every vehicle at r_safe plus a noise margin over
    the look-ahead window (docs/design.md, "Look-ahead"); after `max_tries` draws ({max_tries})
    without one, the last draw is used (the check assumes every human keeps its speed, so the
    starts do not depend on the humans' model nor on what the filter assumes of them). The nominal
    alpha_bar is {alpha:g}. The paper-scenario ids start from their scenario file in
    `envs/paper/`.

    `SafeMerge-Interactive-v0` (`envs/interactive.toml`) draws the same starts, adds a main-road
    vehicle behind the ego half the time, and gives every human a driver drawn from a mixed
    population: IDM drivers from timid to aggressive, cooperative ones that yield at the merge
    (cooperation level c in [0, 1]), ones that refuse and close the gap the ego aims for; each
    may brake hard once (docs/design.md, "Drivers"). The scenarios `idm`, `idm_aggressive` and
    `braking` give SafeMerge-v0's humans one such model each (`scenario="idm"`).

    ## Episode End

    Terminated on a collision (centre distance below the vehicle length, {vehicle_length:g} m) or on
    success (the ego passes the end of the merge zone, s = {merge_end:g} m). Truncated by
    Gymnasium's `TimeLimit` after `max_episode_steps`: each id registers its scenario's `steps`
    ({steps} steps of {dt:g} s for `SafeMerge-v0`); `gymnasium.make(..., max_episode_steps=K)`
    changes it, and `scenario=` does not (the id's value stays). The vector env truncates itself
    at the same count.

    ## Arguments

    ```python
    gymnasium.make("SafeMerge-v0", scenario="random", render_mode=None,
                   {signature}
    ```

{filter_item}
    * `alpha`, `eta`, `r_safe`, `chance` ({chance_modes}): override the scenario's filter settings.
    * `others_acc_bounds`: `filter="backup"`'s envelope [lo, hi] (m/s^2, lo <= 0 <= hi) of the
      humans' accelerations; each human's own bounds (its driver model's) are clipped into it.
    * `safe_set` ("circle" or "ellipse") and `safe_radii` ([r_lon, r_lat], m): the filter's safe
      set; "ellipse" measures the gap in the ego's frame (not with `filter="backup"`). `cost`
      stays a centre distance below r_safe whatever the set.
    * `scenario`: an embedded name, a path to a TOML file, or a dict. A dict is a whole scenario
      (the schema in docs/env.md): the fields it leaves out take the built-in defaults, not those
      of the id's scenario.
    * `action`: {action_modes}.
    * `render_mode`: "rgb_array" or "human" (the vector env: "rgb_array").
    * `reward`: a dict of reward weights by the names under Rewards.
    * `k_nearest`: how many nearest other vehicles the observation holds (1 to {max_k_nearest}).
    * `alpha_range`: the range of alpha_bar that `action="accel_alpha"` maps onto (0 <= lo < hi).

    An unknown keyword or a bad value raises `ValueError` naming the keyword.

    `info` at every step (`cost` is 1.0 when a distance is below r_safe after the step, else 0.0;
    `cost_nominal` is 1.0 when the policy's own action ū, clipped to the bounds, would have
    broken the filter's condition at the step's alpha or come inside its safe set (within
    r_safe; with `safe_set="ellipse"`, inside the ellipse) under the mean one-step prediction, whatever the filter then applied: a cost before the filter;
    `collision_kind` k names the kind of a collision, `safemerge._core.COLLISION_KINDS[k]`:
    "none", "ahead" (the ego hit a vehicle ahead on its path, the ego's responsibility),
    "behind" (hit from behind), "side" (a merge or side contact)):

{info_keys}

    ## Vectorized environment

    `gymnasium.make_vec("SafeMerge-v0", num_envs=N, vectorization_mode="vector_entry_point")`
    returns a `SafeMergeVectorEnv` that steps all N envs in one call into Rust (rayon, GIL
    released), autoreset mode NEXT_STEP, `info` a dict of arrays (each key with a "_" + key mask).
    `info_keys=("cost", "collision")` returns only those keys (default: all; an unknown name
    raises `ValueError`). Env i of a batch seeded with s is the single env seeded with s + i. For
    SB3: `safemerge.sb3.make_vec_env(N)` (it takes `info_keys=` too).

    ## Version History

    * v0: Initial version. `SafeMerge-Interactive-v0` and the info key `collision_kind` were
      added later, with `filter="backup"`'s bounded prediction; SafeMerge-v0's starts and
      dynamics did not change.
"""


def _names(names) -> str:
    """'"a" or "b"', or 'one of "a", "b", "c"'."""
    quoted = [f'"{n}"' for n in names]
    return " or ".join(quoted) if len(quoted) == 2 else "one of " + ", ".join(quoted)


def _wrap(text: str, indent: str = "    ", subsequent: Optional[str] = None) -> str:
    return textwrap.fill(text, width=100, initial_indent=indent, subsequent_indent=indent if subsequent is None else subsequent, break_on_hyphens=False)


def _range(lo_hi) -> str:
    return f"[{lo_hi[0]:g}, {lo_hi[1]:g}]"


def _obs_table() -> str:
    """The observation table, from the core's layout (`_core.OBS_EGO_FIELDS`, `OBS_VEHICLE_FIELDS`)."""
    n = len(_core.OBS_EGO_FIELDS)
    rows = [(str(i), desc, scale) for i, (_, desc, scale) in enumerate(_core.OBS_EGO_FIELDS)]
    rows += [(f"{n + j} + {len(_core.OBS_VEHICLE_FIELDS)}k", desc, scale) for j, (_, desc, scale) in enumerate(_core.OBS_VEHICLE_FIELDS)]
    rows = [("Index", "Observation", "Scale")] + rows
    widths = [max(len(r[c]) for r in rows) for c in range(3)]

    def line(r):
        return "    | " + " | ".join(x.ljust(w) for x, w in zip(r, widths)) + " |"

    return "\n".join([line(rows[0]), "    |" + "|".join("-" * (w + 2) for w in widths) + "|"] + [line(r) for r in rows[1:]])


def _doc() -> str:
    """`_DOC` with every name, layout and default filled in from the core and `envs/random.toml`."""
    f, e = _core.configs_from_keywords({})
    scn = _core.load_scenario("random")
    flt, rnd = scn["filter"], scn["random"]
    keywords = {"filter": f["mode"], **{k: None for k in _core.FILTER_KEYWORDS if k != "filter"}, **e}
    keywords["reward"] = None  # the defaults are listed under Rewards
    keywords["alpha_range"] = tuple(e["alpha_range"])
    signature = textwrap.fill(
        ", ".join(f"{k}={keywords[k]!r}" for k in (*_core.FILTER_KEYWORDS, *_core.ENV_KEYWORDS)) + ")",
        width=96, initial_indent=" " * 19, subsequent_indent=" " * 19,
    ).strip()
    return _DOC.format(
        ramp_angle_deg=scn["road"]["ramp_angle_deg"], merge_end=scn["road"]["merge_end"],
        vehicle_length=scn["road"]["vehicle_length"], steps=scn["steps"], dt=flt["dt"],
        u_min=flt["u_min"], u_max=flt["u_max"], alpha=flt["alpha"],
        alpha_range=_range(e["alpha_range"]), k_nearest=e["k_nearest"], max_k_nearest=_core.MAX_K_NEAREST,
        n_ego=len(_core.OBS_EGO_FIELDS), n_vehicle=len(_core.OBS_VEHICLE_FIELDS), obs_table=_obs_table(),
        reward=_wrap(", ".join(f"{k} = {v:g}" for k, v in e["reward"].items()) + "."),
        ego_s=_range(rnd["ego_s"]), ego_v=_range(rnd["ego_v"]), first_s=_range(rnd["first_s"]), gap=_range(rnd["gap"]),
        merging_v=_range(rnd["merging_v"]), noise_std=_range(rnd["noise_std"]), lead_prob=rnd["lead_prob"],
        lead_gap=_range(rnd["lead_gap"]), lead_v=_range(rnd["lead_v"]), max_tries=rnd["max_tries"],
        n_merging=f"{rnd['n_merging'][0]} to {rnd['n_merging'][1]}",
        signature=signature,
        filter_item=_wrap(f'* `filter`: {_names(_core.FILTER_MODES)} (default "{f["mode"]}"; what each does: docs/env.md, "The filter alone").', "    ", "      "),
        chance_modes=_names(_core.CHANCE_MODES), action_modes=_names(_core.ACTION_MODES),
        info_keys=_wrap(", ".join(f"`{k}`" for k in _core.INFO_KEYS) + "."),
    )


_DOC = _doc()


def fps_of_dt(dt: float) -> int:
    """One frame per step, played at real time: 1 / dt (s), rounded (at least 1). The one
    formula of every env's `render_fps`."""
    return max(1, round(1.0 / dt))


def render_fps(core) -> int:
    """The `render_fps` of a core env (or batch): 1 / dt of its scenario's step."""
    return fps_of_dt(core.filter_config["dt"])


# The classes' metadata, read before an env exists (the registry, `make_env.metadata`): the
# default scenario's step. An instance's metadata has its own scenario's (`render_fps(core)`).
DEFAULT_RENDER_FPS = fps_of_dt(_core.load_scenario("default")["filter"]["dt"])


def _add_masks(info: dict, mask_keys: Sequence[str], was_reset: np.ndarray) -> dict:
    """Gymnasium's vector info convention: every key has a "_key" mask (`mask_keys`, in the
    order of the keys) of the envs it holds; envs autoreset at this step carry no step
    information. Gymnasium's vector wrappers update a mask in place, so each key gets its own:
    a row of one block."""
    masks = np.empty((len(mask_keys), len(was_reset)), dtype=np.bool_)
    np.logical_not(was_reset, out=masks)
    for key, mask in zip(mask_keys, masks):
        info[key] = mask
    return info


def _seed_from(rng: np.random.Generator) -> int:
    return int(rng.integers(0, 2**63 - 1))


def _vector_reset_arguments(env: VectorEnv, seed, options: Optional[dict]):
    """What a vector env's `reset(seed=..., options=...)` asks of its N envs, checked, with
    Gymnasium's own `VectorEnv.reset` seeding `env.np_random`: (mask, seeds, seed). `mask` is a
    bool array of shape (N,) or None; `seeds` a list of N per-env seeds (None: keep that env's
    stream) when `seed` was a sequence, else None and `seed` the one seed (None: keep the
    streams). Unseeded envs of the very first reset (`env._core_seeded` false) get fresh entropy."""
    mask = None if options is None else options.get("reset_mask")
    if mask is not None:
        mask = np.asarray(mask)
        if mask.dtype != np.bool_ or mask.shape != (env.num_envs,):
            raise ValueError(
                f"invalid value for `reset_mask`: dtype {mask.dtype}, shape {mask.shape} "
                f"(expected a bool array of shape ({env.num_envs},))"
            )
    seed_list = isinstance(seed, (list, tuple, np.ndarray))
    if seed_list and len(seed) != env.num_envs:
        raise ValueError(f"invalid value for `seed`: {len(seed)} seeds for {env.num_envs} envs")
    VectorEnv.reset(env, seed=None if seed_list else seed)
    if seed_list:
        seeds = list(seed)
        if not env._core_seeded:
            seeds = [_seed_from(env.np_random) if s is None else s for s in seeds]
        return mask, seeds, None
    if seed is None and not env._core_seeded:
        seed = _seed_from(env.np_random)
    return mask, None, seed


class SafeMergeEnv(gym.Env):
    __doc__ = "Ramp merging behind a probabilistic CBF safety filter." + _DOC

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": DEFAULT_RENDER_FPS}

    def __init__(self, scenario: Union[str, dict, Any] = "random", render_mode: Optional[str] = None, **keywords: Any):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"invalid value for `render_mode`: {render_mode!r} (expected one of {self.metadata['render_modes']} or None)")
        check_keywords(keywords, ("scenario", "render_mode"))
        f, e = core_configs(**keywords)
        # Truncation is Gymnasium's TimeLimit wrapper alone, as for CartPole.
        self._core = _core.MergeEnv(scenario, f, {**e, "time_limit": False}, 0)
        self.render_mode = render_mode
        self.metadata = {**type(self).metadata, "render_fps": render_fps(self._core)}
        self.action_space = spaces.Box(-1.0, 1.0, (self._core.action_dim,), np.float32)
        self.observation_space = spaces.Box(-1.0, 1.0, (self._core.obs_dim,), np.float32)
        self._needs_reset = True
        self._core_seeded = False
        self._window = None

    @property
    def filter_config(self) -> dict:
        """The filter settings in force, as a dict."""
        return self._core.filter_config

    def __getstate__(self) -> dict:
        # Copies and pickles hold the whole state (the core's, RNG stream included, and
        # np_random); a display window is not state: a copy opens its own when it renders.
        return {**self.__dict__, "_window": None}

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        super().reset(seed=seed)
        if seed is None and not self._core_seeded:
            seed = _seed_from(self.np_random)
        obs = self._core.reset(seed)
        self._core_seeded = True
        self._needs_reset = False
        if self.render_mode == "human":
            self.render()
        return obs, {}

    def step(self, action):
        if self._needs_reset:
            raise ResetNeeded("Cannot call env.step() before calling env.reset()")
        obs, reward, terminated, truncated, info = self._core.step(action)
        if self.render_mode == "human":
            self.render()
        return obs, reward, terminated, truncated, info

    def state(self) -> dict:
        """The simulator's state: positions, velocities, distances, the last filter decision."""
        return self._core.state()

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' or 'human'")
            return None
        frame = self._core.render()
        if self.render_mode == "rgb_array":
            return frame
        from ._window import show

        self._window = show(self._window, frame, self.metadata["render_fps"])
        return None

    def close(self):
        if self._window is not None:
            from ._window import close

            close(self._window)
            self._window = None


class SafeMergeVectorEnv(VectorEnv):
    __doc__ = "N SafeMerge envs stepped together in Rust." + _DOC

    metadata = {"render_modes": ["rgb_array"], "render_fps": DEFAULT_RENDER_FPS, "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        num_envs: int = 1,
        scenario: Union[str, dict, Any] = "random",
        render_mode: Optional[str] = None,
        max_episode_steps: Optional[int] = None,
        info_keys: Optional[Sequence[str]] = None,
        **keywords: Any,
    ):
        if not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"invalid value for `num_envs`: {num_envs!r} (expected an int >= 1)")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"invalid value for `render_mode`: {render_mode!r} (expected 'rgb_array' or None)")
        check_keywords(keywords, ("num_envs", "scenario", "render_mode", "max_episode_steps", "info_keys"))
        if max_episode_steps is not None:
            scenario = _with_steps(scenario, max_episode_steps)
        self._core = _core.BatchEnv(int(num_envs), scenario, *core_configs(**keywords), 0, "next_step", info_keys)
        self.info_keys = self._core.info_keys
        self._mask_keys = tuple("_" + key for key in self.info_keys)
        self.metadata = {**type(self).metadata, "render_fps": render_fps(self._core)}
        self.num_envs = int(num_envs)
        self.render_mode = render_mode
        self.single_action_space = spaces.Box(-1.0, 1.0, (self._core.action_dim,), np.float32)
        self.single_observation_space = spaces.Box(-1.0, 1.0, (self._core.obs_dim,), np.float32)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self._needs_reset = True
        self._core_seeded = False

    def reset(self, *, seed: Optional[Union[int, Sequence[Optional[int]]]] = None, options: Optional[dict] = None):
        mask, seeds, seed = _vector_reset_arguments(self, seed, options)
        mask = None if mask is None else mask.tolist()
        obs = self._core.reset(seed, mask) if seeds is None else self._core.reset_seeds(seeds, mask)
        self._core_seeded = True
        self._needs_reset = False
        return obs, {}

    def step(self, actions):
        if self._needs_reset:
            raise ResetNeeded("Cannot call env.step() before calling env.reset()")
        obs, reward, terminated, truncated, _final, was_reset, info = self._core.step(actions)
        return obs, reward, terminated, truncated, _add_masks(info, self._mask_keys, was_reset)

    def render(self):
        """A tuple of every sub-env's RGB frame (render_mode="rgb_array"), as SyncVectorEnv does."""
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array'")
            return None
        return tuple(self._core.render_env(i) for i in range(self.num_envs))


def _with_steps(scenario, steps: int):
    if isinstance(scenario, dict):
        return {**scenario, "steps": int(steps)}
    full = _core.load_scenario(scenario)
    full["steps"] = int(steps)
    return full
