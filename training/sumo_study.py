"""SafeMerge-SUMO-v0's table: baselines x filter modes, seeded episodes, and the step's cost against
SafeMerge-v0 in the same run (docs/sumo.md, "Measured").

    python training/sumo_study.py --episodes 200 --rust --workers 1 --out runs/sumo_study_200.json

Episode k of every cell is reset with seed k (`--seed`). One worker process per cell at a time
(libsumo runs one simulation per process); with `--ray [ADDRESS]` each cell (and the step-cost
measurement) is a Ray task instead, on a local Ray or a cluster, the same rows bit for bit.
`training/evaluate.py --env SafeMerge-SUMO-v0` runs the evaluation's matrix and files; this adds
the collision split, the failed merges, SUMO's own collision reports, the step's cost and
make_vec's throughput.

    python training/sumo_study.py --episodes 10000 --rust --ray HOST:PORT --out runs/sumo_study_1e4.json
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing as mp
import sys
import time
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

if not __package__:  # run as a file: import `training` from the repository root
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

POLICIES = ("random", "constant", "gap")
MODES = ("none", "adaptive", "backup")
SUMO = "SafeMerge-SUMO-v0"


def run_cell(env_id: str, policy: str, mode: str, episodes: int, seed: int = 0, sumo_keywords: Optional[dict] = None) -> dict:
    """`episodes` episodes (episode k seeded seed + k) of baseline `policy` behind filter `mode` in
    `env_id`: the evaluation's metrics (`safemerge.episodes.cell_metrics`) plus the collision
    split and, in SUMO, the failed merges and SUMO's own collision reports. `sumo_keywords`:
    SafeMerge-SUMO-v0's keywords (e.g. `collision_distance`, `safe_set`)."""
    import safemerge
    from safemerge.episodes import EGO_RESPONSIBLE, cell_metrics, run_episodes, run_sumo_episodes
    from safemerge.policies import baseline

    pol = baseline(policy, seed=seed)
    r = run_sumo_episodes(pol, mode, episodes, seed, **(sumo_keywords or {})) if env_id == SUMO else run_episodes(pol, mode, episodes, seed)
    row = {"env": env_id, **cell_metrics(policy, mode, r)}
    # The set as the filter resolved it (its default radii included); SafeMerge-v0's cells keep the circle.
    shape = {k: v for k, v in (sumo_keywords or {}).items() if k in ("safe_set", "safe_radii")} if env_id == SUMO else {}
    cfg = safemerge.SafetyFilter(**shape).config
    row["safe_set"], row["safe_radii"] = cfg["safe_set"], list(cfg["safe_radii"])
    row["ahead"] = float((r["collision_kind"] == EGO_RESPONSIBLE).mean())
    row["other"] = float((r["collision"] & (r["collision_kind"] != EGO_RESPONSIBLE)).mean())
    row["failed_merge"] = float(r["failed_merge"].mean()) if "failed_merge" in r else float("nan")
    row["sumo_collision"] = float(r["sumo_collision"].mean()) if "sumo_collision" in r else float("nan")
    rest = row["collision_rate"] + row["success_rate"] + (0.0 if math.isnan(row["failed_merge"]) else row["failed_merge"])
    row["truncated"] = max(0.0, 1.0 - rest)  # the episodes the time limit ended
    return row


def step_cost(steps: int = 3000) -> dict:
    """The mean step of SafeMerge-SUMO-v0 and of SafeMerge-v0 (both gym.make, filter adaptive,
    random actions, resets included in neither), in this process."""
    import gymnasium as gym

    import safemerge  # noqa: F401

    out = {}
    for env_id in ("SafeMerge-SUMO-v0", "SafeMerge-v0"):
        env = gym.make(env_id, filter="adaptive")
        rng = np.random.default_rng(0)
        env.reset(seed=0)
        total, n = 0.0, 0
        while n < steps:
            a = rng.uniform(-1, 1, (1,)).astype(np.float32)
            t = time.perf_counter()
            _, _, te, tr, _ = env.step(a)
            total += time.perf_counter() - t
            n += 1
            if te or tr:
                env.reset(seed=n)
        env.close()
        out[env_id] = total / n * 1e6
    return out


def vec_throughput(num_envs: int, steps: int = 500) -> float:
    """Env steps per second of gym.make_vec("SafeMerge-SUMO-v0", num_envs=N) (autoresets included)."""
    import gymnasium as gym

    import safemerge  # noqa: F401

    envs = gym.make_vec("SafeMerge-SUMO-v0", num_envs=num_envs)
    envs.reset(seed=0)
    t = time.perf_counter()
    for _ in range(steps):
        envs.step(envs.action_space.sample())
    rate = steps * num_envs / (time.perf_counter() - t)
    envs.close()
    return rate


def _shape_label(row: dict) -> str:
    """' (ellipse 8/2.5)' for a filtered row with the ellipse; '' for the circle or no filter."""
    if row["safe_set"] == "circle" or row["filter"] == "none":
        return ""
    return f" ({row['safe_set']} {'/'.join(f'{r:g}' for r in row['safe_radii'])})"


