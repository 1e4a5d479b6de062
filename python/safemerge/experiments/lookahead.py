"""The look-ahead filter (`backup`) against `adaptive` on SafeMerge-v0 (docs/experiments.md,
"The gap policy, and the agent choosing ᾱ" and "Squeezes"): many seeded episodes per baseline
policy, the squeezes that adaptive loses, and a random policy that also chooses a large ᾱ.

    safemerge experiment lookahead --trials 20000 --out runs/lookahead

Episode i of a policy is seeded EVAL_SEED + seed + i (10000 + i at the default --seed 0) in every
mode (the same starts; the random policy's action stream depends on the chunk size, which is
fixed). Prints the tables and writes `lookahead.json`, `squeezes.csv` and `squeeze.png` into --out.
"""

from __future__ import annotations

import csv
import json
import time
from pathlib import Path
from typing import Callable, Optional

import numpy as np

from .. import _core
from .._core import MergeEnv
from ..episodes import EVAL_SEED, run_episodes
from ..policies import Policy, baseline

MODES = ("adaptive", "backup")
#: What a run writes into --out (squeezes.csv and squeeze.png only when adaptive collides).
OUTPUTS = ("lookahead.json", "squeezes.csv", "squeeze.png")
POLICIES = ("random", "constant", "gap")
#: Defaults of the command: episodes per policy and mode, envs per Rust batch, rows of the squeeze table.
EPISODES, CHUNK, SQUEEZES = 20000, 50000, 24


def random_alpha_policy(seed: int, alpha_range: tuple[float, float]) -> Policy:
    """Uniform actions in [-1, 1]^2 with `action="accel_alpha"`: the agent also sets alpha_bar."""
    rng = np.random.default_rng(seed)
    return Policy(
        f"random_alpha{alpha_range[1]:g}",
        lambda obs: rng.uniform(-1.0, 1.0, (len(obs), 2)).astype(np.float32),
        action="accel_alpha",
        env_kwargs={"alpha_range": alpha_range},
    )


def study_cell(policy_factory: Callable[[int], Policy], mode: str, episodes: int, seed: int, chunk: int) -> dict:
    """Per-episode flags of `episodes` episodes (seeds seed + i), in chunks of `chunk` envs
    (`policy_factory(start)`: the policy of the chunk from episode `start` on)."""
    flags = {k: [] for k in ("collision", "violation", "success", "min_distance")}
    du = steps = 0.0
    t0 = time.perf_counter()
    for start in range(0, episodes, chunk):
        n = min(chunk, episodes - start)
        r = run_episodes(policy_factory(start), mode, n, seed + start)
        for k in flags:
            flags[k].append(r[k])
        du += r["abs_du_sum"].sum()
        steps += r["steps"].sum()
    out = {k: np.concatenate(v) for k, v in flags.items()}
    out["mean_abs_du"] = du / steps
    out["wall_s"] = time.perf_counter() - t0
    return out


def summary_row(policy: str, mode: str, cell: dict) -> dict:
    return {
        "policy": policy,
        "filter": mode,
        "episodes": int(len(cell["collision"])),
        "collisions": int(cell["collision"].sum()),
        "below_r_safe": int(cell["violation"].sum()),
        "success_rate": float(cell["success"].mean()),
        "mean_abs_du": float(cell["mean_abs_du"]),
        "wall_s": round(float(cell["wall_s"]), 1),
    }


def format_rows(rows: list[dict]) -> str:
    """The rows as a fixed-width text table (floats with 4 decimals; the first two columns left-aligned)."""
    keys = list(rows[0])
    widths = [max(len(k), *(len(f"{r[k]:.4f}" if isinstance(r[k], float) else str(r[k])) for r in rows)) for k in keys]
    cell = lambda v: f"{v:.4f}" if isinstance(v, float) else str(v)  # noqa: E731
    lines = ["  ".join(k.ljust(w) for k, w in zip(keys, widths)), "  ".join("-" * w for w in widths)]
    lines += ["  ".join(cell(r[k]).rjust(w) if i > 1 else cell(r[k]).ljust(w) for i, (k, w) in enumerate(zip(keys, widths))) for r in rows]
    return "\n".join(lines)


def print_last_row(rows: list[dict]) -> None:
    """Prints the table's newest row as it is measured (the header with the first)."""
    table = format_rows(rows).splitlines()
    print("\n".join(table if len(rows) == 1 else table[-1:]), flush=True)


