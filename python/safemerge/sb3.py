"""An SB3 VecEnv over the Rust batch (same-step autoreset, as SB3 expects)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Iterable, Optional, Sequence, Union

import numpy as np
from gymnasium import spaces
from gymnasium.error import ResetNeeded
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.save_util import load_from_zip_file
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices
from stable_baselines3.sac.policies import SACPolicy

from . import _core
from ._config import check_keywords, core_configs
from .envs import render_fps


class SafeMergeVecEnv(VecEnv):
    """`n_envs` SafeMerge envs stepped in one call into Rust. Keyword arguments are those of
    `gymnasium.make("SafeMerge-v0", ...)`. Infos carry `terminal_observation` and
    `TimeLimit.truncated` on the step an episode ends, as SB3 expects.

    The sub-envs live in Rust, not as Python objects: `get_attr` reads the attributes they share
    (`metadata`, `render_mode`, the spaces, `filter_config`, `env_kwargs`) or one set earlier with
    `set_attr` on that env; `env_method` runs `render`, `state` or `get_wrapper_attr` on each env
    in `indices`. Anything else raises `AttributeError`. `info_keys=("cost", "collision")` puts
    only those keys into each info dict (default: all); converting them costs time per env-step."""

    _SHARED = ("metadata", "render_mode", "observation_space", "action_space", "filter_config", "env_kwargs")

    def __init__(
        self, n_envs: int, scenario: Any = "random", render_mode: Optional[str] = None,
        info_keys: Optional[Sequence[str]] = None, **kwargs: Any,
    ):
        if not isinstance(n_envs, (int, np.integer)) or n_envs < 1:
            raise ValueError(f"invalid value for `n_envs`: {n_envs!r} (expected an int >= 1)")
        if render_mode not in (None, "rgb_array"):
            # SB3 shows "human" itself from rgb_array frames: venv.render("human").
            raise ValueError(f"invalid value for `render_mode`: {render_mode!r} (expected 'rgb_array' or None)")
        check_keywords(kwargs, ("n_envs", "scenario", "render_mode", "info_keys"))
        f, e = core_configs(**kwargs)
        self._core = _core.BatchEnv(int(n_envs), scenario, f, e, 0, "same_step", info_keys)
        self.info_keys = self._core.info_keys
        # What each sub-env would report as its own `metadata` (VecVideoRecorder reads render_fps here).
        self._sub_metadata = {"render_modes": ["rgb_array"], "render_fps": render_fps(self._core)}
        self.env_kwargs = {"scenario": scenario, **kwargs}
        self.render_mode = render_mode
        obs_space = spaces.Box(-1.0, 1.0, (self._core.obs_dim,), np.float32)
        act_space = spaces.Box(-1.0, 1.0, (self._core.action_dim,), np.float32)
        self._set_attrs: list[dict[str, Any]] = [{} for _ in range(int(n_envs))]
        super().__init__(int(n_envs), obs_space, act_space)  # reads get_attr("render_mode")
        self._actions: Optional[np.ndarray] = None
        self._rng = np.random.default_rng()
        self._core_seeded = False
        self._needs_reset = True

    @property
    def filter_config(self) -> dict:
        return self._core.filter_config

    def reset(self):
        seed = self._seeds[0] if self._seeds and self._seeds[0] is not None else None
        if seed is None and not self._core_seeded:
            seed = int(self._rng.integers(0, 2**63 - 1))
        obs = self._core.reset(seed)
        self._core_seeded = True
        self._needs_reset = False
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        if self._needs_reset:
            raise ResetNeeded("Cannot call step() before calling reset()")
        self._actions = np.asarray(actions, dtype=np.float64)

    def step_wait(self):
        if self._actions is None:
            raise RuntimeError("step_wait() called without a step_async() before it")
        actions, self._actions = self._actions, None
        obs, reward, terminated, truncated, final_obs, ended, info = self._core.step(actions)
        dones = terminated | truncated
        # Python scalars, key by key (tolist converts a whole column at once), then one dict per env.
        keys = list(info)
        infos = [dict(zip(keys, row)) for row in zip(*(info[k].tolist() for k in keys))] if keys else [{} for _ in range(self.num_envs)]
        for i in np.flatnonzero(ended):
            infos[i]["terminal_observation"] = final_obs[i]
            infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
        return obs, reward.astype(np.float32), dones, infos

    def close(self) -> None:
        pass

    def _sub_attr(self, i: int, name: str) -> Any:
        if name in self._set_attrs[i]:
            return self._set_attrs[i][name]
        if name == "metadata":
            return dict(self._sub_metadata)
        if name in self._SHARED:
            return getattr(self, name)
        raise AttributeError(f"SafeMerge sub-envs have no attribute {name!r} (they share {self._SHARED})")

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list:
        return [self._sub_attr(i, attr_name) for i in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        if attr_name in self._SHARED:
            raise AttributeError(f"{attr_name!r} is fixed when the VecEnv is made; make a new one to change it")
        for i in self._get_indices(indices):
            self._set_attrs[i][attr_name] = value

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list:
        methods = {
            "render": lambda i: self._core.render_env(i),
            "state": lambda i: self._core.state_env(i),
            "get_wrapper_attr": lambda i: self._sub_attr(i, *method_args, **method_kwargs),
        }
        if method_name not in methods:
            raise AttributeError(f"SafeMerge sub-envs have no method {method_name!r} (expected one of {sorted(methods)})")
        if method_name != "get_wrapper_attr" and (method_args or method_kwargs):
            raise TypeError(f"{method_name}() of a SafeMerge sub-env takes no arguments")
        return [methods[method_name](i) for i in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices: VecEnvIndices = None) -> list:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[Optional[np.ndarray]]:
        return [self._core.render_env(i) for i in range(self.num_envs)]

    def _get_indices(self, indices: VecEnvIndices) -> Iterable[int]:
        if indices is None:
            return range(self.num_envs)
        if isinstance(indices, (int, np.integer)):
            return [int(indices)]
        return [int(i) for i in indices]


def make_vec_env(n_envs: int, seed: Optional[int] = None, **env_kwargs: Any) -> SafeMergeVecEnv:
    """An SB3 VecEnv of `n_envs` SafeMerge envs (env i seeded with seed + i)."""
    venv = SafeMergeVecEnv(n_envs, **env_kwargs)
    if seed is not None:
        venv.seed(seed)
    return venv


def _model_file(path: Union[str, Path]) -> Path:
    path = Path(path)
    return path / "model.zip" if path.is_dir() else path


def load_model(path: Union[str, Path]) -> BaseAlgorithm:
    """A trained PPO or SAC model, told apart by its saved policy class, from its .zip file or the
    folder holding `model.zip` (as `training/train.py` writes it). Raises `ValueError` for a
    missing file, a file that is not a saved SB3 model, or another algorithm's model."""
    path = _model_file(path)
    if not path.is_file():
        raise ValueError(f"no model file at {str(path)!r}")
    try:
        data, _, _ = load_from_zip_file(path, load_data=True, device="cpu")
    except ValueError as e:  # SB3's error for a file that is not a zip archive
        raise ValueError(f"{str(path)!r} is not a saved SB3 model ({e})") from e
    policy_class = (data or {}).get("policy_class")
    if not isinstance(policy_class, type):
        raise ValueError(f"{str(path)!r} is not a saved SB3 model (it holds no policy class)")
    for algo, base in ((PPO, ActorCriticPolicy), (SAC, SACPolicy)):
        if issubclass(policy_class, base):
            return algo.load(path, device="cpu")
    raise ValueError(f"{str(path)!r} holds a {policy_class.__name__}, not a PPO or SAC policy")


def load_run(path: Union[str, Path]) -> tuple[BaseAlgorithm, Optional[dict], dict]:
    """A trained model (as `load_model`), the `config.json` that `training/train.py` writes beside
    it (None when there is none) and the env keywords it was trained with but `filter` (which an
    evaluation varies) and unset ones: `{"action": "accel_alpha", "alpha": 0.2}`, say."""
    path = _model_file(path)
    model = load_model(path)
    config_path = path.parent / "config.json"
    if not config_path.is_file():
        return model, None, {}
    config = json.loads(config_path.read_text())
    kept = {k: v for k, v in config["env_kwargs"].items() if k != "filter" and v is not None}
    return model, config, kept
