"""`safemerge bench`: throughput of the filter, the env and the vector env, with peers when installed.

Every measurement is made first, then timed in rounds: each round runs every measurement once for
about `--seconds` (the order rotates from round to round), so that all rows of one round share
the machine's state. A row prints the median over `--repeats` rounds and the spread (min–max). A
ratio is taken within each round and its median and spread printed the same way, so that an
ordering claim ("A is faster than B") holds when a ratio's whole spread lies on one side of 1.
Rows that compare envs at one N step the same actions (zeros: ū in the middle of its range).
"""

from __future__ import annotations

import atexit
import contextlib
import os
import platform
import shutil
import statistics
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator, Optional

import numpy as np

SIZES = (1, 64, 1024, 4096)
ENVPOOL_SIZES = (1, 64, 1024)
# SafeMerge's step (the scenario's dt) in simulated seconds.
SAFEMERGE_DT = 0.1


@dataclass
class Row:
    """A measurement: `fn()` does `units` units of work (env-steps, filter calls)."""

    label: str
    fn: Callable[[], object]
    units: int


def _timed(fn: Callable[[], object], units: int, seconds: float) -> float:
    """Units per second of `fn` over at least one call and about `seconds`."""
    calls, t0 = 0, time.perf_counter()
    while True:
        fn()
        calls += 1
        dt = time.perf_counter() - t0
        if dt >= seconds:
            return calls * units / dt


def run_rounds(rows: list[Row], seconds: float, repeats: int) -> dict[str, list[float]]:
    """Rates of every row, `repeats` interleaved rounds (one warm-up call per row first)."""
    for r in rows:
        r.fn()
    rates: dict[str, list[float]] = {r.label: [] for r in rows}
    for k in range(repeats):
        shift = k % len(rows)
        for r in rows[shift:] + rows[:shift]:
            rates[r.label].append(_timed(r.fn, r.units, seconds))
    return rates


def spread(xs: list[float]) -> tuple[float, float, float]:
    """(median, min, max)."""
    return statistics.median(xs), min(xs), max(xs)


# --- The measurements: each returns what one call of its row does. -------------------------------


def filter_row(mode: str = "adaptive") -> Row:
    import safemerge as sm

    flt = sm.SafetyFilter(mode=mode)
    ego_pos, ego_vel, ego_dir = np.array([0.0, 0.0]), np.array([20.0, 0.0]), np.array([1.0, 0.0])
    others_pos = np.array([[25.0, -3.0], [-30.0, -5.0], [60.0, 0.0]])
    others_vel = np.array([[18.0, 2.0], [22.0, 1.0], [20.0, 0.0]])
    suffix = "" if mode == "adaptive" else f", mode {mode}"
    return Row(f"filter calls/s (Python API, M=3){suffix}", lambda: flt.filter(ego_pos, ego_vel, ego_dir, others_pos, others_vel, 1.0), 1)


def _single_loop(env, action) -> Callable[[], None]:
    def run():
        for _ in range(100):
            _, _, term, trunc, _ = env.step(action)
            if term or trunc:
                env.reset()

    return run


def single_row(filter: str) -> Row:
    import gymnasium as gym

    env = gym.make("SafeMerge-v0", filter=filter)
    env.reset(seed=0)
    action = np.zeros(env.action_space.shape, dtype=np.float32)
    return Row(f"SafeMerge-v0 single env steps/s (gymnasium.make), filter={filter}", _single_loop(env, action), 100)


def vector_row(n: int, filter: str, info_keys: Optional[tuple[str, ...]] = None) -> Row:
    """The vector env users get: `gymnasium.make_vec` (the peer CartPoleVectorEnv is made the same way)."""
    import gymnasium as gym

    kw = {} if info_keys is None else {"info_keys": info_keys}
    env = gym.make_vec("SafeMerge-v0", num_envs=n, vectorization_mode="vector_entry_point", filter=filter, **kw)
    env.reset(seed=0)
    actions = np.zeros((n, 1), dtype=np.float32)
    label = f"vector env steps/s, N={n}, filter={filter}"
    if info_keys is not None:
        label = f"vector env, info_keys={','.join(info_keys)}: steps/s, N={n}, filter={filter}"
    return Row(label, lambda: env.step(actions), n)


def core_batch_row(n: int, filter: str) -> Row:
    """The Rust batch through the bindings alone, without the Gymnasium layer (info masks), with
    the vector env's actions (float32 zeros)."""
    import safemerge as sm

    env = sm.BatchEnv(n, "random", {"mode": filter}, None, 0, "next_step")
    env.reset(0)
    actions = np.zeros((n, 1), dtype=np.float32)
    return Row(f"core BatchEnv steps/s, N={n}, filter={filter} (no Gymnasium layer)", lambda: env.step(actions), n)