def table(rows: list) -> str:
    """The rows as a Markdown table (shares of episodes; time to merge over the successful ones)."""
    lines = [
        "| env | policy | filter | collisions: ego ahead / other | below R_safe | success | stopped at lane end | time limit | time to merge (s) | mean abs(u - u_bar) (m/s²) | SUMO-reported ego collisions |",
        "|" + "---|" * 11,
    ]

    def pct(x):
        return "-" if math.isnan(x) else f"{100.0 * x:.1f} %"

    for r in rows:
        ttm = "-" if math.isnan(r["time_to_pass_s"]) else f"{r['time_to_pass_s']:.1f}"
        lines.append(
            f"| {r['env']} | {r['policy']} | {r['filter']}{_shape_label(r)} | {pct(r['ahead'])} / {pct(r['other'])} | {pct(r['violation_rate'])} | {pct(r['success_rate'])} | "
            f"{pct(r['failed_merge'])} | {pct(r['truncated'])} | {ttm} | {r['mean_abs_du']:.3f} | {pct(r['sumo_collision'])} |"
        )
    return "\n".join(lines)


def run_cells(cells: Sequence[tuple], cost_steps: int, workers: int, ray: Optional[str] = None) -> tuple[list, dict]:
    """Every cell (`run_cell`'s arguments) and, unless `cost_steps` is 0, the step's cost: in
    `workers` fresh processes, one per cell, or with `ray` (an address, "" for $RAY_ADDRESS or a
    local Ray) one Ray task per cell, with a progress bar. A cell runs whole in one process
    either way (a Ray worker may run several cells one after another; each builds its env and
    policy afresh, so nothing of one carries into the next), so its row is the same."""
    if ray is not None:
        from safemerge import scale
        from safemerge.experiments.studies import _Progress
        from training.ray_eval import RUNTIME_ENV

        scale.connect(ray or None, runtime_env=RUNTIME_ENV)
        bar = _Progress(sum(c[3] for c in cells), "sumo_study")
        try:
            rows = scale.run_tasks(run_cell, cells, progress=bar, weights=[c[3] for c in cells])
        finally:
            bar.close()
        cost = scale.run_tasks(step_cost, [(cost_steps,)])[0] if cost_steps else {}
        return rows, cost
    ctx = mp.get_context("spawn")
    with ctx.Pool(workers, maxtasksperchild=1) as pool:
        # One cell per task: cells differ in length several times over, and chunks of them
        # would leave a worker idle while another runs its chunk's last cells.
        rows = pool.starmap(run_cell, cells, chunksize=1)
        cost = pool.apply(step_cost, (cost_steps,)) if cost_steps else {}
    return rows, cost


def main(argv: Optional[Sequence[str]] = None) -> list:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=200, help="episodes per cell (the issue asks for 10^4)")
    p.add_argument("--seed", type=int, default=0, help="episode k of every cell is seeded seed + k")
    p.add_argument("--rust", action="store_true", help="add the same cells in SafeMerge-v0 (Rust), the same seeds")
    p.add_argument("--workers", type=int, default=2, help="worker processes (one simulation each)")
    p.add_argument(
        "--ray", nargs="?", const="", default=None, metavar="ADDRESS",
        help="run each cell as a Ray task instead of in --workers processes, the same rows (ADDRESS: a cluster; none: $RAY_ADDRESS or a local Ray)",
    )
    p.add_argument("--policies", default=",".join(POLICIES))
    p.add_argument("--modes", default=",".join(MODES))
    p.add_argument("--cost-steps", type=int, default=3000, help="steps of the step-cost measurement (0: skip)")
    p.add_argument("--vec", default="2,4", help="make_vec sizes whose throughput to measure ('' to skip)")
    p.add_argument(
        "--collision-distance", type=float, default=None,
        help="SafeMerge-SUMO-v0's collision_distance: a collision is two centres closer than this (5: the Rust env's check) instead of two bodies overlapping",
    )
    p.add_argument(
        "--safe-set", default="circle", choices=("circle", "ellipse"),
        help="the filter's safe set in SafeMerge-SUMO-v0 (`safe_set`; the ellipse with the default safe_radii [8, 2.5]; not with mode backup, whose look-ahead checks circles)",
    )
    p.add_argument("--safe-radii", type=float, nargs=2, default=None, metavar=("R_LON", "R_LAT"), help="the ellipse's radii (`safe_radii`; default [8, 2.5])")
    p.add_argument("--out", type=Path, default=None, help="a JSON file for the rows and measurements")
    a = p.parse_args(argv)
    if a.safe_set != "circle" and "backup" in a.modes.split(","):
        p.error("--safe-set ellipse: mode backup checks circles; pass --modes none,adaptive")
    envs = [SUMO] + (["SafeMerge-v0"] if a.rust else [])
    sumo_keywords = {"collision_distance": a.collision_distance, "safe_set": a.safe_set}
    if a.safe_radii is not None:
        sumo_keywords["safe_radii"] = tuple(a.safe_radii)
    cells = [(env, pol, mode, a.episodes, a.seed, sumo_keywords if env == SUMO else None) for env in envs for pol in a.policies.split(",") for mode in a.modes.split(",")]
    rows, cost = run_cells(cells, a.cost_steps, a.workers, a.ray)
    vec = {int(n): vec_throughput(int(n)) for n in a.vec.split(",") if n}
    print(table(rows))
    for env_id, us in cost.items():
        print(f"step of {env_id}: {us:.1f} us")
    for n, rate in vec.items():
        print(f"make_vec N={n}: {rate:.0f} env steps/s")
    if a.out is not None:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        clean = [{k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in r.items()} for r in rows]
        a.out.write_text(json.dumps({"rows": clean, "step_us": cost, "vec_steps_per_s": vec, "collision_distance": a.collision_distance, "safe_set": a.safe_set, "safe_radii": a.safe_radii}, indent=1))
    return rows


if __name__ == "__main__":
    main()
