"""An SB3 VecEnv over the Rust batch (same-step autoreset, as SB3 expects)."""

from __future__ import annotations

from typing import Any, Iterable, Optional, Sequence

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices

from . import _core
from ._config import core_configs


class SafeMergeVecEnv(VecEnv):
    """`n_envs` SafeMerge envs stepped in one call into Rust. Keyword arguments are those of
    `gymnasium.make("SafeMerge-v0", ...)`. Infos carry `terminal_observation` and
    `TimeLimit.truncated` on the step an episode ends, as SB3 expects."""

    def __init__(self, n_envs: int, scenario: Any = "random", render_mode: Optional[str] = None, **kwargs: Any):
        if not isinstance(n_envs, (int, np.integer)) or n_envs < 1:
            raise ValueError(f"invalid value for `n_envs`: {n_envs!r} (expected an int >= 1)")
        f, e = core_configs(**kwargs)
        self._core = _core.BatchEnv(int(n_envs), scenario, f, e, 0, "same_step")
        self.env_kwargs = {"scenario": scenario, **kwargs}
        self.render_mode = render_mode
        obs_space = spaces.Box(-1.0, 1.0, (self._core.obs_dim,), np.float32)
        act_space = spaces.Box(-1.0, 1.0, (self._core.action_dim,), np.float32)
        super().__init__(int(n_envs), obs_space, act_space)
        self._actions: Optional[np.ndarray] = None
        self._rng = np.random.default_rng()
        self._core_seeded = False

    def reset(self):
        seed = self._seeds[0] if self._seeds and self._seeds[0] is not None else None
        if seed is None and not self._core_seeded:
            seed = int(self._rng.integers(0, 2**63 - 1))
        obs = self._core.reset(seed)
        self._core_seeded = True
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions, dtype=np.float64).reshape(self.num_envs, -1)

    def step_wait(self):
        obs, reward, terminated, truncated, final_obs, ended, info = self._core.step(self._actions)
        dones = terminated | truncated
        columns = {k: v.tolist() for k, v in info.items()}
        infos = [{k: columns[k][i] for k in columns} for i in range(self.num_envs)]
        for i in np.flatnonzero(ended):
            infos[i]["terminal_observation"] = final_obs[i]
            infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
        return obs, reward.astype(np.float32), dones, infos

    def close(self) -> None:
        pass

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list:
        return [getattr(self, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        setattr(self, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list:
        return [getattr(self, method_name)(*method_args, **method_kwargs) for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices: VecEnvIndices = None) -> list:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[Optional[np.ndarray]]:
        return [self._core.render_env(i) for i in range(self.num_envs)]

    def _get_indices(self, indices: VecEnvIndices) -> Iterable[int]:
        if indices is None:
            return range(self.num_envs)
        if isinstance(indices, int):
            return [indices]
        return indices


def make_vec_env(n_envs: int, seed: Optional[int] = None, **env_kwargs: Any) -> SafeMergeVecEnv:
    """An SB3 VecEnv of `n_envs` SafeMerge envs (env i seeded with seed + i)."""
    venv = SafeMergeVecEnv(n_envs, **env_kwargs)
    if seed is not None:
        venv.seed(seed)
    return venv
