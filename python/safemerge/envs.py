"""Gymnasium environments over the Rust core: one env, and a vector env stepped in Rust."""

from __future__ import annotations

from typing import Any, Optional, Sequence, Union

import numpy as np
import gymnasium as gym
from gymnasium import spaces
from gymnasium.error import ResetNeeded
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from . import _core
from ._config import env_config, filter_overrides

_DOC = """
    ## Description

    Highway on-ramp merging (Lyu, Luo, Dolan, "Probabilistic Safety-Assured Adaptive Merging
    Control for Autonomous Vehicles"). The ego drives on the main road (centre line y = 0, +x);
    human-driven vehicles come down a straight ramp that joins at the merge point x = 0 from below
    at 15 degrees, and continue on the main road. Every vehicle's velocity carries Gaussian noise.
    The agent chooses the *nominal* acceleration u_bar; the built-in chance-constrained CBF safety
    filter (`filter="adaptive"`: the exact smallest feasible alpha over all vehicles) minimally
    modifies it so that Pr(dh/dt + alpha*h >= 0) >= eta for every other vehicle, with
    h = |p_e - p_m|^2 - r_safe^2. The agent learns only the planner; safety comes from the filter.

    ## Action Space

    `Box(-1, 1, (1,), float32)` with `action="accel"`: component 0 maps linearly to
    u_bar in [U_min, U_max] = [-5, 3] m/s^2. With `action="accel_alpha"` the shape is `(2,)` and
    component 1 maps linearly to the nominal alpha_bar in `alpha_range` (default [0, 1] 1/s), the
    upper level of the paper's bi-level problem (the driving style). The range is kept small on
    purpose: with a large alpha_bar the filter acts late, alpha*dt can pass 1 (the discrete-time
    guarantee no longer holds), and episodes end in collisions even behind the adaptive filter.
    Even in [0, 1] the filter is not collision-free on every start: rare squeezes between a ramp
    vehicle coming from behind and a slower lead vehicle collide whatever the policy does (the
    README's "Training and evaluation" section gives the measured rates and the command behind
    them; docs/design.md explains the mechanism). Finite values outside [-1, 1] are clipped; NaN
    or inf raise `ValueError` and leave the env unchanged.

    ## Observation Space

    `Box(-1, 1, (4 + 5*K,), float32)`, K = `k_nearest` (default 4), every element clipped to [-1, 1]:

    | Index       | Observation                                               | Scale          |
    |-------------|-----------------------------------------------------------|----------------|
    | 0           | ego speed                                                 | / v_max (40)   |
    | 1           | ego path coordinate s (0 at the merge point; the merge zone ends at 120 m) | / 150 m |
    | 2           | previous applied acceleration u                           | / max(|U_min|, U_max) |
    | 3           | ego lateral offset d                                      | / 4 m          |
    | 4 + 5k      | x of the k-th nearest other vehicle relative to the ego   | / 150 m        |
    | 5 + 5k      | y of it relative to the ego                               | / 150 m        |
    | 6 + 5k      | its x velocity relative to the ego                        | / 30 m/s       |
    | 7 + 5k      | its y velocity relative to the ego                        | / 30 m/s       |
    | 8 + 5k      | presence flag (1 if the slot holds a vehicle, else 0; the slot is then all 0) | |

    ## Rewards

    Per step, with U = max(|U_min|, U_max) and the applied u:
    `w_speed*(1 - |v - target_speed|/target_speed) - w_accel*(u/U)^2 - w_jerk*((u - u_prev)/U)^2
    - w_intervention*|u - u_bar|/U`, minus `collision_penalty` on collision, plus
    `success_bonus` on success. Defaults: target_speed = 25 m/s, w_speed = 0.1, w_accel = 0.02,
    w_jerk = 0.02, w_intervention = 0.05, collision_penalty = 10, success_bonus = 5; override any of
    them by these names with `reward={...}` (an unknown name raises `ValueError`).

    ## Starting State

    `SafeMerge-v0`: ego on the main road at s in [-90, -50] m, v in [16, 24] m/s; 1 to 3 merging
    vehicles, the first at s in [-80, -40] m, bumper gaps in [12, 35] m, a common speed in [16, 24]
    m/s (each +-1 m/s), noise standard deviation in [0.05, 0.3] m/s per axis; with probability 0.3
    a main-road lead vehicle 30 to 60 m ahead at 18 to 25 m/s (see `envs/random.toml`). Starts are
    resampled until recoverable: every distance above r_safe + one vehicle length, a finite
    smallest feasible alpha, and along the path every vehicle escapable at U_max (if behind) or
    yieldable at U_min (if ahead) with r_safe to spare; after `max_tries` draws (100) without one,
    the last draw is used. The nominal alpha_bar is 0.5. The
    paper-scenario ids start from their scenario file in `envs/paper/`.

    ## Episode End

    Terminated on a collision (centre distance below the vehicle length, 5 m) or on success (the ego
    passes the end of the merge zone, s = 120 m). Truncated by Gymnasium's `TimeLimit` after
    `max_episode_steps`: each id registers its scenario's `steps` (300 steps of 0.1 s for
    `SafeMerge-v0`); `gymnasium.make(..., max_episode_steps=K)` changes it, and `scenario=` does
    not (the id's value stays). The vector env truncates itself at the same count.

    ## Arguments

    ```python
    gymnasium.make("SafeMerge-v0", filter="adaptive", alpha=None, eta=None, r_safe=None,
                   chance=None, scenario="random", action="accel", render_mode=None,
                   reward=None, k_nearest=4, alpha_range=(0.0, 1.0))
    ```

    * `filter`: "adaptive" (default), "paper" (Algorithm 1 as printed), "fixed" (alpha = alpha_bar),
      "none" (u_bar clipped to the bounds, no safety).
    * `alpha`, `eta`, `r_safe`, `chance` ("exact" or "paper"): override the scenario's filter settings.
    * `scenario`: an embedded name, a path to a TOML file, or a dict. A dict is a whole scenario
      (the schema in the README): the fields it leaves out take the built-in defaults, not those
      of the id's scenario.
    * `action`: "accel" or "accel_alpha".
    * `render_mode`: "rgb_array" or "human" (the vector env: "rgb_array").
    * `reward`: a dict of reward weights by the names under Rewards.
    * `k_nearest`: how many nearest other vehicles the observation holds (1 to 16).
    * `alpha_range`: the range of alpha_bar that `action="accel_alpha"` maps onto (0 <= lo < hi).

    `info` at every step: `u_nominal`, `u_safe`, `alpha`, `alpha_min`, `filter_active`, `feasible`,
    `alpha_dt_exceeds`, `min_distance`, `cost` (1.0 when a distance is below r_safe), `collision`,
    `success`.

    ## Vectorized environment

    `gymnasium.make_vec("SafeMerge-v0", num_envs=N, vectorization_mode="vector_entry_point")`
    returns a `SafeMergeVectorEnv` that steps all N envs in one call into Rust (rayon, GIL
    released), autoreset mode NEXT_STEP, `info` a dict of arrays. Env i of a batch seeded with s is
    the single env seeded with s + i. For SB3: `safemerge.sb3.make_vec_env(N)`.

    ## Version History

    * v0: Initial version.
"""


