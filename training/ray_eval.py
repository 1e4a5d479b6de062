"""training/evaluate.py --ray: each cell's episodes split into ranges, one Ray task per range.

Env i of a cell starts from seed + i whatever range it runs in; the random policy draws the rows
of its range from the whole batch's stream (`random_policy(window=...)`), and every outcome is
per episode (`run_episodes`), concatenated in range order before the metrics are taken. So the
table is bit-identical to the local run whatever the split. A model path must be readable by the
workers (one machine, or a shared file system).

SafeMerge-SUMO-v0's cells are not split: libsumo runs one simulation per process and the random
policy's stream runs through a cell's episodes in order, so each cell is one task, run as the
local matrix runs it (`evaluate.run_cell`), and its row is the local one bit for bit.
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from safemerge import scale
from safemerge.episodes import cell_metrics, run_episodes, run_sumo_episodes
from training.policies import make_policy

#: The job's runtime_env (`scale.connect(..., runtime_env=RUNTIME_ENV)`): the workers import
#: `training` from a copy Ray ships to them (it is not part of the wheel).
RUNTIME_ENV = {"py_modules": [str(Path(__file__).resolve().parent)]}


def episodes_range(spec: str, filter_mode: str, episodes: int, seed: int, scenario: str, first: int, count: int) -> dict:
    """Episodes first..first + count of a cell of `episodes` (a Ray task)."""
    policy = make_policy(spec, seed, scenario, window=(episodes, first, count))
    return run_episodes(policy, filter_mode, count, seed + first, scenario)


def sumo_cell(spec: str, name: str, filter_mode: str, episodes: int, seed: int, sumo_keywords: dict) -> dict:
    """One SafeMerge-SUMO-v0 cell as `training/evaluate.py` runs it locally: a fresh policy, the
    cell's episodes in order in this process (a Ray task)."""
    policy = make_policy(spec, seed)
    return cell_metrics(name, filter_mode, run_sumo_episodes(policy, filter_mode, episodes, seed, **sumo_keywords))


def ray_sumo_rows(specs: Sequence[str], names: Sequence[str], filters: Sequence[str], episodes: int, seed: int, sumo_keywords: Optional[dict] = None, progress: bool = True) -> list[dict]:
    """The SafeMerge-SUMO-v0 matrix on Ray (connect first, with RUNTIME_ENV), one task per cell:
    the rows of `evaluate`, bit for bit."""
    from safemerge.experiments.studies import _Progress

    specs = [str(Path(s).resolve()) if Path(s).exists() else s for s in specs]
    calls = [(s, n, f, episodes, seed, dict(sumo_keywords or {})) for s, n in zip(specs, names) for f in filters]
    bar = _Progress(episodes * len(calls), "evaluate") if progress else None
    try:
        return scale.run_tasks(sumo_cell, calls, progress=bar, weights=[episodes] * len(calls))
    finally:
        if bar is not None:
            bar.close()


def ray_rows(specs: Sequence[str], names: Sequence[str], filters: Sequence[str], episodes: int, seed: int, scenario: str = "random", tasks: Optional[int] = None, progress: bool = True) -> list[dict]:
    """The evaluation matrix on Ray (connect first, with RUNTIME_ENV): the rows of `evaluate`, bit for bit."""
    from safemerge.experiments.studies import _Progress

    specs = [str(Path(s).resolve()) if Path(s).exists() else s for s in specs]
    cells = [(s, n, f) for s, n in zip(specs, names) for f in filters]
    ranges = scale.split(episodes, tasks or max(1, scale.default_tasks(episodes * len(cells)) // len(cells)))
    calls = [(s, f, episodes, seed, scenario, first, count) for s, _, f in cells for first, count in ranges]
    bar = _Progress(episodes * len(cells), "evaluate") if progress else None
    try:
        parts = scale.run_tasks(episodes_range, calls, progress=bar, weights=[c[-1] for c in calls])
    finally:
        if bar is not None:
            bar.close()
    rows = []
    for k, (_, name, f) in enumerate(cells):
        cell = parts[k * len(ranges) : (k + 1) * len(ranges)]
        joined = {key: np.concatenate([p[key] for p in cell]) for key in cell[0]}
        rows.append(cell_metrics(name, f, joined, scenario))
    return rows
