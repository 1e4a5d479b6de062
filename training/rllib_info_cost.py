"""What RLlib's per-env info conversion costs: the Rust vector env stepped alone and wrapped in
Gymnasium's DictInfoToList (as RLlib's env runner wraps it), at several N, interleaved.

    python -m training.rllib_info_cost --num-envs 64 1024 4096 --seconds 2 --repeats 2
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np
from gymnasium.wrappers.vector import DictInfoToList

import safemerge  # noqa: F401  (registers the ids)


def seconds_per_step(num_envs: int, wrap: bool, seconds: float) -> float:
    env = gym.make_vec("SafeMerge-v0", num_envs=num_envs, vectorization_mode="vector_entry_point")
    if wrap:
        env = DictInfoToList(env)
    actions = np.zeros((num_envs, 1), np.float32)
    env.reset(seed=0)
    for _ in range(5):
        env.step(actions)
    t0, steps = time.perf_counter(), 0
    while time.perf_counter() - t0 < seconds:
        env.step(actions)
        steps += 1
    env.close()
    return (time.perf_counter() - t0) / steps


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--num-envs", type=int, nargs="+", default=[64, 1024, 4096])
    p.add_argument("--seconds", type=float, default=2.0, help="per measurement")
    p.add_argument("--repeats", type=int, default=2)
    args = p.parse_args(argv)
    for r in range(args.repeats):
        for n in args.num_envs:
            raw, listed = seconds_per_step(n, False, args.seconds), seconds_per_step(n, True, args.seconds)
            print(
                f"run {r + 1} N={n}: step {raw * 1e3:.2f} ms ({n / raw / 1e6:.2f} M env-steps/s), "
                f"with DictInfoToList {listed * 1e3:.2f} ms ({n / listed / 1e6:.2f} M env-steps/s): "
                f"{(listed - raw) / n * 1e6:.2f} µs per env step",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
