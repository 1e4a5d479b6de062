"""Studies on Ray: a trial (or episode) range split into Ray tasks, each running the Rust batch.

Trial i of a study depends only on (seed, i), so every task runs its own range
(`_core.validity_study(..., first=...)`). Results are keyed by their range and put together in
range order: integer counts are summed, the two extremes (`min_distance`, `max_alpha`) are
min / max, and per-trial columns are concatenated, so a run on Ray is bit-identical to the local
run with the same seed whatever the split. A task whose worker dies is retried by Ray
(`max_retries`); a range is kept once, so no trial is lost or counted twice.

    import safemerge.scale as scale
    scale.connect("auto")                    # or None: a local Ray (or $RAY_ADDRESS)
    out = scale.validity_study(scenario, 10**8, seed=0)
"""

from __future__ import annotations

import math
import os
import socket
from typing import Any, Callable, Optional, Sequence

import numpy as np

from . import _core

#: Tasks per CPU of the cluster (several, so that the load balances and the progress bar moves).
TASKS_PER_CPU = 4
#: Trials per task at most (a task's rows stay small enough to ship: about 100 MB of columns).
MAX_TASK_TRIALS = 1_000_000
#: Seconds to wait for a TCP connection to a cluster before giving up.
CONNECT_TIMEOUT_S = 5.0
#: Each task runs its Rust batch on one thread: Ray places one task per CPU it was given.
TASK_ENV = {"RAYON_NUM_THREADS": "1"}


def _ray():
    try:
        import ray
    except ImportError as e:  # pragma: no cover - the extra is missing
        raise ImportError("Ray is not installed: pip install 'safemerge[rllib]' (or pip install 'ray[default]')") from e
    return ray


def _host_port(address: str) -> Optional[tuple[str, int]]:
    """(host, port) of a `host:port` or `ray://host:port` address; None for 'auto' / 'local'."""
    if address in ("auto", "local"):
        return None
    rest = address.split("://", 1)[-1]
    host, sep, port = rest.rpartition(":")
    if not sep or not port.isdigit() or not host:
        raise ValueError(f"invalid Ray address {address!r} (expected host:port, ray://host:port, 'auto' or 'local')")
    return host, int(port)


def connect(address: Optional[str] = None, *, num_cpus: Optional[int] = None, runtime_env: Optional[dict] = None, timeout_s: float = CONNECT_TIMEOUT_S) -> None:
    """Connect this process to Ray unless it already is: `address` a cluster (`host:port`,
    `ray://host:port`, `auto`), or None / "" for `$RAY_ADDRESS` when it is set, else a new local
    Ray (`num_cpus` CPUs). An address nobody answers at fails within `timeout_s` with a
    ConnectionError naming it, before Ray's own (much longer) retries."""
    ray = _ray()
    if ray.is_initialized():
        return
    address = address or os.environ.get("RAY_ADDRESS") or None
    hp = _host_port(address) if address else None
    if hp is not None:
        try:
            socket.create_connection(hp, timeout=timeout_s).close()
        except OSError as e:
            raise ConnectionError(f"cannot reach the Ray cluster at {address!r}: {e} (start one with `ray start --head`, or omit the address for a local Ray)") from None
    ray.init(address=address, num_cpus=num_cpus if address is None else None, runtime_env=runtime_env, log_to_driver=False, include_dashboard=False, configure_logging=False)


def cluster_cpus() -> int:
    return max(1, int(_ray().cluster_resources().get("CPU", 1)))


def split(total: int, tasks: int) -> list[tuple[int, int]]:
    """`total` items as at most `tasks` contiguous (first, count) ranges, the first ones one longer."""
    if total < 0 or tasks < 1:
        raise ValueError(f"invalid split: {total} items into {tasks} tasks (expected total >= 0, tasks >= 1)")
    tasks = min(tasks, max(total, 1))
    q, r = divmod(total, tasks)
    out, first = [], 0
    for t in range(tasks):
        n = q + (t < r)
        out.append((first, n))
        first += n
    return out


def default_tasks(total: int) -> int:
    """TASKS_PER_CPU tasks per CPU of the cluster, more when a task would exceed MAX_TASK_TRIALS."""
    return max(TASKS_PER_CPU * cluster_cpus(), math.ceil(total / MAX_TASK_TRIALS))