def cartpole_rows() -> list[Row]:
    import gymnasium as gym

    env = gym.make("CartPole-v1")
    env.reset(seed=0)
    venv = gym.make_vec("CartPole-v1", num_envs=4096, vectorization_mode="vector_entry_point")
    venv.reset(seed=0)
    acts = np.zeros(4096, dtype=np.int64)
    return [
        Row("CartPole-v1 single env steps/s (peer)", _single_loop(env, 0), 100),
        Row("CartPoleVectorEnv N=4096 steps/s (peer)", lambda: venv.step(acts), 4096),
    ]


@contextlib.contextmanager
def _matplotlib_config_dir() -> Iterator[None]:
    """MPLCONFIGDIR set while a peer is imported, unless it is set already. EnvPool's import sets
    an unset MPLCONFIGDIR to /tmp/envpool-jumanji-matplotlib and creates that folder, which
    outlives the bench; pointed first at the folder matplotlib uses by default
    ($XDG_CONFIG_HOME/matplotlib, or ~/.config/matplotlib), it creates nothing in the temp dir.
    Where that folder is not writable, a temp folder of our own, removed at exit (as matplotlib
    does with its own fallback). The environment is restored afterwards."""
    if "MPLCONFIGDIR" in os.environ:
        yield
        return
    folder = Path(os.environ.get("XDG_CONFIG_HOME") or Path.home() / ".config") / "matplotlib"
    try:
        folder.mkdir(parents=True, exist_ok=True)
        if not os.access(folder, os.W_OK):
            raise PermissionError(folder)
    except OSError:
        folder = Path(tempfile.mkdtemp(prefix="safemerge-bench-matplotlib-"))
        atexit.register(shutil.rmtree, folder, ignore_errors=True)
    os.environ["MPLCONFIGDIR"] = str(folder)
    try:
        yield
    finally:
        os.environ.pop("MPLCONFIGDIR", None)


def envpool_rows() -> Optional[tuple[list[Row], float]]:
    """EnvPool's C++ highway `Merge-v0` at each N (synchronous: batch_size = num_envs), with the
    meta-action IDLE; and the simulated seconds of one of its steps (1 / policy_frequency)."""
    try:
        with _matplotlib_config_dir():
            import envpool
    except ImportError:
        return None
    rows, step_s = [], None
    for n in ENVPOOL_SIZES:
        env = envpool.make_gymnasium("Merge-v0", num_envs=n, seed=0)
        step_s = 1.0 / env.spec.config.policy_frequency
        env.reset()
        idle = np.ones(n, dtype=np.int32)  # highway-env's DiscreteMetaAction: 1 = IDLE
        rows.append(Row(f"EnvPool Merge-v0 steps/s, N={n} (peer)", lambda env=env, idle=idle: env.step(idle), n))
    return rows, step_s


def highway_row() -> Optional[Row]:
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
    action = np.zeros(env.action_space.shape, dtype=np.float32)
    with warnings.catch_warnings():
        # Gymnasium's checker compares the first two steps, and highway-env's infos share an
        # object between them: that warning is about the peer, so it is taken here, untimed.
        warnings.simplefilter("ignore", UserWarning)
        for _ in range(2):
            env.step(action)
    env.reset(seed=0)

    def run():
        _, _, term, trunc, _ = env.step(action)
        if term or trunc:
            env.reset()

    return Row("highway-env merge-v0 steps/s (peer; 1 s simulated per step)", run, 1)


def cvxpy_row() -> Optional[Row]:
    try:
        import cvxpy as cp
    except ImportError:
        return None
    # The same 1-D CBF-QP as filter_row: minimize (a - u_bar)^2 s.t. bounds and A_m a <= b_m.
    a = cp.Variable()
    A = cp.Parameter(3)
    b = cp.Parameter(3)
    prob = cp.Problem(cp.Minimize(cp.square(a - 1.0)), [A * a <= b, a >= -5.0, a <= 3.0])
    A.value = np.array([-5.0, 6.0, -12.0])
    b.value = np.array([30.0, 40.0, 200.0])
    return Row("cvxpy CBF-QP solves/s (peer, same 1-D QP)", lambda: prob.solve(), 1)


# --- The command. ------------------------------------------------------------------------------


def _fmt(x: float, fmt: str) -> str:
    return format(x, fmt)


