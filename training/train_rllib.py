"""Train RLlib PPO on the Rust vector env, on a local Ray or a Ray cluster; the safety filter is part of the env.

    python -m training.train_rllib --filter adaptive --timesteps 100000 --num-env-runners 2 --out runs/rllib_ppo
    python -m training.train_rllib --address auto ...      # a running cluster (ray start --head)

Each env runner holds one Rust batch of --num-envs-per-runner envs (`safemerge.rllib`). Writes
OUT/checkpoint (Algorithm.save_to_path; training/evaluate.py takes OUT or OUT/checkpoint) and
OUT/config.json: the flags, the env keywords, the filter configuration, versions, the safety
metrics of the last iteration and the wall time split into sampling (the env runners' rollouts,
as seen by the driver), learning (the learner update) and the rest (weight sync, metrics).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import time
from pathlib import Path
from typing import Optional

import gymnasium as gym
import numpy as np

import safemerge as sm
from safemerge import _core
from safemerge.cli import HelpFormatter, positive_int

# Nothing here imports training/train.py: that module imports Stable-Baselines3, which the
# `rllib` extra does not install (tests/test_training.py runs --help with SB3 blocked).
ALGOS = ("ppo",)
# torch CPU threads of the driver: 1, as training/train.py's THREADS (one thread is the fastest for
# this small MLP on a shared 2-core machine; a test keeps the two defaults equal).
THREADS = 1


def _versions() -> dict:
    import ray
    import torch

    return {"safemerge": sm.__version__, "ray": ray.__version__, "gymnasium": gym.__version__, "torch": torch.__version__, "numpy": np.__version__}


def _time_phases(algo) -> dict:
    """Wall seconds the algorithm spends in its sampling and learner-update timers, summed (RLlib
    itself reports only a moving average of each)."""
    from ray.rllib.utils.metrics import ENV_RUNNER_SAMPLING_TIMER, LEARNER_UPDATE_TIMER

    phases = {ENV_RUNNER_SAMPLING_TIMER: 0.0, LEARNER_UPDATE_TIMER: 0.0}
    log_time = algo.metrics.log_time

    @contextlib.contextmanager
    def timed(key, **kw):
        t0 = time.perf_counter()
        with log_time(key, **kw) as stats:
            yield stats
        last = key[-1] if isinstance(key, tuple) else key
        if last in phases:
            phases[last] += time.perf_counter() - t0

    algo.metrics.log_time = timed
    return phases


def train(
    algo: str = "ppo",
    filter: str = "adaptive",
    alpha: Optional[float] = None,
    action: str = "accel",
    timesteps: int = 100_000,
    num_env_runners: int = 2,
    num_envs_per_runner: int = 16,
    seed: int = 0,
    out: str | Path = "runs/train_rllib",
    address: Optional[str] = None,
    progress_bar: bool = True,
    threads: int = THREADS,
    verbose: int = 0,
    rollout_fragment_length: int = 128,
) -> dict:
    """Train until `timesteps` env steps are sampled; returns the paths, the timings and the last
    iteration's safety metrics (also stored in config.json). Connects to Ray (`address`, or a
    local Ray) unless this process already is."""
    import ray
    import torch
    from ray.rllib.utils.metrics import ENV_RUNNER_RESULTS, NUM_ENV_STEPS_SAMPLED_LIFETIME

    from safemerge.rllib import SAFETY_METRICS, ppo_config
    from safemerge.scale import connect

    if algo not in ALGOS:
        raise ValueError(f"invalid algo {algo!r} (expected one of {list(ALGOS)})")
    out = Path(out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(threads)
    env_kwargs = {"filter": filter, "alpha": alpha, "action": action}
    env_config = {k: v for k, v in env_kwargs.items() if v is not None}
    config = ppo_config(
        env_config=env_config, num_env_runners=num_env_runners, num_envs_per_runner=num_envs_per_runner,
        rollout_fragment_length=rollout_fragment_length, seed=seed,
    )
    probe = gym.make("SafeMerge-v0", **env_config)
    filter_config = probe.unwrapped.filter_config
    probe.close()

    connect(address)
    bar = None
    if progress_bar:
        try:
            from tqdm import tqdm

            bar = tqdm(total=timesteps, unit="step", unit_scale=True, desc="rllib ppo", file=sys.stderr)
        except ImportError:
            print("progress bar disabled: pip install tqdm")
    built = config.build_algo()
    try:
        phases = _time_phases(built)
        steps, iterations, result = 0, 0, {}
        t0 = time.perf_counter()
        while steps < timesteps:
            result = built.train()
            iterations += 1
            now = int(result[ENV_RUNNER_RESULTS][NUM_ENV_STEPS_SAMPLED_LIFETIME])
            if bar is not None:
                bar.update(now - steps)
            steps = now
            if verbose:
                runners = result[ENV_RUNNER_RESULTS]
                print(f"iter {iterations}: {steps} steps, return {runners.get('episode_return_mean', float('nan')):.2f}, "
                      + ", ".join(f"{k.split('/')[1]} {runners[k]:.3f}" for k in SAFETY_METRICS if k in runners))
        wall = time.perf_counter() - t0
        checkpoint = out / "checkpoint"
        built.save_to_path(str(checkpoint))
    finally:
        if bar is not None:
            bar.close()
        built.stop()

    sample_s, learn_s = phases.values()
    timings = {
        "wall_s": wall, "sample_s": sample_s, "learn_s": learn_s, "other_s": wall - sample_s - learn_s,
        "steps_per_s": steps / wall, "sample_steps_per_s": steps / sample_s,
    }
    safety = {k: float(result[ENV_RUNNER_RESULTS][k]) for k in SAFETY_METRICS if k in result[ENV_RUNNER_RESULTS]}
    record = {
        "name": f"rllib_{algo}_{filter}" + (f"_a{alpha:g}" if alpha is not None else "") + ("" if action == "accel" else f"_{action}"),
        "trainer": "rllib",
        "algo": algo,
        "filter": filter,
        "alpha": alpha,
        "action": action,
        "timesteps": timesteps,
        "num_timesteps": steps,
        "iterations": iterations,
        "num_env_runners": num_env_runners,
        "num_envs_per_runner": num_envs_per_runner,
        "rollout_fragment_length": rollout_fragment_length,
        "seed": seed,
        "threads": threads,
        "address": address,
        "cluster_cpus": float(ray.cluster_resources().get("CPU", 0)),
        "env_id": "SafeMerge-v0",
        "env_kwargs": env_kwargs,
        "filter_config": filter_config,
        "hyperparams": {k: getattr(config, k) for k in ("lr", "gamma", "num_epochs", "minibatch_size", "entropy_coeff", "train_batch_size_per_learner")},
        "checkpoint": "checkpoint",
        "safety": safety,
        "versions": _versions(),
        "timings": timings,
    }
    config_path = out / "config.json"
    config_path.write_text(json.dumps(record, indent=2))
    return {"checkpoint": str(checkpoint), "config": str(config_path), "name": record["name"], "safety": safety, "num_timesteps": steps, **timings}


def format_timings(t: dict) -> str:
    """'wall 61.2 s = sampling 20.1 s (33%) + learning 38.0 s (62%) + other 3.1 s, 1634 steps/s (sampling 4975 env-steps/s)'."""
    return (
        f"wall {t['wall_s']:.1f} s = sampling {t['sample_s']:.1f} s ({t['sample_s'] / t['wall_s']:.0%}) + "
        f"learning {t['learn_s']:.1f} s ({t['learn_s'] / t['wall_s']:.0%}) + other {t['other_s']:.1f} s, "
        f"{t['steps_per_s']:.0f} steps/s (sampling {t['sample_steps_per_s']:.0f} env-steps/s)"
    )


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=HelpFormatter)
    p.add_argument("--algo", default="ppo", choices=ALGOS, help="RLlib algorithm")
    p.add_argument("--filter", default="adaptive", choices=_core.FILTER_MODES, help="the env's filter mode")
    p.add_argument("--alpha", type=float, default=None, help="nominal alpha_bar (default: the scenario's)")
    p.add_argument("--action", default="accel", choices=_core.ACTION_MODES, help="accel: the agent sets u_bar; accel_alpha: u_bar and alpha_bar")
    p.add_argument("--timesteps", type=positive_int, default=100_000, help="env steps to sample (whole iterations: the last may pass it)")
    p.add_argument("--num-env-runners", type=int, default=2, help="Ray actors that sample (0: the driver samples)")
    p.add_argument("--num-envs-per-runner", type=positive_int, default=16, help="envs of each runner's Rust batch")
    p.add_argument("--rollout-fragment-length", type=positive_int, default=128, help="steps per env per iteration")
    p.add_argument("--address", default=None, help="a Ray cluster: auto, host:6379 or ray://host:10001 (default: $RAY_ADDRESS or a local Ray)")
    p.add_argument("--seed", type=int, default=0, help="seed of the algorithm and of the envs")
    p.add_argument("--threads", type=positive_int, default=THREADS, help="torch CPU threads of the driver")
    p.add_argument("--no-progress", action="store_true", help="disable the progress bar")
    p.add_argument("--verbose", type=int, default=0, choices=[0, 1], help="1: one line per iteration")
    p.add_argument("--out", default="runs/train_rllib", help="run folder: checkpoint/, config.json")
    args = p.parse_args(argv)
    if args.num_env_runners < 0:
        p.error(f"invalid value for --num-env-runners: {args.num_env_runners} (expected an int >= 0)")
    try:
        result = train(
            args.algo, args.filter, args.alpha, args.action, args.timesteps, args.num_env_runners, args.num_envs_per_runner,
            args.seed, args.out, args.address, progress_bar=not args.no_progress, threads=args.threads, verbose=args.verbose,
            rollout_fragment_length=args.rollout_fragment_length,
        )
    except (ValueError, ConnectionError) as e:
        p.error(str(e))
    print(f"saved {result['checkpoint']} and {result['config']}")
    print("safety: " + ", ".join(f"{k.split('/')[1]} {v:.3f}" for k, v in result["safety"].items()))
    print(format_timings(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