def _seed_from(rng: np.random.Generator) -> int:
    return int(rng.integers(0, 2**63 - 1))


class SafeMergeEnv(gym.Env):
    __doc__ = "Ramp merging behind a probabilistic CBF safety filter." + _DOC

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 10}

    def __init__(
        self,
        scenario: Union[str, dict, Any] = "random",
        filter: str = "adaptive",
        alpha: Optional[float] = None,
        eta: Optional[float] = None,
        r_safe: Optional[float] = None,
        chance: Optional[str] = None,
        action: str = "accel",
        render_mode: Optional[str] = None,
        reward: Optional[dict] = None,
        k_nearest: int = 4,
        alpha_range: tuple = (0.0, 1.0),
    ):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"invalid value for `render_mode`: {render_mode!r} (expected one of {self.metadata['render_modes']} or None)")
        self._core = _core.MergeEnv(
            scenario,
            filter_overrides(filter, alpha, eta, r_safe, chance),
            # Truncation is Gymnasium's TimeLimit wrapper alone, as for CartPole.
            env_config(action, alpha_range, k_nearest, reward, time_limit=False),
            0,
        )
        self.render_mode = render_mode
        # One frame per step, played at real time (dt is the scenario's).
        self.metadata = {**type(self).metadata, "render_fps": round(1.0 / self._core.filter_config()["dt"])}
        self.action_space = spaces.Box(-1.0, 1.0, (self._core.action_dim,), np.float32)
        self.observation_space = spaces.Box(-1.0, 1.0, (self._core.obs_dim,), np.float32)
        self._needs_reset = True
        self._core_seeded = False
        self._window = None

    @property
    def filter_config(self) -> dict:
        return self._core.filter_config()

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

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10, "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        num_envs: int = 1,
        scenario: Union[str, dict, Any] = "random",
        filter: str = "adaptive",
        alpha: Optional[float] = None,
        eta: Optional[float] = None,
        r_safe: Optional[float] = None,
        chance: Optional[str] = None,
        action: str = "accel",
        render_mode: Optional[str] = None,
        reward: Optional[dict] = None,
        k_nearest: int = 4,
        alpha_range: tuple = (0.0, 1.0),
        max_episode_steps: Optional[int] = None,
    ):
        if not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"invalid value for `num_envs`: {num_envs!r} (expected an int >= 1)")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"invalid value for `render_mode`: {render_mode!r} (expected 'rgb_array' or None)")
        if max_episode_steps is not None:
            scenario = _with_steps(scenario, max_episode_steps)
        self._core = _core.BatchEnv(
            int(num_envs),
            scenario,
            filter_overrides(filter, alpha, eta, r_safe, chance),
            env_config(action, alpha_range, k_nearest, reward),
            0,
            "next_step",
        )
        self.num_envs = int(num_envs)
        self.render_mode = render_mode
        self.single_action_space = spaces.Box(-1.0, 1.0, (self._core.action_dim,), np.float32)
        self.single_observation_space = spaces.Box(-1.0, 1.0, (self._core.obs_dim,), np.float32)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self._needs_reset = True
        self._core_seeded = False

    def reset(self, *, seed: Optional[Union[int, Sequence[Optional[int]]]] = None, options: Optional[dict] = None):
        mask = None if options is None else options.get("reset_mask")
        if mask is not None:
            mask = np.asarray(mask)
            if mask.dtype != np.bool_ or mask.shape != (self.num_envs,):
                raise ValueError(
                    f"invalid value for `reset_mask`: dtype {mask.dtype}, shape {mask.shape} "
                    f"(expected a bool array of shape ({self.num_envs},))"
                )
            mask = mask.tolist()
        seed_list = isinstance(seed, (list, tuple, np.ndarray))
        if seed_list and len(seed) != self.num_envs:
            raise ValueError(f"invalid value for `seed`: {len(seed)} seeds for {self.num_envs} envs")
        super().reset(seed=None if seed_list else seed)
        if seed_list:
            seeds = list(seed)
            if not self._core_seeded:
                # Unseeded entries of the very first reset still get fresh entropy.
                seeds = [_seed_from(self.np_random) if s is None else s for s in seeds]
            obs = self._core.reset_seeds(seeds, mask)
        else:
            if seed is None and not self._core_seeded:
                seed = _seed_from(self.np_random)
            obs = self._core.reset(seed, mask)
        self._core_seeded = True
        self._needs_reset = False
        return obs, {}

    def step(self, actions):
        if self._needs_reset:
            raise ResetNeeded("Cannot call env.step() before calling env.reset()")
        obs, reward, terminated, truncated, _final, was_reset, info = self._core.step(actions)
        # Gymnasium's vector info convention: every key has a "_key" mask of the envs it holds.
        # Envs that were autoreset at this step carry no step information.
        valid = ~was_reset
        for key in list(info):
            # One array per key: Gymnasium's vector wrappers update masks in place.
            info["_" + key] = valid.copy()
        return obs, reward, terminated, truncated, info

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