def main(args) -> int:
    s, r = args.seconds, args.repeats
    filters = list(dict.fromkeys(getattr(args, "filters", None) or ("adaptive", "backup", "none")))
    rows: list[Row] = [filter_row()]
    if "backup" in filters:
        rows.append(filter_row("backup"))
    rows += [single_row(f) for f in filters]
    rows += [vector_row(n, f) for f in filters for n in SIZES]
    rows += [core_batch_row(n, f) for f in filters for n in (1024, 4096)]
    rows.append(vector_row(4096, filters[0], ("cost", "collision")))
    rows += cartpole_rows()
    skipped = []
    ep = envpool_rows()
    if ep is None:
        skipped.append("envpool")
    else:
        rows += ep[0]
    hw = highway_row()
    skipped += ["highway-env"] if hw is None else []
    rows += [hw] if hw is not None else []
    cvx = cvxpy_row()
    skipped += ["cvxpy"] if cvx is None else []
    rows += [cvx] if cvx is not None else []

    import os

    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cpus, load average {load:.2f}, "
        f"python {platform.python_version()}; {r} interleaved rounds of {s:.2f} s per row: median (min-max)"
    )
    rates = run_rounds(rows, s, r)

    def show(label: str, xs: list[float], fmt: str = ",.0f") -> None:
        m, lo, hi = spread(xs)
        print(f"| {label:<72} | {_fmt(m, fmt):>12} | {_fmt(lo, fmt)}-{_fmt(hi, fmt)} |", flush=True)

    for row in rows:
        show(row.label, rates[row.label])

    def ratio(label: str, num: str, den: str, scale: float = 1.0, fmt: str = ".2f") -> None:
        """The per-round ratio rates[num] / rates[den] (times `scale`)."""
        if num in rates and den in rates:
            show(label, [scale * a / b for a, b in zip(rates[num], rates[den])], fmt)

    single = "SafeMerge-v0 single env steps/s (gymnasium.make), filter={}"
    vec = "vector env steps/s, N={}, filter={}"
    core = "core BatchEnv steps/s, N={}, filter={} (no Gymnasium layer)"
    cp_single, cp_vec = "CartPole-v1 single env steps/s (peer)", "CartPoleVectorEnv N=4096 steps/s (peer)"
    for f in filters:
        ratio(f"ratio SafeMerge single ({f}) / CartPole single", single.format(f), cp_single)
    for f in filters:
        ratio(f"ratio SafeMerge vector ({f}) / CartPole vector (N=4096)", vec.format(4096, f), cp_vec)
    ratio("ratio vector backup / adaptive (N=4096)", vec.format(4096, "backup"), vec.format(4096, "adaptive"))
    for f in filters:
        for n in (1024, 4096):
            ratio(f"ratio vector env / core BatchEnv (N={n}, {f}; < 1: the Gymnasium layer's cost)", vec.format(n, f), core.format(n, f))
    ratio(
        f"ratio vector info_keys=cost,collision / all keys (N=4096, {filters[0]})",
        f"vector env, info_keys=cost,collision: steps/s, N=4096, filter={filters[0]}",
        vec.format(4096, filters[0]),
    )
    if ep is not None:
        step_s = ep[1]
        for f in filters:
            for n in ENVPOOL_SIZES:
                peer = f"EnvPool Merge-v0 steps/s, N={n} (peer)"
                ratio(f"ratio per step, SafeMerge vector ({f}) / EnvPool Merge-v0 (N={n})", vec.format(n, f), peer, fmt=",.1f")
                ratio(
                    f"ratio per simulated second, SafeMerge vector ({f}) / EnvPool (N={n})",
                    vec.format(n, f), peer, SAFEMERGE_DT / step_s, ",.1f",
                )
    if hw is not None:
        f = filters[0]
        ratio(f"ratio per simulated second, SafeMerge single ({f}) / highway", single.format(f), hw.label, SAFEMERGE_DT, ",.1f")
        ratio(f"ratio per step, SafeMerge single ({f}) / highway", single.format(f), hw.label, fmt=",.1f")
    if cvx is not None:
        ratio("ratio safemerge filter / cvxpy", rows[0].label, cvx.label, fmt=",.1f")
    for name in skipped:
        print(f"{name} not installed (pip install 'safemerge[bench]'): peer skipped")
    return 0


# --- Counting instead of timing: `python -m safemerge.bench ROW N STEPS [FILTER] [KEYS]`. -------


