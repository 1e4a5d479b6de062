"""Train SB3 PPO or SAC on the Rust-batched SafeMerge VecEnv; the safety filter is part of the env.

    python -m training.train --algo ppo --filter adaptive --timesteps 100000 --out runs/ppo_adaptive
    python -m training.train --algo ppo_lag --cost-limit 1 --filter none --out runs/ppo_lag

`ppo_lag` is PPO-Lagrangian (training/ppo_lag.py): PPO under the constraint mean episode cost
<= --cost-limit, trained on `info["cost"]`, usually without the filter (the constrained-RL
baseline a safety filter is compared with).

Writes OUT/model.zip, OUT/config.json (flags, env kwargs, filter config, versions, timings, the
training curve: per rollout the mean return and cost of the episodes that ended in it) and
TensorBoard logs in OUT/tb (when tensorboard is installed); refuses to start when OUT holds an
earlier run's model.zip or config.json, unless --force. The wall time of `model.learn` is
split into env stepping (time inside the VecEnv's reset/step) and learning (everything else:
policy inference, gradient updates, logging).
"""

from __future__ import annotations

import argparse
import importlib.metadata
import importlib.util
import json
import sys
import time
from pathlib import Path
from typing import Optional

import numpy as np
import gymnasium as gym
import torch
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import HumanOutputFormat, Logger
from stable_baselines3.common.vec_env import VecEnvWrapper, VecMonitor

import safemerge as sm
import safemerge.sb3
from safemerge import _core
from safemerge._preflight import PREFLIGHT_ERRORS, refuse_overwrite
from safemerge.cli import HelpFormatter, positive_int

if not __package__:  # run as a file (python training/train.py): import `training` from the repository root
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from training.ppo_lag import LAMBDA_LR, PPOLagrangian

ALGOS = {"ppo": PPO, "ppo_lag": PPOLagrangian, "sac": SAC}
# PPO-Lagrangian's default limit on the mean episode cost (steps below R_safe per episode). PPO
# without the filter spends about 5 at the end of the main job's training (its ppo_none's
# final_ep_cost, docs/experiments.md §8): the limit binds.
COST_LIMIT = 1.0
# The constraint is judged on the episodes of the last rollouts of a run.
FINAL_ROLLOUTS = 10
# torch CPU threads. One is the fastest for this small MLP, and by far once anything else runs:
# PPO at 2,100-4,400 steps/s with 1 thread, 130-210 with 2, on 2 cores that other jobs shared
# (docs/training.md, "The main job's table: how it was measured").
THREADS = 1
# Sized for 2 CPU cores and about a minute per 100k steps.
HYPERPARAMS = {
    "ppo": {"n_steps": 128, "batch_size": 512, "n_epochs": 10, "learning_rate": 3e-4, "gamma": 0.99, "ent_coef": 0.0},
    # The rewards are about 0.1 per step: an entropy weight starting at SB3's 1.0 drowns them for
    # the first tens of thousands of steps (measured: near-random after 20k); start at 0.05.
    "ppo_lag": {"n_steps": 128, "batch_size": 512, "n_epochs": 10, "learning_rate": 3e-4, "gamma": 0.99, "ent_coef": 0.0},
    "sac": {"batch_size": 256, "learning_starts": 1000, "buffer_size": 100_000, "train_freq": 1, "gradient_steps": 1, "ent_coef": "auto_0.05"},
}


class TimingVecEnv(VecEnvWrapper):
    """Accumulates the wall time spent inside the wrapped VecEnv's reset and step."""

    def __init__(self, venv):
        super().__init__(venv)
        self.seconds = 0.0

    def reset(self):
        t0 = time.perf_counter()
        obs = self.venv.reset()
        self.seconds += time.perf_counter() - t0
        return obs

    def step_async(self, actions):
        t0 = time.perf_counter()
        self.venv.step_async(actions)
        self.seconds += time.perf_counter() - t0

    def step_wait(self):
        t0 = time.perf_counter()
        out = self.venv.step_wait()
        self.seconds += time.perf_counter() - t0
        return out


