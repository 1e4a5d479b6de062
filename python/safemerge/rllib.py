"""RLlib on the Rust vector env: each env runner holds one `SafeMergeVectorEnv` (one Rust batch),
built by RLlib's `gym.make_vec(id, num_envs=..., vectorization_mode="vector_entry_point")`.

    from safemerge.rllib import ppo_config
    algo = ppo_config(env_config={"filter": "adaptive"}, num_env_runners=2).build_algo()
    algo.train()["env_runners"]["safety/collision_rate"]

Every `gymnasium.make` keyword of the env passes through `env_config` (filter, alpha, scenario,
action, reward, ...); it is checked on the driver, so an unknown keyword fails there with a
ValueError naming it, not later inside an env runner. The env id carries the `safemerge:` prefix
so that Ray's worker processes import safemerge (which registers the ids) before they build it.
The vector env autoresets NEXT_STEP, the mode RLlib's env runner assumes.
"""

from __future__ import annotations

from typing import Any, Optional

import gymnasium as gym
import numpy as np
from ray.rllib.callbacks.callbacks import RLlibCallback

#: The safety metrics the callback adds to the env runners' results: per episode, then averaged
#: over the last `metrics_num_episodes_for_smoothing` episodes, as RLlib's episode_return_mean.
SAFETY_METRICS = (
    "safety/collision_rate",  # episodes that end in a collision
    "safety/violation_rate",  # episodes with a step below R_safe (cost > 0)
    "safety/success_rate",  # episodes that pass the merge zone
    "safety/filter_active_share",  # steps at which the filter changed ū
    "safety/mean_cost",  # per-step cost
)


def env_id(name: str = "SafeMerge-v0") -> str:
    """The id RLlib should build: 'safemerge:NAME' (Ray workers import safemerge through it)."""
    return name if ":" in name else f"safemerge:{name}"


def check_env_config(name: str, env_config: Optional[dict]) -> dict:
    """Builds the vector env once (one env) with `env_config`: a bad keyword or value raises
    ValueError here, naming it. Returns the keywords."""
    env_config = dict(env_config or {})
    try:
        gym.make_vec(env_id(name), num_envs=1, vectorization_mode="vector_entry_point", **env_config).close()
    except TypeError as e:  # a keyword of the constructor's own signature given twice or ill-typed
        raise ValueError(f"invalid env_config for {name}: {e}") from None
    except ValueError as e:
        raise ValueError(f"invalid env_config for {name}: {e}") from None
    return env_config


def episode_step_infos(episode, prev_chunks=None) -> list:
    """The info of every step of an episode, over all its chunks, each once. A chunk's infos are
    its initial one (the reset's, or the last of the chunk before it) and one per step."""
    infos = []
    for chunk in [*(prev_chunks or []), episode]:
        infos.extend(chunk.get_infos()[1:])
    return infos


class SafetyMetrics(RLlibCallback):
    """Adds SAFETY_METRICS to the env runners' metrics, from the env's per-step info."""

    def on_episode_end(self, *, episode, prev_episode_chunks=None, env_runner=None, metrics_logger=None, **kwargs) -> None:
        infos = episode_step_infos(episode, prev_episode_chunks)
        if not infos or metrics_logger is None:
            return
        window = getattr(getattr(env_runner, "config", None), "metrics_num_episodes_for_smoothing", 100)
        cost = np.array([float(i["cost"]) for i in infos])
        values = {
            "safety/collision_rate": float(bool(infos[-1]["collision"])),
            "safety/violation_rate": float((cost > 0.0).any()),
            "safety/success_rate": float(bool(infos[-1]["success"])),
            "safety/filter_active_share": float(np.mean([bool(i["filter_active"]) for i in infos])),
            "safety/mean_cost": float(cost.mean()),
        }
        for key, value in values.items():
            metrics_logger.log_value(key, value, reduce="mean", window=window)


#: PPO settings sized for 2 CPU cores, as training/train.py's (rollouts of 128 steps per env).
PPO_HYPERPARAMS = {"lr": 3e-4, "gamma": 0.99, "num_epochs": 10, "minibatch_size": 512, "entropy_coeff": 0.0}


def ppo_config(
    name: str = "SafeMerge-v0",
    env_config: Optional[dict] = None,
    num_env_runners: int = 2,
    num_envs_per_runner: int = 16,
    rollout_fragment_length: int = 128,
    seed: int = 0,
    hyperparams: Optional[dict] = None,
    **training: Any,
):
    """A PPOConfig (new API stack) on the Rust vector env with the safety metrics. One training
    iteration samples num_env_runners x num_envs_per_runner x rollout_fragment_length env steps
    (num_env_runners = 0: the driver samples with one env runner of its own)."""
    from ray.rllib.algorithms.ppo import PPOConfig

    env_config = check_env_config(name, env_config)
    batch = max(1, num_env_runners) * num_envs_per_runner * rollout_fragment_length
    hyper = {**PPO_HYPERPARAMS, **(hyperparams or {})}
    hyper["minibatch_size"] = min(hyper["minibatch_size"], batch)
    return (
        PPOConfig()
        .environment(env_id(name), env_config=env_config)
        .env_runners(
            num_env_runners=num_env_runners,
            num_envs_per_env_runner=num_envs_per_runner,
            gym_env_vectorize_mode="vector_entry_point",
            rollout_fragment_length=rollout_fragment_length,
        )
        .training(train_batch_size_per_learner=batch, **hyper, **training)
        .callbacks(SafetyMetrics)
        .debugging(seed=seed)
    )
