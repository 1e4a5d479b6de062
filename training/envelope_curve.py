"""The trade-off of the backup filter's envelope: how hard it assumes the humans may brake,
against ego-responsible collisions, all collisions and success.

    python -m training.envelope_curve --episodes 20000 --out runs/envelope

For every lower bound `lo` of `others_acc_bounds` = [lo, 0] (the filter's assumption; each
human's own bounds are clipped into it), runs the `gap` policy behind `backup` among each kind
of human (training/safety_study.py's cells, seeds seed + i), and plots the rates per 10^6
episodes against |lo|. Writes envelope.json and envelope.png into --out.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

if not __package__:  # run as a file: import `training` from the repository root
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from safemerge._preflight import MissingExtra, refuse_overwrite, require_extra
from safemerge.cli import HelpFormatter, positive_int
from safemerge.experiments.lookahead import print_last_row
from training.safety_study import HUMANS, STUDY_SEED, comma_list, study_cell

BRAKING = (0.0, 2.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0)
OUTPUTS = ("envelope.json", "envelope.png")


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib.pyplot as plt

    fig, (ax_c, ax_s) = plt.subplots(1, 2, figsize=(11, 4.2))
    for human in dict.fromkeys(r["humans"] for r in rows):
        rs = [r for r in rows if r["humans"] == human]
        x = [-r["others_acc_bounds"][0] for r in rs]
        per_m = lambda k: [1e6 * r[k] / r["episodes"] for r in rs]  # noqa: E731
        line = ax_c.plot(x, per_m("ego_responsible"), marker="o", label=f"{human}: ego-responsible")
        ax_c.plot(x, per_m("collisions"), marker=".", ls="--", color=line[0].get_color(), label=f"{human}: all")
        ax_s.plot(x, [r["success_rate"] for r in rs], marker="o", color=line[0].get_color(), label=human)
    ax_c.set_yscale("symlog", linthresh=10)
    ax_c.set_xlabel("braking the filter assumes of every human, |lo| [m/s²]")
    ax_c.set_ylabel("collisions per 10⁶ episodes (gap policy, backup)")
    ax_c.legend(fontsize=7)
    ax_s.set_xlabel("braking the filter assumes of every human, |lo| [m/s²]")
    ax_s.set_ylabel("success rate (gap policy, backup)")
    ax_s.axhline(0.99, color="0.5", ls=":", lw=1)
    ax_s.legend(fontsize=8)
    for ax in (ax_c, ax_s):
        ax.axvline(8.0, color="0.6", lw=1)
        ax.grid(alpha=0.3)
    fig.suptitle("The envelope of the humans' braking: the default (−8 m/s²) at the grey line", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=HelpFormatter)
    p.add_argument("--episodes", type=positive_int, default=20000, help="episodes per point")
    p.add_argument("--seed", type=int, default=STUDY_SEED, help="episode i is seeded seed + i")
    p.add_argument("--humans", type=comma_list(HUMANS), default=["idm_aggressive", "braking", "interactive"], help="kinds of human, comma-separated")
    p.add_argument("--chunk", type=positive_int, default=50000, help="envs per Rust batch")
    p.add_argument("--out", default="runs/envelope", help="output folder")
    p.add_argument("--force", action="store_true", help="overwrite earlier results in --out")
    args = p.parse_args(argv)
    out = Path(args.out)
    try:
        refuse_overwrite([out / name for name in OUTPUTS], args.force)
        require_extra("matplotlib", "plot", "the curve's figure")
    except (FileExistsError, MissingExtra) as e:
        p.exit(2, f"{p.prog}: error: {e}\n")
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for human in args.humans:
        for b in BRAKING:
            rows.append(study_cell(human, "gap", "backup", args.episodes, args.seed, args.chunk, (-b if b else 0.0, 0.0)))
            print_last_row(rows)
    (out / "envelope.json").write_text(json.dumps({"args": vars(args), "rows": rows}, indent=2))
    plot(rows, out / "envelope.png")
    print(f"\nresults in {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
