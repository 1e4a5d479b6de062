"""The project's main job (2 CPU cores, a few minutes): train PPO behind the adaptive filter and,
as the contrast, without a filter; evaluate both and the baselines under every filter mode.

    python -m training.main_job            # runs/main
    python -m training.main_job --quick    # smoke version: 4096 timesteps, 20 episodes

Writes OUT/ppo_adaptive/, OUT/ppo_none/ (model.zip, config.json, tb/), OUT/eval/ (eval.csv,
eval.json, bars.png, example.png) and OUT/summary.json (timings and paths).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

if not __package__:  # run as a file (python training/main_job.py): import `training` from the repository root
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from training.evaluate import EVAL_SEED, evaluate, format_table
from training.policies import BASELINES
from training.train import format_timings, positive_int, train


def run(out: str | Path = "runs/main", timesteps: int = 200_000, episodes: int = 500, seed: int = 0, progress_bar: bool = True) -> dict:
    """Train, evaluate, write everything under `out`; returns the summary (also in summary.json)."""
    out = Path(out)
    t0 = time.perf_counter()
    runs = {f: train("ppo", f, timesteps=timesteps, seed=seed, out=out / f"ppo_{f}", progress_bar=progress_bar) for f in ("adaptive", "none")}
    t_train = time.perf_counter() - t0
    models = [r["model"] for r in runs.values()]
    # Held-out starts: the evaluation seeds begin where no training env's first start lies.
    rows = evaluate(BASELINES, models, episodes=episodes, seed=seed + EVAL_SEED, out=out / "eval", example=runs["adaptive"]["model"])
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
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--quick", action="store_true", help="smoke version: 4096 timesteps, 20 episodes")
    p.add_argument("--timesteps", type=positive_int, default=None, help="per training run (default 200000, 4096 with --quick)")
    p.add_argument("--episodes", type=positive_int, default=None, help="per evaluation cell (default 500, 20 with --quick)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-progress", action="store_true", help="disable the progress bars")
    p.add_argument("--out", default="runs/main")
    args = p.parse_args(argv)
    timesteps = args.timesteps if args.timesteps is not None else (4096 if args.quick else 200_000)
    episodes = args.episodes if args.episodes is not None else (20 if args.quick else 500)
    run(args.out, timesteps, episodes, args.seed, progress_bar=not args.no_progress)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
