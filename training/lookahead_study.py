"""The look-ahead filter (`backup`) against `adaptive` on SafeMerge-v0: many seeded episodes per
policy, the squeezes that adaptive loses, and large nominal alpha.

    python -m training.lookahead_study --episodes 1000000 --out runs/lookahead
    python -m training.lookahead_study --episodes 20000 --out runs/lookahead_quick

Episode i of a policy is seeded `seed + i` in every mode (the same starts; the random policy's
action stream depends on the chunk size, which is fixed). Prints the tables and writes
`lookahead.json`, `squeezes.csv` and `squeeze.png` into `--out`.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import time
from pathlib import Path

import numpy as np

import safemerge as sm
from safemerge import _core

if not __package__:  # run as a file: import `training` from the repository root
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from safemerge._preflight import refuse_overwrite
from safemerge.cli import HelpFormatter
from training.evaluate import EVAL_SEED, run_episodes
from training.policies import Policy, make_policy
from training.train import positive_int

MODES = ("adaptive", "backup")
#: What a run writes into --out (squeezes.csv and squeeze.png only when adaptive collides).
OUTPUTS = ("lookahead.json", "squeezes.csv", "squeeze.png")
POLICIES = ("random", "constant", "gap")


def random_alpha_policy(seed: int, alpha_range: tuple[float, float]) -> Policy:
    """Uniform actions in [-1, 1]^2 with `action="accel_alpha"`: the agent also sets alpha_bar."""
    rng = np.random.default_rng(seed)
    return Policy(
        f"random_alpha{alpha_range[1]:g}",
        lambda obs: rng.uniform(-1.0, 1.0, (len(obs), 2)).astype(np.float32),
        action="accel_alpha",
        env_kwargs={"alpha_range": alpha_range},
    )


def study_cell(policy_factory, mode: str, episodes: int, seed: int, chunk: int) -> dict:
    """Per-episode flags of `episodes` episodes (seeds seed + i), in chunks of `chunk` envs."""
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
            r = run_episodes(make_policy(policy, s), mode, 1, s)
            row[f"{mode}_min_distance"] = round(float(r["min_distance"][0]), 2)
            row[f"{mode}_collision"] = bool(r["collision"][0])
        rows.append(row)
    return rows


def plot_squeeze(seed: int, policy: str, path: Path) -> None:
    """Distances and u over one squeeze, adaptive against backup."""
    import matplotlib.pyplot as plt

    r_safe = float(sm.load_scenario("random")["filter"]["r_safe"])
    fig, (ax_d, ax_u) = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True)
    styles = {"adaptive": ("tab:green", "-"), "backup": ("tab:purple", "--")}
    for mode, (color, ls) in styles.items():
        pol = make_policy(policy, seed)
        env = sm.MergeEnv("random", *pol.env_configs(mode), seed)
        obs = env.reset(seed)
        t, dist, u, u_nom = [], [], [], []
        for k in range(env.max_episode_steps):
            obs, _, term, trunc, info = env.step(pol(obs[None])[0])
            t.append((k + 1) * env.dt)
            dist.append(info["min_distance"])
            u.append(info["u_safe"])
            u_nom.append(info["u_nominal"])
            if term or trunc:
                break
        ax_d.plot(t, dist, color=color, ls=ls, label=f"{mode}{' (collides)' if info['collision'] else ''}")
        ax_u.plot(t, u, color=color, ls=ls, label=f"u ({mode})")
    ax_u.plot(t, u_nom, color="0.5", ls=":", label="ū (policy)")
    ax_d.axhline(r_safe, color="k", ls="--", lw=1, label="R_safe")
    ax_d.set_ylabel("smallest distance [m]")
    ax_d.set_ylim(0.0, 4.0 * r_safe)
    ax_d.set_title(f"a squeeze: SafeMerge-v0 seed {seed}, policy {policy}")
    ax_d.legend()
    ax_u.set_ylabel("acceleration [m/s²]")
    ax_u.set_xlabel("time [s]")
    ax_u.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=HelpFormatter)
    p.add_argument("--episodes", type=positive_int, default=20000, help="episodes per policy and mode")
    p.add_argument("--seed", type=int, default=EVAL_SEED, help="episode i is seeded seed + i")
    p.add_argument("--chunk", type=positive_int, default=50000, help="envs per Rust batch")
    p.add_argument("--squeezes", type=positive_int, default=24, help="rows of the squeeze table")
    p.add_argument("--out", default="runs/lookahead", help="output folder")
    p.add_argument("--force", action="store_true", help="overwrite earlier results in --out")
    args = p.parse_args(argv)
    out = Path(args.out)
    try:
        refuse_overwrite([out / name for name in OUTPUTS], args.force)
    except FileExistsError as e:
        p.exit(2, f"{p.prog}: error: {e}\n")
    out.mkdir(parents=True, exist_ok=True)

    rows, collided = [], {}
    for policy in POLICIES:
        for mode in MODES:
            cell = study_cell(lambda start, p=policy: make_policy(p, args.seed + start), mode, args.episodes, args.seed, args.chunk)
            rows.append(summary_row(policy, mode, cell))
            if mode == "adaptive":
                collided[policy] = [args.seed + int(i) for i in np.flatnonzero(cell["collision"])]
            print(format_rows(rows[-1:]) if len(rows) == 1 else format_rows(rows[-1:]).splitlines()[-1], flush=True)
    for alpha_hi in (10.0,):
        for mode in MODES:
            cell = study_cell(lambda start: random_alpha_policy(args.seed + start, (0.0, alpha_hi)), mode, args.episodes, args.seed, args.chunk)
            rows.append(summary_row(f"random_alpha0-{alpha_hi:g}", mode, cell))
    print("\n" + format_rows(rows))

    seeds = sorted(set(collided.get("constant", [])))[: args.squeezes]
    table = squeeze_table(seeds, "constant") if seeds else []
    if table:
        with open(out / "squeezes.csv", "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(table[0]))
            w.writeheader()
            w.writerows(table)
        print("\nsqueezes (starts that collide under adaptive, constant policy):")
        print(format_rows(table))
        try:
            plot_squeeze(seeds[0], "constant", out / "squeeze.png")
        except ImportError:
            print("matplotlib missing: no squeeze.png (pip install 'safemerge[plot]')")
    (out / "lookahead.json").write_text(json.dumps({"args": vars(args), "rows": rows, "squeezes": table}, indent=2))
    print(f"\nresults in {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
