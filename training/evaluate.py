"""Evaluation matrix: policies x filter modes, batched through the Rust `safemerge.BatchEnv`.

Every cell runs the same `episodes` starts (env i seeded with seed + i, only its first episode
counted). Rates are shares of episodes; speed, |u - u_bar|, filter-active and infeasible shares
are pooled over all steps of those episodes.

    python -m training.evaluate --episodes 200 --models runs/main/ppo_adaptive/model.zip --out runs/eval

`--env SafeMerge-SUMO-v0` runs the same matrix in SUMO's traffic (docs/sumo.md; the `sumo`
extra): one env per cell, episode i reset with seed + i; `--sumo KEY=VALUE` sets the env's
keywords (`--sumo safe_set=ellipse --sumo main_flow=1500`), and `--ray` runs each cell as a Ray
task (a cell stays in one process, so its rows are the local ones bit for bit).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from dataclasses import replace
from pathlib import Path
from typing import Iterable, Optional, Sequence

import numpy as np

import safemerge as sm
from safemerge import _core
from safemerge._preflight import refuse_overwrite, require_extra
from safemerge.cli import USAGE_ERRORS, HelpFormatter, positive_int
from safemerge.episodes import EVAL_SEED, cell_metrics, run_episodes, run_sumo_episodes
from safemerge.experiments.figures import MODE_COLOURS, mode_style
from safemerge.sumo_env import SUMO_ID, SUMO_STEPS, check_sumo_keywords

if not __package__:  # run as a file (python training/evaluate.py): import `training` from the repository root
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from training.policies import BASELINES, Policy, make_policy

#: The envs the matrix runs in: the Rust batch env of --scenario, or SUMO's traffic.
ENVS = ("SafeMerge-v0", SUMO_ID)

# column -> (table header, format)
METRICS = {
    "collision_rate": ("collision", "{:.3f}"),
    "ego_collision_rate": ("ego coll", "{:.3f}"),
    "violation_rate": ("R_safe viol", "{:.3f}"),
    "success_rate": ("success", "{:.3f}"),
    "time_to_pass_s": ("pass [s]", "{:.2f}"),
    "mean_speed": ("speed [m/s]", "{:.2f}"),
    "mean_abs_du": ("|u-ū| [m/s²]", "{:.3f}"),
    "filter_active_share": ("active", "{:.3f}"),
    "infeasible_share": ("infeasible", "{:.4f}"),
    "mean_return": ("return", "{:.2f}"),
}


def run_cell(policy: Policy, filter_mode: str, episodes: int, seed: int, scenario: str = "random", env: str = "SafeMerge-v0", sumo_keywords: Optional[dict] = None) -> dict:
    """The metrics of `policy` under `filter_mode` over `episodes` seeded episodes (in `env`, one
    of `ENVS`; `sumo_keywords`: SafeMerge-SUMO-v0's)."""
    if env == SUMO_ID:
        return cell_metrics(policy.name, filter_mode, run_sumo_episodes(policy, filter_mode, episodes, seed, **(sumo_keywords or {})), scenario)
    return cell_metrics(policy.name, filter_mode, run_episodes(policy, filter_mode, episodes, seed, scenario), scenario)


def format_table(rows: Sequence[dict]) -> str:
    """The rows as a fixed-width text table."""
    headers = ["policy", "filter"] + [h for h, _ in METRICS.values()]
    body = [[r["policy"], r["filter"]] + [fmt.format(r[k]) if not math.isnan(r[k]) else "-" for k, (_, fmt) in METRICS.items()] for r in rows]
    widths = [max(len(str(x)) for x in col) for col in zip(headers, *body)]

    def line(cells):
        return "  ".join(str(c).ljust(w) if i < 2 else str(c).rjust(w) for i, (c, w) in enumerate(zip(cells, widths)))

    return "\n".join([line(headers), line(["-" * w for w in widths])] + [line(b) for b in body])


def write_results(rows: Sequence[dict], out: Path) -> None:
    """eval.csv and eval.json (NaN as an empty cell / null)."""
    clean = [{k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in r.items()} for r in rows]
    with open(out / "eval.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(clean[0]))
        writer.writeheader()
        writer.writerows(clean)
    (out / "eval.json").write_text(json.dumps(clean, indent=2))


def plot_bars(rows: Sequence[dict], path: Path) -> None:
    """One grouped bar chart per metric: policies on the x axis, one bar per filter mode."""
    import matplotlib.pyplot as plt

    policies = list(dict.fromkeys(r["policy"] for r in rows))
    filters = list(dict.fromkeys(r["filter"] for r in rows))
    cell = {(r["policy"], r["filter"]): r for r in rows}
    fig, axes = plt.subplots(3, 3, figsize=(15, 11))
    width = 0.8 / len(filters)
    x = np.arange(len(policies))
    for ax, (key, (title, _)) in zip(axes.flat, METRICS.items()):
        for j, f in enumerate(filters):
            values = [cell[(p, f)][key] if (p, f) in cell else math.nan for p in policies]
            ax.bar(x + (j - (len(filters) - 1) / 2) * width, values, width, label=f, color=MODE_COLOURS[f])
        ax.set_title(title)
        ax.set_xticks(x, policies, rotation=20)
    # Above the panels, where no bar is.
    fig.legend(*axes.flat[0].get_legend_handles_labels(), title="filter", loc="upper center", ncol=len(filters))
    fig.tight_layout(rect=(0, 0, 1, 0.94))
    fig.savefig(path, dpi=110)
    plt.close(fig)


def rollout_example(policy: Policy, filter_mode: str, seed: int, scenario: str = "random", env_id: str = "SafeMerge-v0", sumo_keywords: Optional[dict] = None) -> dict:
    """One episode through `safemerge.MergeEnv` (or SafeMerge-SUMO-v0 with `sumo_keywords`): time, smallest distance, alpha, alpha_min."""
    if env_id == SUMO_ID:
        import gymnasium as gym

        env = gym.make(SUMO_ID, filter=filter_mode, action=policy.action, **policy.env_kwargs, **(sumo_keywords or {})).unwrapped
        obs, _ = env.reset(seed=seed)
        steps, dt = SUMO_STEPS, env.dt
    else:
        env = sm.MergeEnv(scenario, *policy.env_configs(filter_mode), seed)
        obs = env.reset(seed)
        steps, dt = env.max_episode_steps, env.dt
    trace = {"t": [], "distance": [], "alpha": [], "alpha_min": []}
    for step in range(steps):
        obs, _, terminated, truncated, info = env.step(policy(obs[None])[0])
        trace["t"].append((step + 1) * dt)
        trace["distance"].append(info["min_distance"] if env_id == SUMO_ID else float(np.min(env.state()["distances"])))
        trace["alpha"].append(info["alpha"])
        trace["alpha_min"].append(info["alpha_min"])
        if terminated or truncated:
            break
    if env_id == SUMO_ID:
        env.close()
    return trace


def plot_example(spec: str, filters: Iterable[str], seed: int, path: Path, scenario: str = "random", env: str = "SafeMerge-v0", sumo_keywords: Optional[dict] = None) -> None:
    """The smallest distance and alpha over one episode of `spec` under each filter mode."""
    import matplotlib.pyplot as plt

    r_safe = float(sm.load_scenario(scenario)["filter"]["r_safe"])
    name = make_policy(spec, seed, scenario).name
    fig, (ax_d, ax_a) = plt.subplots(2, 1, figsize=(9, 7), sharex=True)
    for f in filters:
        tr = rollout_example(make_policy(spec, seed, scenario), f, seed, scenario, env, sumo_keywords)
        ax_d.plot(tr["t"], tr["distance"], label=f, **mode_style(f))
        if f != "none":
            ax_a.plot(tr["t"], tr["alpha"], label=f"α ({f})", **mode_style(f))
            thin = {**mode_style(f), "ls": (0, (1, 2)), "lw": 1.0, "alpha": 1.0, "zorder": 1}
            ax_a.plot(tr["t"], tr["alpha_min"], label=f"α_min ({f})", **thin)
    ax_d.axhline(r_safe, color="k", ls="--", lw=1, label="R_safe")
    ax_d.set_ylabel("smallest distance [m]")
    ax_d.set_title(f"policy {name}, seed {seed}" + (f", {env}" if env != "SafeMerge-v0" else ""))
    ax_d.legend()
    ax_a.set_ylabel("α [1/s]")
    ax_a.set_xlabel("time [s]")
    ax_a.legend(fontsize=8, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def output_files(out: str | Path) -> list[Path]:
    """The files `evaluate` writes into `out`."""
    return [Path(out) / name for name in ("eval.csv", "eval.json", "bars.png", "example.png")]


def evaluate(
    policies: Sequence[str] = BASELINES,
    models: Sequence[str] = (),
    filters: Sequence[str] = _core.FILTER_MODES,
    episodes: int = 200,
    seed: int = EVAL_SEED,
    out: Optional[str | Path] = None,
    example: Optional[str] = None,
    scenario: str = "random",
    force: bool = False,
    ray: bool = False,
    ray_address: Optional[str] = None,
    env: str = "SafeMerge-v0",
    sumo_keywords: Optional[dict] = None,
) -> list[dict]:
    """Run the matrix and return its rows; with `out`, also write CSV, JSON and plots there
    (matplotlib needed, and no earlier results in `out` unless `force`: both checked first).
    `example` (a policy name or model path, default the last of policies + models) is the
    policy of the example-episode plot. `ray=True`: the episodes run as Ray tasks
    (training/ray_eval.py), the same rows bit for bit; unless this process is connected to Ray
    already, it connects after the checks above, to `ray_address` (None: $RAY_ADDRESS or a
    local Ray). `env`: one of `ENVS`; SafeMerge-SUMO-v0 (the `sumo` extra) takes no scenario,
    and its keywords as `sumo_keywords` (all but `filter` and `action`, which the matrix sets);
    on Ray, each of its cells is one task."""
    if env not in ENVS:
        raise ValueError(f"invalid value for `env`: {env!r} (expected one of {', '.join(ENVS)})")
    sumo_keywords = dict(sumo_keywords or {})
    if env == SUMO_ID:
        if scenario != "random":
            raise ValueError(f"--scenario {scenario!r} does not apply to {SUMO_ID}: its road and traffic are SUMO's (docs/sumo.md)")
        set_by_matrix = [k for k in ("filter", "action") if k in sumo_keywords]
        if set_by_matrix:
            raise ValueError(f"--sumo {set_by_matrix[0]}: the matrix sets it per cell (--filters, the policy's action)")
        check_sumo_keywords(sumo_keywords)  # a bad keyword fails here, naming it, before any episode
        require_extra("libsumo", "sumo", f"{SUMO_ID}")
    elif sumo_keywords:
        raise ValueError(f"--sumo {next(iter(sumo_keywords))}: only {SUMO_ID} takes keywords; SafeMerge-v0's settings come from --scenario")
    specs = list(policies) + [str(m) for m in models]
    if not specs:
        raise ValueError("nothing to evaluate: give at least one policy or model")
    if out is not None:
        require_extra("matplotlib", "plot", "the evaluation's plots")
        refuse_overwrite(output_files(out), force)
    example = example or specs[-1]
    make_policy(example, seed, scenario)  # a bad example policy fails here, not after the whole matrix
    # Two models of the same configuration share a name: number the repeats so no cell is lost.
    names, seen = [], {}
    for s in specs:
        name = make_policy(s, seed, scenario).name
        seen[name] = seen.get(name, 0) + 1
        names.append(name if seen[name] == 1 else f"{name}#{seen[name]}")
    # Each cell gets a fresh policy (the random one re-seeded), so every cell sees the same actions.
    if ray:
        from safemerge.scale import connect
        from training.ray_eval import RUNTIME_ENV, ray_rows, ray_sumo_rows

        connect(ray_address, runtime_env=RUNTIME_ENV)
        if env == SUMO_ID:
            rows = ray_sumo_rows(specs, names, filters, episodes, seed, sumo_keywords)
        else:
            rows = ray_rows(specs, names, filters, episodes, seed, scenario)
    else:
        rows = [run_cell(replace(make_policy(s, seed, scenario), name=n), f, episodes, seed, scenario, env, sumo_keywords) for s, n in zip(specs, names) for f in filters]
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        write_results(rows, out)
        plot_bars(rows, out / "bars.png")
        plot_example(example, filters, seed, out / "example.png", scenario, env, sumo_keywords)
    return rows


def sumo_keyword(text: str) -> tuple[str, object]:
    """`KEY=VALUE` of --sumo: VALUE parsed as JSON (numbers, lists, null), else kept as a string."""
    key, sep, value = text.partition("=")
    if not sep or not key:
        raise argparse.ArgumentTypeError(f"invalid --sumo {text!r} (expected KEY=VALUE, e.g. safe_set=ellipse)")
    try:
        return key, json.loads(value)
    except json.JSONDecodeError:
        return key, value


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=HelpFormatter)
    p.add_argument("--episodes", type=positive_int, default=200, help="seeded episodes per cell")
    p.add_argument("--seed", type=int, default=EVAL_SEED, help=f"env i starts from seed + i (default: {EVAL_SEED}, apart from the training starts)")
    p.add_argument("--models", nargs="*", default=[], metavar="PATH", help="trained model.zip files (or their run folders)")
    p.add_argument("--filters", nargs="+", default=list(_core.FILTER_MODES), choices=_core.FILTER_MODES, help="filter modes")
    p.add_argument("--policies", nargs="*", default=list(BASELINES), choices=BASELINES, help="baseline policies")
    p.add_argument("--example", default=None, help="policy of the example-episode plot (default: the last policy or model)")
    p.add_argument("--scenario", default="random", help=f"an embedded scenario ({', '.join(sm.scenario_names())}) or a path to a .toml file")
    p.add_argument("--env", default="SafeMerge-v0", choices=ENVS, help="the env of the matrix (SafeMerge-SUMO-v0: SUMO's traffic, the sumo extra; docs/sumo.md)")
    p.add_argument("--out", default="runs/eval", help="folder for eval.csv, eval.json, bars.png, example.png")
    p.add_argument("--force", action="store_true", help="overwrite earlier results in --out")
    p.add_argument("--sumo", action="append", type=sumo_keyword, default=[], metavar="KEY=VALUE", help="a keyword of SafeMerge-SUMO-v0 (docs/sumo.md), VALUE as JSON or a plain string, e.g. safe_set=ellipse or safe_radii=[8,2.5]; repeat for more")
    p.add_argument("--ray", nargs="?", const="", default=None, metavar="ADDRESS", help="run the episodes as Ray tasks, the same table (ADDRESS: a cluster; none: $RAY_ADDRESS or a local Ray)")
    args = p.parse_args(argv)
    if not args.policies and not args.models:
        p.error("nothing to evaluate: give --policies or --models")
    try:
        rows = evaluate(
            args.policies, args.models, args.filters, args.episodes, args.seed, args.out, args.example, args.scenario,
            args.force, args.ray is not None, args.ray or None, args.env, dict(args.sumo),
        )
    except USAGE_ERRORS as e:  # a bad scenario or model file, an earlier run in --out, a missing extra, an unreachable Ray
        p.exit(2, f"{p.prog}: error: {e}\n")
    print(format_table(rows))
    print(f"\nwrote {args.out}/eval.csv, eval.json, bars.png, example.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