def squeeze_table(seeds: list[int], policy: str) -> list[dict]:
    """What every filter mode does on starts that collide under adaptive."""
    rows = []
    for s in seeds:
        row = {"seed": s, "policy": policy}
        for mode in _core.FILTER_MODES:
            r = run_episodes(baseline(policy, s), mode, 1, s)
            row[f"{mode}_min_distance"] = round(float(r["min_distance"][0]), 2)
            row[f"{mode}_collision"] = bool(r["collision"][0])
        rows.append(row)
    return rows


def squeeze_traces(seed: int, policy: str, modes=MODES) -> dict:
    """One episode (SafeMerge-v0, start `seed`) of `policy` under each of `modes`: per step the
    time, the smallest distance, u and ū, and whether it collided."""
    traces = {}
    for mode in modes:
        pol = baseline(policy, seed)
        env = MergeEnv("random", *pol.env_configs(mode), seed)
        obs = env.reset(seed)
        tr = {"t": [], "distance": [], "u": [], "u_nominal": [], "collision": False}
        for k in range(env.max_episode_steps):
            obs, _, term, trunc, info = env.step(pol(obs[None])[0])
            tr["t"].append((k + 1) * env.dt)
            tr["distance"].append(info["min_distance"])
            tr["u"].append(info["u_safe"])
            tr["u_nominal"].append(info["u_nominal"])
            if term or trunc:
                tr["collision"] = bool(info["collision"])
                break
        traces[mode] = tr
    return traces


def lookahead(episodes: int = EPISODES, seed: int = 0, chunk: int = CHUNK, squeezes: int = SQUEEZES, report: Optional[Callable[[list], None]] = None) -> dict:
    """The study: {"rows": a summary row per policy and mode, "squeezes": the squeeze table of the
    first `squeezes` starts that collide under adaptive with the constant policy}. Episode i is
    seeded EVAL_SEED + seed + i. `report(rows)` is called after each baseline's row."""
    first = EVAL_SEED + seed
    rows, collided = [], {}
    for policy in POLICIES:
        for mode in MODES:
            cell = study_cell(lambda start, p=policy: baseline(p, first + start), mode, episodes, first, chunk)
            rows.append(summary_row(policy, mode, cell))
            if mode == "adaptive":
                collided[policy] = [first + int(i) for i in np.flatnonzero(cell["collision"])]
            if report is not None:
                report(rows)
    for alpha_hi in (10.0,):
        for mode in MODES:
            cell = study_cell(lambda start: random_alpha_policy(first + start, (0.0, alpha_hi)), mode, episodes, first, chunk)
            rows.append(summary_row(f"random_alpha0-{alpha_hi:g}", mode, cell))
    seeds = sorted(set(collided.get("constant", [])))[:squeezes]
    return {"rows": rows, "squeezes": squeeze_table(seeds, "constant") if seeds else []}


def run(args) -> None:
    """`safemerge experiment lookahead`: --trials episodes per policy and mode (default 20000),
    --chunk, --squeezes; with --out, the files of OUTPUTS there."""
    from .figures import plot_squeeze

    episodes = EPISODES if args.trials is None else args.trials
    chunk, squeezes = getattr(args, "chunk", CHUNK), getattr(args, "squeezes", SQUEEZES)
    print(f"\n## lookahead: backup against adaptive, {episodes} episodes per policy and mode, seeds {EVAL_SEED + args.seed} + i\n", flush=True)
    res = lookahead(episodes, args.seed, chunk, squeezes, report=print_last_row)
    rows, table = res["rows"], res["squeezes"]
    print("\n" + format_rows(rows))
    if table:
        print("\nsqueezes (starts that collide under adaptive, constant policy):")
        print(format_rows(table))
    if not args.out:
        return
    out = Path(args.out)
    if table:
        with open(out / "squeezes.csv", "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(table[0]))
            w.writeheader()
            w.writerows(table)
        seed = table[0]["seed"]
        print(f"figure: {plot_squeeze(squeeze_traces(seed, 'constant'), seed, 'constant', out / 'squeeze.png')}")
    # The arguments of the run as training/lookahead_study.py recorded them (seed: the first start's).
    recorded = {"episodes": episodes, "seed": EVAL_SEED + args.seed, "chunk": chunk, "squeezes": squeezes, "out": args.out, "force": bool(getattr(args, "force", False))}
    (out / "lookahead.json").write_text(json.dumps({"args": recorded, "rows": rows, "squeezes": table}, indent=2))
    print(f"results in {out}")
