"""The `safemerge experiment` command: runs the studies, prints their tables (Markdown) and
writes their figures."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any, Callable, Optional, Sequence

import numpy as np

from .figures import plot_alpha, plot_alpha_sweep, plot_fixed_vs_adaptive, plot_initial_conditions, plot_validity, plot_validity_grid
from .. import _core
from .._preflight import refuse_overwrite, require_extra
from . import lookahead
from .studies import VALIDITY_ALPHA_RANGE, alpha_effect, alpha_sweep, beyond, fixed_vs_adaptive, initial_conditions, validity, validity_traces


def _table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    def f(x):
        if isinstance(x, float):
            return f"{x:.3g}" if abs(x) < 1e4 else f"{x:.0f}"
        return str(x)

    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(f(x) for x in r) + " |" for r in rows]
    return "\n".join(lines)


def validity_table(studies: Sequence[dict], label: Optional[Callable[[dict], str]] = None) -> str:
    label = label or (lambda r: f"{r['config']['mode']} / {r['config']['chance']}")
    head = ["run", "trials", "collisions (feasible / after infeasible)", "below R_safe (feasible / after infeasible)",
            "trials with infeasible steps (steps)", "trials with α·Δt>1 (steps)", "min distance", "0.1% / 1% / 50% quantile", "wall [s]"]
    rows = []
    for r in studies:
        s, q = r["summary"], r["min_distance"]
        rows.append([
            label(r), s["trials"],
            f"{s['collisions']} ({s['collisions_while_feasible']} / {s['collisions_after_infeasible']})",
            f"{s['violation_trials']} ({s['violations_while_feasible']} / {s['violations_after_infeasible']})",
            f"{s['trials_with_infeasible']} ({s['infeasible_steps']})",
            f"{s['trials_with_alpha_dt']} ({s['alpha_dt_steps']})",
            f"{s['min_distance']:.2f}",
            f"{q['q0.001']:.2f} / {q['q0.01']:.2f} / {q['q0.5']:.2f}" if q else "–",
            f"{r['seconds']:.1f}",
        ])
    return _table(head, rows)


def _print(*a):
    print(*a, flush=True)


def _validity_runs(args) -> tuple[Sequence[str], Sequence[str], tuple]:
    """The (modes, chances, alpha range) that `args` ask the validity study for."""
    modes = _core.FILTER_MODES if args.mode == "all" else (args.mode,)
    chances = _core.CHANCE_MODES if args.chance == "all" else (args.chance,)
    return modes, chances, tuple(args.alpha_range) if args.alpha_range else VALIDITY_ALPHA_RANGE


def _validity_figure(args) -> str:
    modes, chances, ar = _validity_runs(args)
    custom = "" if ar == VALIDITY_ALPHA_RANGE else f"_alpha{ar[0]:g}-{ar[1]:g}"
    if len(modes) * len(chances) > 1:
        return f"validity_grid{custom}.png"
    return f"validity{custom}.png" if (modes[0], chances[0]) == ("adaptive", "exact") else f"validity_{modes[0]}_{chances[0]}{custom}.png"


def _run_validity(args) -> None:
    modes, chances, ar = _validity_runs(args)
    trials = 400 if args.trials is None else args.trials
    studies, panels = [], []
    for m in modes:
        for c in chances:
            r = validity(trials, args.seed, chance=c, mode=m, alpha_range=ar, progress=trials >= 20_000 or getattr(args, "ray", None) is not None, columns=len(modes) * len(chances) == 1, ray=getattr(args, "ray", None) is not None)
            studies.append(r)
            if args.out:
                panels.append((r, validity_traces(min(args.sample, trials), args.seed, chance=c, mode=m, alpha_range=ar)))
    _print(f"\n## validity: {trials} trials, seed {args.seed}, ᾱ ~ U({ar[0]:g}, {ar[1]:g}), one merging vehicle, η = 0.99, R_safe = 8 m\n")
    _print(validity_table(studies))
    if args.out:
        if len(panels) == 1:
            path = plot_validity(panels[0][1], panels[0][0], Path(args.out) / _validity_figure(args))
        else:
            path = plot_validity_grid(panels, Path(args.out) / _validity_figure(args))
        _print(f"\nfigure: {path}")


def _run_fixed(args) -> None:
    res = fixed_vs_adaptive(seed=args.seed)
    _print(f"\n## fixed α = {res['alpha_bar']:g} against adaptive α (scenario fixed_vs_adaptive, seed {args.seed})\n")
    rows = []
    for key, label in (("adaptive", "adaptive α"), ("fixed_nominal", "fixed α, QP fails → ū (traditional)"), ("fixed", "fixed α, least-violation fallback")):
        r = res["runs"][key]
        rows.append([label, ", ".join(f"{a}–{b}" for a, b in r["infeasible_intervals"]) or "none", r["infeasible_steps"],
                     ", ".join(f"{a}–{b}" for a, b in r["raised_intervals"]) or "none", f"{r['max_alpha']:.2f}",
                     f"{r['min_distance']:.2f} (step {r['min_distance_step']})", r["violation_steps"], r["first_violation"] if r["first_violation"] is not None else "none", r["collision"]])
    _print(_table(["run", "infeasible steps", "# infeasible", "α raised above ᾱ", "max α", "min distance", "steps below R_safe", "first below R_safe", "collision"], rows))
    _print(f"\nfixed α with least-violation fallback applies the same u as adaptive α at every step: {res['fixed_equals_adaptive']}")
    if args.out:
        _print(f"figure: {plot_fixed_vs_adaptive(res, Path(args.out) / 'fixed_vs_adaptive.png')}")


def _run_alpha(args) -> None:
    res = alpha_effect(seed=args.seed)
    for key in ("behind", "ahead"):
        r = res[key]
        _print(f"\n## effect of α, merging {key} (scenario {r['scenario']}, seed {args.seed}): trajectories identical up to step {r['identical_until']}, activation ordered by ᾱ: {r['ordered']}\n")
        rows = []
        for a, run in r["runs"].items():
            rows.append([f"{a:g}" + ("" if run["drawn"] else " (table only)"), run["first_active"], f"{run['min_distance']:.2f}", run["violation_steps"], run["infeasible_steps"],
                         f"{run['max_alpha']:.2f}", run["alpha_dt_steps"], f"{np.nanmin(run['u']):.2f}", f"{np.nanmax(run['u']):.2f}", f"{run['final_gap']:.1f}"])
        _print(_table(["ᾱ", "first active step", "min distance", "steps below R_safe", "infeasible steps", "max α", "α·Δt>1 steps", "min u", "max u", "final s_e − s_m"], rows))
        if args.out:
            _print(f"figure: {plot_alpha(res, key, Path(args.out) / f'alpha_{key}.png')}")


def _step(k: Optional[int]):
    return "never" if k is None else k


def _run_cases(args) -> None:
    seeds = 20
    res = initial_conditions(seed=args.seed, seeds=seeds)
    _print(f"\n## effect of initial conditions (two merging vehicles, R_safe = 5 m, seed {args.seed}; slot at merge_end, tally over seeds {args.seed}..{args.seed + seeds - 1})\n")
    rows = []
    for case in ("case1", "case2"):
        for a, r in res[case].items():
            tally = ", ".join(f"{k}: {v}" for k, v in r["slots_over_seeds"].items())
            rows.append([case, f"{a:g}", r["slot"], r["paper_slot"], r["slot"] == r["paper_slot"], tally, f"{r['end_time']:.1f}", f"{r['min_distance']:.2f}",
                         _step(r["first_active"]), _step(r["full"]["first_active"]), r["full_slot"], f"{r['full']['min_distance']:.2f}"])
    _print(_table(["case", "ᾱ", "slot (ours)", "slot (paper)", "match", f"slots over {seeds} seeds", "merge_end reached [s]", "min distance to merge_end",
                   "first active step to merge_end", "first active step in 30 s", "slot after 30 s", "min distance over 30 s"], rows))
    if args.out:
        _print(f"figure: {plot_initial_conditions(res, Path(args.out) / 'initial_conditions.png')}")


def _run_beyond(args) -> None:
    trials = 100_000 if args.trials is None else args.trials
    rows = beyond(trials, args.seed, progress=trials >= 20_000)
    _print(f"\n## beyond the paper: validity study variants, adaptive α, exact chance, ᾱ ~ U(0.1, 1), {trials} trials each, seed {args.seed}\n")
    _print(validity_table(rows, label=lambda r: r["label"]))
    sweep = alpha_sweep(trials, args.seed, progress=trials >= 20_000)
    _print(f"\n## ᾱ sweep: validity study with ᾱ ~ U(0.1, 15), {trials} trials per variant, rate of trials below R_safe / collided per ᾱ bin\n")
    head = ["ᾱ bin"] + [f"{k}: below R_safe / collision" for k in sweep["rows"]]
    trows = []
    for i, (lo, hi) in enumerate(sweep["bins"]):
        trows.append([f"[{lo:g}, {hi:g})"] + [f"{v[i]['violation_rate']:.4f} / {v[i]['collision_rate']:.4f}" for v in sweep["rows"].values()])
    _print(_table(head, trows))
    if args.out:
        _print(f"figure: {plot_alpha_sweep(sweep, Path(args.out) / 'alpha_sweep.png')}")


#: `safemerge experiment EXPERIMENT`: the experiments in the order `all` runs them.
EXPERIMENTS = {
    "validity": _run_validity, "fixed_vs_adaptive": _run_fixed, "alpha": _run_alpha, "initial_conditions": _run_cases, "beyond": _run_beyond,
    "lookahead": lookahead.run,
}
#: The figures each experiment writes into --out (known before it runs, so that nothing is
#: computed for a run that would overwrite a figure).
FIGURES = {
    "validity": lambda args: [_validity_figure(args)],
    "fixed_vs_adaptive": lambda args: ["fixed_vs_adaptive.png"],
    "alpha": lambda args: ["alpha_behind.png", "alpha_ahead.png"],
    "initial_conditions": lambda args: ["initial_conditions.png"],
    "beyond": lambda args: ["alpha_sweep.png"],
    "lookahead": lambda args: list(lookahead.OUTPUTS),  # its data files too
}


def main(args) -> int:
    """`safemerge experiment EXPERIMENT`: prints the tables (Markdown) and writes the figures to --out.
    Before any work: matplotlib must be installed when figures are asked for, and no figure in
    --out may exist unless `args.force`."""
    which = list(EXPERIMENTS) if args.experiment == "all" else [args.experiment]
    if getattr(args, "ray", None) is not None and which != ["validity"]:
        raise ValueError(f"invalid value for `--ray`: it runs the validity study, not {args.experiment!r}")
    if args.out:
        require_extra("matplotlib", "plot", "safemerge experiment (its figures; --out '' writes none)")
        refuse_overwrite([Path(args.out) / f for name in which for f in FIGURES[name](args)], getattr(args, "force", False))
        Path(args.out).mkdir(parents=True, exist_ok=True)
    if getattr(args, "ray", None) is not None:
        from ..scale import connect

        connect(args.ray or None)
    t0 = time.perf_counter()
    for name in which:
        EXPERIMENTS[name](args)
    _print(f"\n(total {time.perf_counter() - t0:.1f} s)")
    return 0
