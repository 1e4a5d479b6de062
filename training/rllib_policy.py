"""RLlib checkpoints (written by training/train_rllib.py) as batched policies for training/evaluate.py.

The RLModule alone is restored from the checkpoint (no Algorithm, no env runners, no Ray): it acts
deterministically (the mean of its Gaussian), on the observation batch of the Rust env.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import numpy as np

from safemerge.policies import Policy, fixed_batches


def run_folder(path: str | Path) -> Optional[Path]:
    """The train_rllib run folder of `path` (the folder or its checkpoint), None if it is not one."""
    path = Path(path)
    for run in (path, path.parent):
        cfg = run / "config.json"
        if run.is_dir() and cfg.is_file() and json.loads(cfg.read_text()).get("trainer") == "rllib":
            return run
    return None


def load_rllib(path: str | Path) -> Policy:
    """The policy of an RLlib run folder (or its checkpoint), with the env keywords it was trained
    with but the filter mode, which the evaluation varies."""
    import torch
    from ray.rllib.core import COMPONENT_LEARNER, COMPONENT_LEARNER_GROUP, COMPONENT_RL_MODULE, DEFAULT_MODULE_ID
    from ray.rllib.core.columns import Columns
    from ray.rllib.core.rl_module.rl_module import RLModule

    run = run_folder(path)
    if run is None:
        raise ValueError(f"invalid model {str(path)!r}: expected a training.train_rllib run folder (config.json and checkpoint/)")
    config = json.loads((run / "config.json").read_text())
    module_dir = run / config["checkpoint"] / COMPONENT_LEARNER_GROUP / COMPONENT_LEARNER / COMPONENT_RL_MODULE / DEFAULT_MODULE_ID
    if not module_dir.is_dir():
        raise ValueError(f"invalid model {str(path)!r}: no RLModule at {module_dir}")
    module = RLModule.from_checkpoint(module_dir)
    module.eval()
    dist_cls = module.get_inference_action_dist_cls()

    def act(obs: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            out = module.forward_inference({Columns.OBS: torch.from_numpy(np.ascontiguousarray(obs, dtype=np.float32))})
            action = dist_cls.from_logits(out[Columns.ACTION_DIST_INPUTS]).to_deterministic().sample()
        return np.clip(action.numpy(), -1.0, 1.0).astype(np.float32)

    kept = {k: v for k, v in config["env_kwargs"].items() if k not in ("filter", "action") and v is not None}
    return Policy(config["name"], fixed_batches(act), config["action"], kept)