class SafetyLogger(BaseCallback):
    """Logs the collision, success and R_safe-violation rates of the episodes ended between two
    log dumps, and keeps the training curve: per rollout, the mean return, cost (`info["cost"]`
    summed) and length of the episodes that ended in it (and PPO-Lagrangian's λ)."""

    def __init__(self):
        super().__init__()
        self.curve: list[dict] = []

    def _on_training_start(self) -> None:
        self._violating = np.zeros(self.training_env.num_envs, dtype=bool)
        self._cost = np.zeros(self.training_env.num_envs)

    def _on_rollout_start(self) -> None:
        self._ended: list[tuple[float, float, int]] = []

    def _on_step(self) -> bool:
        for i, info in enumerate(self.locals["infos"]):
            self._violating[i] |= info["cost"] > 0.0
            self._cost[i] += info["cost"]
            if "terminal_observation" in info:
                self.logger.record_mean("safety/collision_rate", float(info["collision"]))
                self.logger.record_mean("safety/success_rate", float(info["success"]))
                self.logger.record_mean("safety/violation_rate", float(self._violating[i]))
                self.logger.record_mean("safety/ep_cost", float(self._cost[i]))
                ep = info.get("episode", {})  # VecMonitor's
                self._ended.append((float(ep.get("r", np.nan)), float(self._cost[i]), int(ep.get("l", 0))))
                self._violating[i] = False
                self._cost[i] = 0.0
        return True

    def _on_rollout_end(self) -> None:
        # A row per rollout in which an episode ended (SAC collects a few steps at a time: most of
        # its collections end none).
        if not self._ended:
            return
        r, c, n = np.array(self._ended).T
        row = {"timesteps": int(self.num_timesteps), "episodes": len(self._ended)}
        row.update(ep_return=float(r.mean()), ep_cost=float(c.mean()), ep_len=float(n.mean()))
        lagrange = getattr(self.model, "lagrange", None)
        if lagrange is not None:
            row["lambda"] = lagrange.value
        self.curve.append(row)


def final_ep_cost(curve: list[dict], rollouts: int = FINAL_ROLLOUTS) -> Optional[float]:
    """The mean episode cost over the episodes of the last `rollouts` rows of a curve (rollouts in
    which episodes ended)."""
    rows = curve[-rollouts:]
    if not rows:
        return None
    return sum(r["ep_cost"] * r["episodes"] for r in rows) / sum(r["episodes"] for r in rows)


def versions() -> dict:
    """The versions of the packages that decide a training run."""
    return {
        "safemerge": sm.__version__,
        "stable_baselines3": importlib.metadata.version("stable-baselines3"),
        "gymnasium": gym.__version__,
        "torch": torch.__version__,
        "numpy": np.__version__,
    }


def _installed(*modules: str) -> bool:
    return all(importlib.util.find_spec(m) is not None for m in modules)


