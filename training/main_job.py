"""The project's main job (2 CPU cores, about 6 minutes): train PPO behind the adaptive filter, PPO
without a filter as the contrast, and PPO-Lagrangian without a filter (the constrained-RL
baseline, cost limit COST_LIMIT of training/train.py); evaluate all three and the baselines
under every filter mode.

    python -m training.main_job            # runs/main
    python -m training.main_job --quick    # smoke version: 4096 timesteps, 20 episodes, runs/main-quick

Writes OUT/ppo_adaptive/, OUT/ppo_none/, OUT/ppo_lag_none/ (model.zip, config.json, tb/),
OUT/eval/ (eval.csv, eval.json, bars.png, example.png), OUT/curves.png (return and episode cost
against steps, a line per training run) and OUT/summary.json (timings, paths, each run's final
episode cost, package versions and the CPU). Refuses to start when any of these files exists
from an earlier run, unless --force.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

if not __package__:  # run as a file (python training/main_job.py): import `training` from the repository root
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from safemerge._preflight import PREFLIGHT_ERRORS, refuse_overwrite
from safemerge.cli import HelpFormatter
from training.evaluate import EVAL_SEED, evaluate, format_table, output_files
from training.policies import BASELINES
from training.train import COST_LIMIT, FINAL_ROLLOUTS, THREADS, format_timings, positive_int, run_files, train, versions

# The training runs: (algorithm, filter), each into OUT/<algorithm>_<filter>.
RUNS = (("ppo", "adaptive"), ("ppo", "none"), ("ppo_lag", "none"))
# Steps per run, the same for every run: PPO-Lagrangian needs about this many to bring its
# episode cost down to the limit (at 200,000 it is still about 4 against 1; docs/experiments.md §8).
TIMESTEPS = 1_000_000


def cpu_model() -> str:
    """The CPU's model name (/proc/cpuinfo on Linux, else what the platform reports)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def rolling_mean(y: np.ndarray, weights: np.ndarray, n: int) -> np.ndarray:
    """At each row, the weighted mean of y over the last n rows (this one included)."""
    wy = np.concatenate([[0.0], np.cumsum(y * weights)])
    w = np.concatenate([[0.0], np.cumsum(weights)])
    i = np.arange(1, len(y) + 1)
    j = np.maximum(i - n, 0)
    return (wy[i] - wy[j]) / (w[i] - w[j])


