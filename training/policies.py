"""Policies for the evaluation: the baselines (`safemerge.policies`) and a loader for trained
models, SB3 (`load_model`) or RLlib (training/rllib_policy.py), all batched: obs (N, obs_dim) ->
actions (N, act_dim). `make_policy` takes a baseline's name or a model's path.
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Optional, Union

from safemerge.policies import BASELINES, EXTRA_BASELINES, Policy, Scales, baseline, fixed_batches  # noqa: F401  (Scales: the evaluation's name)


def load_model(path: str | Path) -> Policy:
    """A trained SB3 model (PPO or SAC) acting deterministically; reads `config.json` beside it.
    An RLlib run folder (training/train_rllib.py) loads through training/rllib_policy.py."""
    from training.rllib_policy import load_rllib, run_folder

    if run_folder(path) is not None:
        return load_rllib(path)
    path = Path(path)
    if path.is_dir():
        path = path / "model.zip"
    if not path.is_file() or not (path.parent / "config.json").is_file():
        raise ValueError(f"invalid model {str(path)!r}: expected a model.zip with the config.json that training.train writes beside it")
    from safemerge.sb3 import load_run

    model, config, kept = load_run(path)
    # Everything the model was trained with but the filter mode, which the evaluation varies.
    action = kept.pop("action", "accel")
    return Policy(config["name"], fixed_batches(lambda obs: model.predict(obs, deterministic=True)[0]), action, kept)


@functools.lru_cache(maxsize=None)
def _load_model_once(path: str) -> Policy:
    # A model acts deterministically, so the cells of one evaluation can share one load.
    return load_model(path)


def make_policy(spec: str, seed: int = 0, scenario: Union[str, dict] = "random", window: Optional[tuple[int, int, int]] = None) -> Policy:
    """A baseline by name (random, constant, gap, full) for `scenario`, or a trained model by path
    (SB3 or RLlib). `window`: see `random_policy` (the other policies act on each row alone)."""
    if spec in BASELINES + EXTRA_BASELINES:
        return baseline(spec, seed, scenario, window)
    if Path(spec).exists():
        return _load_model_once(str(Path(spec).resolve()))
    raise ValueError(f"invalid policy {spec!r} (expected one of {BASELINES + EXTRA_BASELINES} or a path to a model.zip)")
