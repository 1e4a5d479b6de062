"""The project's main job (2 CPU cores, a few minutes): train PPO behind the adaptive filter and,
as the contrast, without a filter; evaluate both and the baselines under every filter mode.

    python -m training.main_job            # runs/main
    python -m training.main_job --quick    # smoke version: 4096 timesteps, 20 episodes, runs/main-quick

Writes OUT/ppo_adaptive/, OUT/ppo_none/ (model.zip, config.json, tb/), OUT/eval/ (eval.csv,
eval.json, bars.png, example.png) and OUT/summary.json (timings and paths). Refuses to start
when any of these files exists from an earlier run, unless --force.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

if not __package__:  # run as a file (python training/main_job.py): import `training` from the repository root
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from safemerge._preflight import PREFLIGHT_ERRORS, refuse_overwrite
from safemerge.cli import HelpFormatter
from training.evaluate import EVAL_SEED, evaluate, format_table, output_files
from training.policies import BASELINES
from training.train import THREADS, format_timings, positive_int, run_files, train

FILTERS = ("adaptive", "none")


def run(
    out: str | Path = "runs/main", timesteps: int = 200_000, episodes: int = 500, seed: int = 0, progress_bar: bool = True,
    threads: int = THREADS, force: bool = False,
) -> dict:
    """Train, evaluate, write everything under `out`; returns the summary (also in summary.json).
    Raises FileExistsError before any work if `out` holds an earlier run's files, unless `force`."""
    out = Path(out)
    refuse_overwrite([out / "summary.json", *output_files(out / "eval")] + [p for f in FILTERS for p in run_files(out / f"ppo_{f}")], force)
    t0 = time.perf_counter()
    runs = {
        f: train("ppo", f, timesteps=timesteps, seed=seed, out=out / f"ppo_{f}", progress_bar=progress_bar, threads=threads, force=force)
        for f in FILTERS
    }
    t_train = time.perf_counter() - t0
    models = [r["model"] for r in runs.values()]
    # Held-out starts: the evaluation seeds begin where no training env's first start lies.
    rows = evaluate(BASELINES, models, episodes=episodes, seed=seed + EVAL_SEED, out=out / "eval", example=runs["adaptive"]["model"], force=force)
    summary = {
        "timesteps": timesteps,
        "episodes": episodes,
        "seed": seed,
        "train": runs,
        "train_s": t_train,
        "eval_s": time.perf_counter() - t0 - t_train,
        "total_s": time.perf_counter() - t0,
        "eval": str(out / "eval" / "eval.json"),
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    print(format_table(rows))
    for name, r in runs.items():
        print(f"\ntraining ppo_{name}: {format_timings(r)}")
    print(f"\ntotal {summary['total_s']:.1f} s: training {t_train:.1f} s, evaluation {summary['eval_s']:.1f} s; results in {out}")
    return summary


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=HelpFormatter)
    p.add_argument("--quick", action="store_true", help="smoke version: 4096 timesteps, 20 episodes, into runs/main-quick")
    p.add_argument("--timesteps", type=positive_int, default=None, help="per training run (default: 200000, 4096 with --quick)")
    p.add_argument("--episodes", type=positive_int, default=None, help="per evaluation cell (default: 500, 20 with --quick)")
    p.add_argument("--seed", type=int, default=0, help="training seed; the evaluation starts from seed + 10000")
    p.add_argument("--threads", type=positive_int, default=THREADS, help="torch CPU threads of the training runs")
    p.add_argument("--no-progress", action="store_true", help="disable the progress bars")
    p.add_argument("--out", default=None, help="results folder (default: runs/main, runs/main-quick with --quick)")
    p.add_argument("--force", action="store_true", help="overwrite an earlier run's files in --out")
    args = p.parse_args(argv)
    timesteps = args.timesteps if args.timesteps is not None else (4096 if args.quick else 200_000)
    episodes = args.episodes if args.episodes is not None else (20 if args.quick else 500)
    out = args.out if args.out is not None else ("runs/main-quick" if args.quick else "runs/main")
    try:
        run(out, timesteps, episodes, args.seed, progress_bar=not args.no_progress, threads=args.threads, force=args.force)
    except PREFLIGHT_ERRORS as e:
        p.exit(2, f"{p.prog}: error: {e}\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