def run_tasks(
    fn: Callable[..., Any],
    calls: Sequence[tuple],
    shared: tuple = (),
    progress: Optional[Callable[[int], Any]] = None,
    weights: Optional[Sequence[int]] = None,
    max_retries: int = 3,
    runtime_env: Optional[dict] = None,
) -> list[Any]:
    """fn(*shared, *call) for every call on Ray, one task each (`shared` is shipped once); the
    results in the order of `calls`, each kept once. A task whose worker process dies is run
    again (up to `max_retries` times); an exception raised by `fn` is not retried and is raised
    here. `progress(weights[i])` (default 1) as call i finishes."""
    ray = _ray()
    env = dict(runtime_env or {})
    env["env_vars"] = {**TASK_ENV, **env.get("env_vars", {})}
    task = ray.remote(fn).options(num_cpus=1, max_retries=max_retries, retry_exceptions=False, runtime_env=env)
    refs = [ray.put(a) for a in shared]
    pending = {task.remote(*refs, *call): i for i, call in enumerate(calls)}
    results: dict[int, Any] = {}
    try:
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1, timeout=0.5)
            for ref in done:
                i = pending.pop(ref)
                results[i] = ray.get(ref)
                if progress is not None:
                    progress(1 if weights is None else weights[i])
    except BaseException:
        for ref in pending:
            ray.cancel(ref, force=True)
        raise
    return [results[i] for i in range(len(calls))]


# ---------------------------------------------------------------------------------------------
# The validity study


def _validity_range(scenario: dict, options: dict, first: int, count: int) -> dict:
    out = _core.validity_study(scenario, count, first=first, **options["study"])
    keep = None if options["columns"] else ("min_distance",)
    return {"summary": out["summary"], "columns": {k: v for k, v in out["columns"].items() if keep is None or k in keep}}


#: How a summary field of two ranges combines; every other field is an integer count and adds up.
EXTREMES = {"min_distance": min, "max_alpha": max}


def merge_summaries(parts: Sequence[dict]) -> dict:
    """The summary of the union of disjoint trial ranges: counts add up exactly, the extremes are
    min / max; a float field without a rule is an error (a float sum would depend on the split)."""
    out = dict(parts[0])
    for part in parts[1:]:
        if part.keys() != out.keys():
            raise ValueError(f"summaries with different fields: {sorted(out)} and {sorted(part)}")
        for k, v in part.items():
            if k in EXTREMES:
                out[k] = EXTREMES[k](out[k], v)
            elif isinstance(v, (int, np.integer)) and not isinstance(v, bool):
                out[k] += v
            else:
                raise TypeError(f"no split-independent rule to merge summary field {k!r} ({type(v).__name__})")
    return out


def validity_study(
    scenario: dict,
    trials: int,
    seed: int = 0,
    alpha_range: tuple = (0.1, 1.0),
    u_nominal_range: Optional[tuple] = None,
    chunk: int = 500,
    progress: Optional[Callable[[int], Any]] = None,
    columns: bool = True,
    tasks: Optional[int] = None,
    fn: Callable[..., dict] = _validity_range,
) -> dict:
    """`_core.validity_study` on Ray (connect first): the same {"summary", "columns"}, bit for
    bit, whatever `tasks` (default `default_tasks(trials)`). With `columns=False` only the
    `min_distance` column comes back (8 bytes a trial instead of about 150). `fn` runs one range
    (tests wrap it)."""
    study = {"seed": seed, "alpha_range": tuple(alpha_range), "u_nominal_range": u_nominal_range, "chunk": chunk}
    _core.validity_study(scenario, 0, **study)  # a bad scenario or option fails here, before any task
    if trials == 0:
        return _core.validity_study(scenario, 0, **study)
    ranges = split(trials, tasks or default_tasks(trials))
    parts = run_tasks(fn, ranges, (scenario, {"study": study, "columns": columns}), progress, [n for _, n in ranges])
    cols = {k: np.concatenate([p["columns"][k] for p in parts]) for k in parts[0]["columns"]}
    return {"summary": merge_summaries([p["summary"] for p in parts]), "columns": cols}