def plot_curves(configs: dict[str, dict], path: Path, cost_limit: float) -> None:
    """Return and episode cost against training steps, a line per run (its config.json curve)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_r, ax_c) = plt.subplots(1, 2, figsize=(10, 3.6), layout="constrained")
    for (name, cfg), colour in zip(configs.items(), plt.rcParams["axes.prop_cycle"].by_key()["color"]):
        rows = cfg["curve"]
        steps = np.array([r["timesteps"] for r in rows])
        episodes = np.array([r["episodes"] for r in rows], dtype=float)
        for ax, key in ((ax_r, "ep_return"), (ax_c, "ep_cost")):
            y = np.array([r[key] for r in rows])
            ax.plot(steps, y, color=colour, lw=0.5, alpha=0.3)
            ax.plot(steps, rolling_mean(y, episodes, FINAL_ROLLOUTS), color=colour, lw=1.5, label=name)
    ax_c.axhline(cost_limit, color="k", ls="--", lw=0.8, label=f"ppo_lag's cost limit {cost_limit:g}")
    ax_r.set(xlabel="training steps", ylabel="episode return", title="return")
    ax_c.set(xlabel="training steps", ylabel="episode cost (steps below R_safe)", title="cost, as trained (ppo_adaptive behind its filter)")
    ax_r.legend(fontsize=8, loc="lower right")
    ax_c.legend(fontsize=8)
    fig.suptitle(f"training curves: per rollout (faint) and over the last {FINAL_ROLLOUTS} rollouts' episodes", fontsize=10)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run(
    out: str | Path = "runs/main", timesteps: int = TIMESTEPS, episodes: int = 500, seed: int = 0, progress_bar: bool = True,
    threads: int = THREADS, force: bool = False,
) -> dict:
    """Train, evaluate, write everything under `out`; returns the summary (also in summary.json).
    Raises FileExistsError before any work if `out` holds an earlier run's files, unless `force`."""
    out = Path(out)
    folders = {f"{algo}_{f}": out / f"{algo}_{f}" for algo, f in RUNS}
    refuse_overwrite([out / "summary.json", out / "curves.png", *output_files(out / "eval")] + [p for d in folders.values() for p in run_files(d)], force)
    t0 = time.perf_counter()
    runs = {
        name: train(algo, f, timesteps=timesteps, seed=seed, out=folders[name], progress_bar=progress_bar, threads=threads, force=force)
        for (algo, f), name in zip(RUNS, folders)
    }
    t_train = time.perf_counter() - t0
    plot_curves({name: json.loads(Path(r["config"]).read_text()) for name, r in runs.items()}, out / "curves.png", COST_LIMIT)
    models = [r["model"] for r in runs.values()]
    # Held-out starts: the evaluation seeds begin where no training env's first start lies.
    rows = evaluate(BASELINES, models, episodes=episodes, seed=seed + EVAL_SEED, out=out / "eval", example=runs["ppo_adaptive"]["model"], force=force)
    summary = {
        "timesteps": timesteps,
        "episodes": episodes,
        "seed": seed,
        "threads": threads,
        "cost_limit": COST_LIMIT,
        "versions": versions(),
        "cpu": cpu_model(),
        "train": runs,
        "train_s": t_train,
        "eval_s": time.perf_counter() - t0 - t_train,
        "total_s": time.perf_counter() - t0,
        "eval": str(out / "eval" / "eval.json"),
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    print(format_table(rows))
    for name, r in runs.items():
        cost = "-" if r["final_ep_cost"] is None else f"{r['final_ep_cost']:.2f}"  # None: no episode ended
        print(f"\ntraining {name}: {format_timings(r)}; final episode cost {cost}")
    print(f"\ncost limit of ppo_lag: {COST_LIMIT:g}; versions {summary['versions']}; CPU {summary['cpu']}")
    print(f"\ntotal {summary['total_s']:.1f} s: training {t_train:.1f} s, evaluation {summary['eval_s']:.1f} s; results in {out}")
    return summary


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=HelpFormatter)
    p.add_argument("--quick", action="store_true", help="smoke version: 4096 timesteps, 20 episodes, into runs/main-quick")
    p.add_argument("--timesteps", type=positive_int, default=None, help=f"per training run (default: {TIMESTEPS}, 4096 with --quick)")
    p.add_argument("--episodes", type=positive_int, default=None, help="per evaluation cell (default: 500, 20 with --quick)")
    p.add_argument("--seed", type=int, default=0, help="training seed; the evaluation starts from seed + 10000")
    p.add_argument("--threads", type=positive_int, default=THREADS, help="torch CPU threads of the training runs")
    p.add_argument("--no-progress", action="store_true", help="disable the progress bars")
    p.add_argument("--out", default=None, help="results folder (default: runs/main, runs/main-quick with --quick)")
    p.add_argument("--force", action="store_true", help="overwrite an earlier run's files in --out")
    args = p.parse_args(argv)
    timesteps = args.timesteps if args.timesteps is not None else (4096 if args.quick else TIMESTEPS)
    episodes = args.episodes if args.episodes is not None else (20 if args.quick else 500)
    out = args.out if args.out is not None else ("runs/main-quick" if args.quick else "runs/main")
    try:
        run(out, timesteps, episodes, args.seed, progress_bar=not args.no_progress, threads=args.threads, force=args.force)
    except PREFLIGHT_ERRORS as e:
        p.exit(2, f"{p.prog}: error: {e}\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