def steps_to_run(model, timesteps: int) -> int:
    """The steps SB3 takes when asked for `timesteps`: it stops only after a whole rollout (PPO:
    n_steps per env) or a whole collection (SAC: train_freq steps per env), so 200,000 asked of
    PPO with 128 steps x 16 envs are 98 rollouts of 2,048 = 200,704 steps."""
    n_steps = getattr(model, "n_steps", None) or model.train_freq.frequency  # on-policy, off-policy
    chunk = n_steps * model.n_envs
    return -(-timesteps // chunk) * chunk


def run_files(out: str | Path) -> list[Path]:
    """The files a run writes into its folder `out` (an existing one marks an earlier run)."""
    return [Path(out) / "model.zip", Path(out) / "config.json"]


def train(
    algo: str = "ppo",
    filter: str = "adaptive",
    alpha: Optional[float] = None,
    action: str = "accel",
    timesteps: int = 100_000,
    n_envs: int = 16,
    seed: int = 0,
    out: str | Path = "runs/train",
    progress_bar: bool = True,
    threads: int = THREADS,
    verbose: int = 0,
    force: bool = False,
    cost_limit: Optional[float] = None,
    lambda_lr: Optional[float] = None,
) -> dict:
    """Train one model; returns its paths and the wall-time split (also stored in config.json).
    `cost_limit`, `lambda_lr`: PPO-Lagrangian's limit on the mean episode cost (default
    COST_LIMIT) and its multiplier's learning rate (default training.ppo_lag.LAMBDA_LR); only
    with algo "ppo_lag". Raises FileExistsError before any work if `out` holds an earlier run,
    unless `force`."""
    if algo not in ALGOS:
        raise ValueError(f"invalid algo {algo!r} (expected one of {sorted(ALGOS)})")
    if algo == "ppo_lag":
        cost_limit = COST_LIMIT if cost_limit is None else float(cost_limit)
        if not (np.isfinite(cost_limit) and cost_limit >= 0):
            raise ValueError(f"invalid cost_limit {cost_limit!r} (expected a finite number >= 0)")
    else:
        for name, v in (("cost_limit", cost_limit), ("lambda_lr", lambda_lr)):
            if v is not None:
                raise ValueError(f"{name} {v!r} applies to algo 'ppo_lag' only, not {algo!r}")
    out = Path(out)
    refuse_overwrite(run_files(out), force)
    out.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(threads)
    env_kwargs = {"filter": filter, "alpha": alpha, "action": action}
    timed = TimingVecEnv(sm.sb3.make_vec_env(n_envs, seed=seed, **env_kwargs))
    venv = VecMonitor(timed)
    probe = gym.make("SafeMerge-v0", **env_kwargs)
    filter_config = probe.unwrapped.filter_config
    probe.close()

    if progress_bar and not _installed("tqdm", "rich"):
        print("progress bar disabled: pip install tqdm rich")
        progress_bar = False
    tb = str(out / "tb") if _installed("tensorboard") else None
    if tb is None:
        print("TensorBoard logging disabled: pip install tensorboard")
    hyper = dict(HYPERPARAMS[algo])
    if algo == "ppo":
        # A minibatch no larger than one rollout (n_steps x n_envs), or SB3 truncates it with a warning.
        hyper["batch_size"] = min(hyper["batch_size"], hyper["n_steps"] * n_envs)
    if algo == "ppo_lag":
        hyper["cost_limit"] = cost_limit
        if lambda_lr is not None:
            hyper["lambda_lr"] = lambda_lr
    model = ALGOS[algo]("MlpPolicy", venv, seed=seed, device="cpu", tensorboard_log=tb, verbose=verbose, **hyper)
    if tb is None:
        # Without TensorBoard, SB3 would create an empty log folder in the system temp dir per run.
        model.set_logger(Logger(folder=None, output_formats=[HumanOutputFormat(sys.stdout)] if verbose else []))
    t0 = time.perf_counter()
    # Asked for the steps SB3 will take, so that the progress bar ends at its total.
    logger = SafetyLogger()
    model.learn(total_timesteps=steps_to_run(model, timesteps), callback=logger, progress_bar=progress_bar, tb_log_name=algo)
    wall = time.perf_counter() - t0
    model_path = out / "model.zip"
    model.save(model_path)

    timings = {"wall_s": wall, "env_s": timed.seconds, "learn_s": wall - timed.seconds, "steps_per_s": model.num_timesteps / wall}
    config = {
        "name": f"{algo}_{filter}" + (f"_a{alpha:g}" if alpha is not None else "") + ("" if action == "accel" else f"_{action}"),
        "algo": algo,
        "filter": filter,
        "alpha": alpha,
        "action": action,
        "timesteps": timesteps,
        "num_timesteps": int(model.num_timesteps),
        "n_envs": n_envs,
        "seed": seed,
        "threads": threads,
        "env_id": "SafeMerge-v0",
        "env_kwargs": env_kwargs,
        "filter_config": filter_config,
        "hyperparams": hyper,
        "versions": versions(),
        "timings": timings,
        # The mean episode cost over the last FINAL_ROLLOUTS rollouts, and the training curve.
        "final_ep_cost": final_ep_cost(logger.curve),
        "curve": logger.curve,
    }
    if algo == "ppo_lag":
        config["cost_limit"] = cost_limit
        config["lambda_lr"] = model.lagrange.lr
        config["final_lambda"] = model.lagrange.value
    config_path = out / "config.json"
    config_path.write_text(json.dumps(config, indent=2))
    return {"model": str(model_path), "config": str(config_path), "tb": tb, "name": config["name"], "final_ep_cost": config["final_ep_cost"], **timings}


def format_timings(t: dict) -> str:
    """'wall 61.2 s = env 9.8 s (16%) + learning 51.4 s (84%), 1634 steps/s'."""
    return (
        f"wall {t['wall_s']:.1f} s = env {t['env_s']:.1f} s ({t['env_s'] / t['wall_s']:.0%}) + "
        f"learning {t['learn_s']:.1f} s ({t['learn_s'] / t['wall_s']:.0%}), {t['steps_per_s']:.0f} steps/s"
    )


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=HelpFormatter)
    p.add_argument("--algo", default="ppo", choices=sorted(ALGOS), help="SB3 algorithm (ppo_lag: PPO-Lagrangian, training/ppo_lag.py)")
    p.add_argument("--cost-limit", type=float, default=None, help=f"ppo_lag only: the limit on the mean episode cost (default: {COST_LIMIT:g})")
    p.add_argument("--lambda-lr", type=float, default=None, help=f"ppo_lag only: the learning rate of the multiplier (default: {LAMBDA_LR:g})")
    p.add_argument("--filter", default="adaptive", choices=_core.FILTER_MODES, help="the env's filter mode")
    p.add_argument("--alpha", type=float, default=None, help="nominal alpha_bar (default: the scenario's)")
    p.add_argument("--action", default="accel", choices=_core.ACTION_MODES, help="accel: the agent sets u_bar; accel_alpha: u_bar and alpha_bar")
    p.add_argument("--timesteps", type=positive_int, default=100_000, help="env steps to train for (rounded up to whole rollouts, as SB3 does)")
    p.add_argument("--n-envs", type=positive_int, default=16, help="envs in the Rust vector env")
    p.add_argument("--seed", type=int, default=0, help="seed of the model and of the envs (env i: seed + i)")
    p.add_argument("--threads", type=positive_int, default=THREADS, help="torch CPU threads")
    p.add_argument("--no-progress", action="store_true", help="disable the progress bar")
    p.add_argument("--verbose", type=int, default=0, choices=[0, 1, 2], help="SB3's verbosity")
    p.add_argument("--out", default="runs/train", help="run folder: model.zip, config.json, tb/")
    p.add_argument("--force", action="store_true", help="overwrite an earlier run in --out")
    args = p.parse_args(argv)
    for flag, v in (("--cost-limit", args.cost_limit), ("--lambda-lr", args.lambda_lr)):
        if v is not None and args.algo != "ppo_lag":
            p.error(f"{flag} applies to --algo ppo_lag only, not {args.algo!r}")
    try:
        result = train(
            args.algo, args.filter, args.alpha, args.action, args.timesteps, args.n_envs, args.seed, args.out,
            progress_bar=not args.no_progress, threads=args.threads, verbose=args.verbose, force=args.force,
            cost_limit=args.cost_limit, lambda_lr=args.lambda_lr,
        )
    except PREFLIGHT_ERRORS as e:
        p.exit(2, f"{p.prog}: error: {e}\n")
    print(f"saved {result['model']} and {result['config']}" + (f"; TensorBoard: tensorboard --logdir {result['tb']}" if result["tb"] else ""))
    print(format_timings(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
