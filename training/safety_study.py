"""Safety with humans who react: seeded episodes per kind of human, policy and filter mode.

    python -m training.safety_study --episodes 1000000 --out runs/safety
    python -m training.safety_study --episodes 20000 --policies random,gap --out runs/safety_quick

Humans are scenarios that share SafeMerge-v0's starts (docs/design.md, "Drivers"): `constant`
(SafeMerge-v0 itself), `idm`, `idm_aggressive`, `braking` (IDM humans with hard-braking events)
and `interactive` (SafeMerge-Interactive-v0's mixed population). Policies: `random`, `constant`
(u_bar = 0), `full` (full throttle), `gap` and any trained model (a model.zip or run folder;
`ppo` is the main job's PPO trained behind the filter, runs/main/ppo_adaptive). Episode i of a
cell is seeded seed + i, the same starts in every mode. Each row counts collisions by kind
(ego-responsible: the ego hit a vehicle ahead on its path; the rest: hit from behind, merge or
side contacts), collisions after a valid plan, episodes below R_safe, success and mean |u - u_bar|.
Writes safety.json and safety.csv into --out.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from safemerge import _core

if not __package__:  # run as a file: import `training` from the repository root
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from safemerge._preflight import refuse_overwrite
from safemerge.cli import HelpFormatter, positive_int
from safemerge.experiments.lookahead import print_last_row
from safemerge.episodes import EGO_RESPONSIBLE, run_episodes
from training.policies import make_policy

#: The kinds of human, by the scenario that draws them.
HUMANS = {
    "constant": "random",
    "idm": "idm",
    "idm_aggressive": "idm_aggressive",
    "braking": "braking",
    "interactive": "interactive",
}
POLICIES = ("random", "constant", "full", "gap", "ppo")
#: `ppo`: the main job's PPO trained behind the adaptive filter.
PPO = "runs/main/ppo_adaptive/model.zip"
MODES = ("adaptive", "backup")
OUTPUTS = ("safety.json", "safety.csv")
#: Episodes of a study seed block the tests do not use.
STUDY_SEED = 1_000_000


def comma_list(choices=None):
    def parse(text: str) -> list[str]:
        items = [x for x in text.split(",") if x]
        bad = [x for x in items if choices is not None and x not in choices]
        if bad or not items:
            raise argparse.ArgumentTypeError(f"invalid choice {bad or text!r} (choose from {', '.join(choices or [])})")
        return items

    return parse


def policy_spec(name: str) -> str:
    return PPO if name == "ppo" else name


def study_cell(human: str, policy: str, mode: str, episodes: int, seed: int, chunk: int, envelope=None) -> dict:
    """One row: `episodes` episodes (seeds seed + i) of `policy` under `mode` among `human`s;
    `envelope`: the filter's others_acc_bounds (None: the default)."""
    scenario = HUMANS[human]
    kinds = np.zeros(len(_core.COLLISION_KINDS), dtype=np.int64)
    below = success = after_valid = 0
    du = steps = 0.0
    name = None
    t0 = time.perf_counter()
    for start in range(0, episodes, chunk):
        n = min(chunk, episodes - start)
        pol = make_policy(policy_spec(policy), seed + start, scenario)
        if envelope is not None:
            pol = replace(pol, env_kwargs={**pol.env_kwargs, "others_acc_bounds": tuple(envelope)})
        name = name or pol.name
        r = run_episodes(pol, mode, n, seed + start, scenario)
        hit = r["collision"]
        kinds += np.bincount(r["collision_kind"][hit], minlength=len(kinds))
        after_valid += int((hit & r["plan_valid"]).sum())
        below += int(r["violation"].sum())
        success += int(r["success"].sum())
        du += float(r["abs_du_sum"].sum())
        steps += float(r["steps"].sum())
    collisions = int(kinds.sum())
    ego = int(kinds[EGO_RESPONSIBLE])
    return {
        "humans": human,
        "policy": policy if policy == "ppo" else name,
        "filter": mode,
        "others_acc_bounds": list(envelope) if envelope is not None else None,
        "episodes": episodes,
        "collisions": collisions,
        "ego_responsible": ego,
        "other": collisions - ego,
        **{f"kind_{k}": int(kinds[i]) for i, k in enumerate(_core.COLLISION_KINDS) if k != "none"},
        "after_valid_plan": after_valid,
        "below_r_safe": below,
        "success_rate": round(success / episodes, 4),
        "mean_abs_du": round(du / steps, 4),
        "wall_s": round(time.perf_counter() - t0, 1),
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=HelpFormatter)
    p.add_argument("--episodes", type=positive_int, default=20000, help="episodes per cell")
    p.add_argument("--seed", type=int, default=STUDY_SEED, help="episode i is seeded seed + i")
    p.add_argument("--humans", type=comma_list(HUMANS), default=list(HUMANS), help="kinds of human, comma-separated")
    p.add_argument("--policies", type=comma_list(), default=list(POLICIES), help="policies, comma-separated: random, constant, full, gap, ppo or a model path")
    p.add_argument("--modes", type=comma_list(_core.FILTER_MODES), default=list(MODES), help="filter modes, comma-separated")
    p.add_argument("--others-acc-bounds", type=float, nargs=2, metavar=("LO", "HI"), default=None, help="the backup filter's envelope of the humans' accelerations (default: the filter's)")
    p.add_argument("--chunk", type=positive_int, default=50000, help="envs per Rust batch")
    p.add_argument("--out", default="runs/safety", help="output folder")
    p.add_argument("--force", action="store_true", help="overwrite earlier results in --out")
    args = p.parse_args(argv)
    out = Path(args.out)
    try:
        refuse_overwrite([out / name for name in OUTPUTS], args.force)
        if "ppo" in args.policies and not Path(PPO).is_file():
            raise FileNotFoundError(f"policy ppo needs {PPO} (bash training/run.sh trains it)")
    except (FileExistsError, FileNotFoundError) as e:
        p.exit(2, f"{p.prog}: error: {e}\n")
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for human in args.humans:
        for policy in args.policies:
            for mode in args.modes:
                rows.append(study_cell(human, policy, mode, args.episodes, args.seed, args.chunk, args.others_acc_bounds))
                print_last_row(rows)
                (out / "safety.json").write_text(json.dumps({"args": vars(args), "rows": rows}, indent=2))
    with open(out / "safety.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    print(f"\nresults in {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
