"""`safemerge bench`: throughput of the filter, the env and the vector env, with peers when installed.

Each measurement runs for about `--seconds` and is repeated `--repeats` times; the median is printed.
"""

from __future__ import annotations

import platform
import statistics
import time

import numpy as np


def _rate(fn, units_per_call: int, seconds: float, repeats: int) -> float:
    """Median units per second of `fn` over `repeats` runs of about `seconds` each."""
    fn()  # warm up
    rates = []
    for _ in range(repeats):
        calls, t0 = 0, time.perf_counter()
        while True:
            fn()
            calls += 1
            dt = time.perf_counter() - t0
            if dt >= seconds:
                break
        rates.append(calls * units_per_call / dt)
    return statistics.median(rates)


def bench_filter(seconds: float, repeats: int, mode: str = "adaptive") -> float:
    import safemerge as sm

    flt = sm.SafetyFilter(mode=mode)
    ego_pos, ego_vel, ego_dir = np.array([0.0, 0.0]), np.array([20.0, 0.0]), np.array([1.0, 0.0])
    others_pos = np.array([[25.0, -3.0], [-30.0, -5.0], [60.0, 0.0]])
    others_vel = np.array([[18.0, 2.0], [22.0, 1.0], [20.0, 0.0]])
    return _rate(lambda: flt.filter(ego_pos, ego_vel, ego_dir, others_pos, others_vel, 1.0), 1, seconds, repeats)


def bench_env(seconds: float, repeats: int, env_id: str = "SafeMerge-v0", **kwargs) -> float:
    import gymnasium as gym

    env = gym.make(env_id, **kwargs)
    env.reset(seed=0)
    action = np.zeros(env.action_space.shape, dtype=np.float32)

    def run():
        for _ in range(100):
            _, _, term, trunc, _ = env.step(action)
            if term or trunc:
                env.reset()

    return _rate(run, 100, seconds, repeats)


def bench_vector(n: int, filter: str, seconds: float, repeats: int) -> float:
    """The vector env users get: `gymnasium.make_vec` (the peer CartPoleVectorEnv is made the same way)."""
    import gymnasium as gym

    env = gym.make_vec("SafeMerge-v0", num_envs=n, vectorization_mode="vector_entry_point", filter=filter)
    env.reset(seed=0)
    actions = np.zeros((n, 1), dtype=np.float32)
    return _rate(lambda: env.step(actions), n, seconds, repeats)


def bench_core_batch(n: int, seconds: float, repeats: int) -> float:
    """The Rust batch through the bindings alone, without the Gymnasium layer (info masks)."""
    import safemerge as sm

    env = sm.BatchEnv(n, "random", {"mode": "adaptive"}, None, 0, "next_step")
    env.reset(0)
    actions = np.zeros((n, 1))
    return _rate(lambda: env.step(actions), n, seconds, repeats)


def bench_cartpole(seconds: float, repeats: int) -> tuple[float, float]:
    import gymnasium as gym

    env = gym.make("CartPole-v1")
    env.reset(seed=0)

    def run():
        for _ in range(100):
            _, _, term, trunc, _ = env.step(0 if np.random.random() < 0.5 else 1)
            if term or trunc:
                env.reset()

    single = _rate(run, 100, seconds, repeats)
    venv = gym.make_vec("CartPole-v1", num_envs=4096, vectorization_mode="vector_entry_point")
    venv.reset(seed=0)
    acts = np.zeros(4096, dtype=np.int64)
    vec = _rate(lambda: venv.step(acts), 4096, seconds, repeats)
    return single, vec


def bench_highway(seconds: float, repeats: int) -> float | None:
    try:
        import gymnasium as gym
        import highway_env  # noqa: F401
    except ImportError:
        return None
    import warnings

    with warnings.catch_warnings():
        # The issue names merge-v0; highway-env flags v0 as out of date.
        warnings.simplefilter("ignore", DeprecationWarning)
        env = gym.make("merge-v0", config={"action": {"type": "ContinuousAction", "longitudinal": True, "lateral": False}})
    env.reset(seed=0)

    def run():
        _, _, term, trunc, _ = env.step(np.zeros(env.action_space.shape, dtype=np.float32))
        if term or trunc:
            env.reset()

    return _rate(run, 1, seconds, repeats)


def bench_cvxpy(seconds: float, repeats: int) -> float | None:
    try:
        import cvxpy as cp
    except ImportError:
        return None
    # The same 1-D CBF-QP as bench_filter: minimize (a - u_bar)^2 s.t. bounds and A_m a <= b_m.
    a = cp.Variable()
    A = cp.Parameter(3)
    b = cp.Parameter(3)
    prob = cp.Problem(cp.Minimize(cp.square(a - 1.0)), [A * a <= b, a >= -5.0, a <= 3.0])
    A.value = np.array([-5.0, 6.0, -12.0])
    b.value = np.array([30.0, 40.0, 200.0])
    return _rate(lambda: prob.solve(), 1, seconds, repeats)


def main(args) -> int:
    s, r = args.seconds, args.repeats
    print(f"machine: {platform.processor() or platform.machine()}, python {platform.python_version()}; median of {r} runs of {s:.1f} s")
    results: dict[str, float] = {}

    def row(label: str, value: float, fmt: str = ",.0f") -> float:
        results[label] = value
        print(f"{label:<58} {value:>14{fmt}}", flush=True)
        return value

    filters = list(dict.fromkeys(getattr(args, "filters", None) or ("adaptive", "backup", "none")))
    f = row("filter calls/s (Python API, M=3)", bench_filter(s, r))
    if "backup" in filters:
        row("filter calls/s (Python API, M=3), mode backup", bench_filter(s, r, "backup"))
    e = row("SafeMerge-v0 single env steps/s (gymnasium.make)", bench_env(s, r))
    for filt in filters:
        for n in (1, 64, 1024, 4096):
            row(f"vector env steps/s, N={n}, filter={filt}", bench_vector(n, filt, s, r))
    if {"adaptive", "backup"} <= set(filters):
        row(
            "ratio vector backup / adaptive (N=4096)",
            results["vector env steps/s, N=4096, filter=backup"] / results["vector env steps/s, N=4096, filter=adaptive"],
            ".2f",
        )
    row("core BatchEnv steps/s, N=4096 (no Gymnasium layer)", bench_core_batch(4096, s, r))
    cp_single, cp_vec = bench_cartpole(s, r)
    row("CartPole-v1 single env steps/s (peer)", cp_single)
    row("CartPoleVectorEnv N=4096 steps/s (peer)", cp_vec)
    row("ratio SafeMerge single / CartPole single", e / cp_single, ".2f")
    for filt in filters:
        row(f"ratio SafeMerge vector ({filt}) / CartPole vector (N=4096)", results[f"vector env steps/s, N=4096, filter={filt}"] / cp_vec, ".2f")
    hw = bench_highway(s, r)
    if hw is not None:
        row("highway-env merge-v0 steps/s (peer; 1 s simulated per step)", hw, ",.1f")
        row("ratio per simulated second, SafeMerge single / highway", e * 0.1 / hw, ",.1f")
        row("ratio per step, SafeMerge single / highway", e / hw, ",.1f")
    else:
        print("highway-env not installed (pip install '.[bench]'): peer skipped")
    cvx = bench_cvxpy(s, r)
    if cvx is not None:
        row("cvxpy CBF-QP solves/s (peer, same 1-D QP)", cvx)
        row("ratio safemerge filter / cvxpy", f / cvx, ",.1f")
    else:
        print("cvxpy not installed (pip install '.[bench]'): peer skipped")
    return 0