def _count_target(which: str, n: int, filter: str, keys: Optional[str]) -> Callable[[], object]:
    """One step of `which` ("vector", "core", "single", "cartpole", "cartpole1") at N = `n`."""
    import gymnasium as gym

    import safemerge  # noqa: F401  (registers the ids)

    if which == "vector":
        kw = {} if keys is None else {"info_keys": tuple(k for k in keys.split(",") if k)}
        return vector_row(n, filter, **kw).fn
    if which == "core":
        return core_batch_row(n, filter).fn
    if which == "single":
        return _single_loop_once(gym.make("SafeMerge-v0", filter=filter), np.zeros(1, np.float32))
    if which == "cartpole":
        venv = gym.make_vec("CartPole-v1", num_envs=n, vectorization_mode="vector_entry_point")
        venv.reset(seed=0)
        acts = np.zeros(n, dtype=np.int64)
        return lambda: venv.step(acts)
    if which == "cartpole1":
        return _single_loop_once(gym.make("CartPole-v1"), 0)
    raise ValueError(f"invalid value for `row`: {which!r} (expected one of vector, core, single, cartpole, cartpole1)")


def _single_loop_once(env, action) -> Callable[[], None]:
    env.reset(seed=0)

    def run():
        _, _, term, trunc, _ = env.step(action)
        if term or trunc:
            env.reset()

    return run


def count_region(argv: list[str]) -> None:
    """Steps a row `STEPS` times between two `os.getppid()` calls, after three warm-up steps, and
    prints the minor page faults per step. Under
    `RAYON_NUM_THREADS=1 valgrind --tool=callgrind --dump-before='os_getppid*' python -m safemerge.bench ...`
    the second dump file (`callgrind.out.PID.2`) holds the instructions of exactly those steps."""
    import os
    import resource

    which, n, steps = argv[0], int(argv[1]), int(argv[2])
    filter = argv[3] if len(argv) > 3 else "adaptive"
    keys = argv[4] if len(argv) > 4 else None
    step = _count_target(which, n, filter, keys)
    for _ in range(3):
        step()
    faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    os.getppid()
    for _ in range(steps):
        step()
    os.getppid()
    faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt - faults
    print(f"{which} N={n} filter={filter} info_keys={keys}: {steps} steps, {faults / steps:.1f} minor page faults per step")


# --- Timings outside the table: `python -m safemerge.bench profile|dictinfo|info-cost|rllib-sample ...`. ---


def profile(argv: list[str]) -> None:
    """`profile N STEPS [FILTER] [KEYS]`: the loop of `profile_env STEPS FILTER N`
    (`rust/core/examples/profile_env.rs`) through `_core.BatchEnv`, its actions and checksum
    included, so that the two print the same checksum and their times per env-step compare the
    Rust batch with and without the bindings on the same work."""
    import safemerge as sm

    n, steps = int(argv[0]), int(argv[1])
    filter = argv[2] if len(argv) > 2 else "adaptive"
    keys = None if len(argv) < 4 else tuple(k for k in argv[3].split(",") if k)
    env = sm.BatchEnv(n, "random", {"mode": filter}, None, 0, "next_step", keys)
    env.reset(0)
    rounds = -(-steps // n)
    i = np.arange(n)
    actions = [((((k + i) * 7) % 11) / 5.0 - 1.0).reshape(n, 1) for k in range(rounds)]
    acc, t0 = 0.0, time.perf_counter()
    for a in actions:
        acc += env.step(a)[1].sum()
    dt = time.perf_counter() - t0
    print(f"{rounds * n} env-steps ({filter}, batch of {n}, info_keys={keys}) through the bindings in {dt:.3f} s: {dt * 1e9 / (rounds * n):.1f} ns/env-step (checksum {acc:.3f})")


# The info keys safemerge.rllib's SafetyMetrics reads, all it needs (tests/test_ray.py checks it).
DICTINFO_KEYS = ("cost", "collision", "success", "filter_active")


def dictinfo(argv: list[str]) -> None:
    """`dictinfo [SECONDS] [ROUNDS]`: µs per step of the vector env alone and wrapped in Gymnasium's
    DictInfoToList (which RLlib's env runner wraps every vector env in), at N = 1, 16 and 256,
    with every info key and with DICTINFO_KEYS; medians of ROUNDS rounds of SECONDS each."""
    import gymnasium as gym
    from gymnasium.wrappers.vector import DictInfoToList

    import safemerge  # noqa: F401  (registers the ids)

    seconds = float(argv[0]) if argv else 0.5
    rounds = int(argv[1]) if len(argv) > 1 else 5

    def us_per_step(env, n: int) -> float:
        env.reset(seed=0)
        a = np.zeros((n, 1), np.float32)
        return 1e6 * n / _timed(lambda: env.step(a), n, seconds)

    print("| N | info keys | vector env, us/step | with DictInfoToList | ratio |\n|---|---|---|---|---|")
    for n in (1, 16, 256):
        for keys in (None, DICTINFO_KEYS):
            kw = {} if keys is None else {"info_keys": keys}
            make = lambda: gym.make_vec("SafeMerge-v0", num_envs=n, vectorization_mode="vector_entry_point", **kw)  # noqa: E731
            plain, wrapped = make(), DictInfoToList(make())
            times = [(us_per_step(plain, n), us_per_step(wrapped, n)) for _ in range(rounds)]
            a, b = statistics.median(t[0] for t in times), statistics.median(t[1] for t in times)
            print(f"| {n} | {'all' if keys is None else ', '.join(keys)} | {a:,.1f} | {b:,.1f} | {b / a:.1f} |")


def info_cost(argv: list[str]) -> None:
    """`info-cost [SECONDS] [ROUNDS] [N ...]`: what RLlib's per-env info conversion costs, the Rust
    vector env stepped alone and wrapped in Gymnasium's DictInfoToList (as RLlib's env runner
    wraps it), every info key, at each N (default 64 1024 4096), for SECONDS each (default 2),
    ROUNDS times (default 2), the sizes interleaved; one line per round and N."""
    import gymnasium as gym
    from gymnasium.wrappers.vector import DictInfoToList

    import safemerge  # noqa: F401  (registers the ids)

    seconds = float(argv[0]) if argv else 2.0
    rounds = int(argv[1]) if len(argv) > 1 else 2
    sizes = [int(n) for n in argv[2:]] or [64, 1024, 4096]

    def seconds_per_step(n: int, wrap: bool) -> float:
        env = gym.make_vec("SafeMerge-v0", num_envs=n, vectorization_mode="vector_entry_point")
        env = DictInfoToList(env) if wrap else env
        actions = np.zeros((n, 1), np.float32)
        env.reset(seed=0)
        for _ in range(5):
            env.step(actions)
        per_step = 1.0 / _timed(lambda: env.step(actions), 1, seconds)
        env.close()
        return per_step

    for r in range(rounds):
        for n in sizes:
            raw, listed = seconds_per_step(n, False), seconds_per_step(n, True)
            print(
                f"run {r + 1} N={n}: step {raw * 1e3:.2f} ms ({n / raw / 1e6:.2f} M env-steps/s), "
                f"with DictInfoToList {listed * 1e3:.2f} ms ({n / listed / 1e6:.2f} M env-steps/s): "
                f"{(listed - raw) / n * 1e6:.2f} µs per env step",
                flush=True,
            )


def rllib_sample(argv: list[str]) -> None:
    """`rllib-sample [SAMPLES]`: ms per `sample()` of an RLlib env runner (`ppo_config` with
    num_env_runners=0: 16 envs x 128 steps), with DICTINFO_KEYS and with every info key, SAMPLES
    timed samples of each in turn. Starts a local Ray in a temporary folder and removes it."""
    import shutil
    import tempfile

    import ray

    from .rllib import ppo_config

    samples = int(argv[0]) if argv else 10
    tmp = tempfile.mkdtemp(prefix="ray", dir="/tmp")  # short: Ray's socket paths must fit 107 bytes
    ray.init(num_cpus=2, _temp_dir=tmp, include_dashboard=False, log_to_driver=False, configure_logging=False)
    try:
        runners = {}
        for label, cfg in (("info_keys=" + ",".join(DICTINFO_KEYS), {"info_keys": DICTINFO_KEYS}), ("every info key", {})):
            algo = ppo_config(env_config=cfg, num_env_runners=0, num_envs_per_runner=16, rollout_fragment_length=128).build_algo()
            algo.env_runner.sample()
            runners[label] = (algo, [])
        for _ in range(samples):
            for algo, times in runners.values():
                t0 = time.perf_counter()
                algo.env_runner.sample()
                times.append(time.perf_counter() - t0)
        for label, (algo, times) in runners.items():
            med, lo, hi = spread(times)
            print(f"{label}: {med * 1e3:.0f} ms per sample of 16 envs x 128 steps ({lo * 1e3:.0f}-{hi * 1e3:.0f}, {samples} samples)")
            algo.stop()
    finally:
        ray.shutdown()
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    import sys

    commands = {"profile": profile, "dictinfo": dictinfo, "info-cost": info_cost, "rllib-sample": rllib_sample}
    command = commands.get(sys.argv[1] if len(sys.argv) > 1 else "", count_region)
    command(sys.argv[2:] if command is not count_region else sys.argv[1:])
