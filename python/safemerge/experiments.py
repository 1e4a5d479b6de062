"""The experiments of the paper's Section IV, as functions returning data, figure writers and the
`safemerge experiment` command.

Every function returns plain dicts, lists and numpy arrays; the heavy lifting (the batched validity
study, recorded rollouts) runs in Rust (`safemerge._core.validity_study`, `validity_trial_trace`,
`trace`). Scenarios are the files in `envs/paper/`; the parameters the paper leaves open are
documented there and in `docs/experiments.md`.

    from safemerge import experiments as ex
    res = ex.validity(trials=400)                 # {"summary": ..., "min_distance": ..., ...}
    ex.fixed_vs_adaptive()["runs"]["fixed_nominal"]["infeasible_intervals"]
    ex.initial_conditions()["case1"][15.0]["slot"]  # "in front of m2"
"""

from __future__ import annotations

import copy
import sys
import time
from pathlib import Path
from typing import Any, Callable, Optional, Sequence

import numpy as np

from . import _core

MODES = ("none", "fixed", "paper", "adaptive")
CHANCES = ("exact", "paper")
#: ᾱ range of the validity test (the paper gives none; the claim holds for this range, see docs).
VALIDITY_ALPHA_RANGE = (0.1, 1.0)
#: ᾱ range of the sweep that shows where the claim stops holding.
SWEEP_ALPHA_RANGE = (0.1, 15.0)
SWEEP_BINS = (0.1, 0.5, 1.0, 1.5, 2.0, 3.0, 5.0, 8.0, 10.0, 15.0)
#: ᾱ values of the effect-of-α experiment (Figs. 4 and 5).
ALPHAS = (0.5, 1.0, 2.0, 4.0)
#: ᾱ of the effect-of-initial-conditions experiment (conservative and aggressive, as the paper).
CASE_ALPHAS = (1.0, 15.0)
SLOTS = {0: "behind m1", 1: "between m1 and m2", 2: "in front of m2"}
PAPER_SLOTS = {
    "case1": {1.0: "between m1 and m2", 15.0: "in front of m2"},
    "case2": {1.0: "behind m1", 15.0: "between m1 and m2"},
}


def scenario(name: str, filter: Optional[dict] = None, random: Optional[dict] = None, **top: Any) -> dict:
    """An embedded scenario as a dict, with `filter` / `random` fields and top-level fields replaced."""
    s = copy.deepcopy(_core.load_scenario(name))
    s.update(top)
    if filter:
        s["filter"].update(filter)
    if random:
        if s.get("random") is None:
            raise ValueError(f"invalid value for `random`: scenario {name!r} has no [random] section")
        s["random"].update(random)
    return s


def _intervals(mask: np.ndarray) -> list:
    """[(first, last)] index ranges where `mask` is true."""
    mask = np.asarray(mask, dtype=bool)
    out, start = [], None
    for i, m in enumerate(mask):
        if m and start is None:
            start = i
        elif not m and start is not None:
            out.append((start, i - 1))
            start = None
    if start is not None:
        out.append((start, len(mask) - 1))
    return out


def _first(mask: np.ndarray) -> Optional[int]:
    idx = np.flatnonzero(mask)
    return int(idx[0]) if len(idx) else None


class _Progress:
    """A tqdm bar when tqdm is installed, else a plain percentage on stderr."""

    def __init__(self, total: int, desc: str):
        self.total, self.done, self.desc, self.t0 = total, 0, desc, time.perf_counter()
        try:
            from tqdm import tqdm

            self.bar = tqdm(total=total, desc=desc, unit="trial", unit_scale=True, file=sys.stderr)
        except ImportError:
            self.bar = None
        self._last = -1

    def __call__(self, n: int) -> None:
        self.done += n
        if self.bar is not None:
            self.bar.update(n)
            return
        pct = int(100 * self.done / max(self.total, 1))
        if pct // 5 != self._last // 5:
            self._last = pct
            print(f"\r{self.desc}: {pct:3d}% ({self.done}/{self.total})", end="", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
        else:
            print(file=sys.stderr)


# ---------------------------------------------------------------------------------------------
# 1. Validity test


def validity(
    trials: int = 400,
    seed: int = 0,
    chance: str = "exact",
    mode: str = "adaptive",
    alpha_range: Sequence[float] = VALIDITY_ALPHA_RANGE,
    u_nominal_range: Optional[Sequence[float]] = None,
    scenario_name: str = "validity",
    filter: Optional[dict] = None,
    random: Optional[dict] = None,
    fallback: str = "least_violation",
    progress: bool = False,
    columns: bool = False,
    overrides: Optional[dict] = None,
) -> dict:
    """The validity study (paper IV-A): `trials` random starts against the scenario's merging
    vehicle(s), ᾱ ~ U(alpha_range) per trial, each run to the end of its episode.

    Returns {"config", "summary" (counts), "min_distance" (quantiles), "seconds", and with
    `columns=True` the per-trial arrays}. The summary separates collisions and R_safe violations
    that happened while the filter was feasible at every step so far from those after a step at
    which the constraint set was empty (in `adaptive` mode: after some h <= 0). `filter`, `random`
    and `overrides` (top-level fields such as `steps`) replace fields of the scenario.
    """
    scn = scenario(scenario_name, filter={**(filter or {}), "mode": mode, "chance": chance, "infeasible": fallback}, random=random, **(overrides or {}))
    bar = _Progress(trials, f"validity {mode}/{chance}") if progress else None
    t0 = time.perf_counter()
    try:
        out = _core.validity_study(
            scn,
            trials,
            seed=seed,
            alpha_range=tuple(alpha_range),
            u_nominal_range=None if u_nominal_range is None else tuple(u_nominal_range),
            progress=bar,
        )
    finally:
        if bar is not None:
            bar.close()
    seconds = time.perf_counter() - t0
    col = out["columns"]
    md = col["min_distance"]
    qs = (0.0, 0.001, 0.01, 0.1, 0.5)
    res = {
        "config": {
            "scenario": scenario_name,
            "trials": trials,
            "seed": seed,
            "mode": mode,
            "chance": chance,
            "eta": scn["filter"]["eta"],
            "r_safe": scn["filter"]["r_safe"],
            "alpha_range": tuple(alpha_range),
            "u_nominal_range": tuple(u_nominal_range) if u_nominal_range else (scn["ego"]["u_nominal"],) * 2,
            "n_merging": tuple(scn["random"]["n_merging"]),
            "driver": scn["random"]["driver"],
            "fallback": fallback,
        },
        "summary": out["summary"],
        "min_distance": {f"q{q:g}": float(np.quantile(md, q)) for q in qs} if trials else {},
        "seconds": seconds,
    }
    if columns:
        res["columns"] = col
    return res


def validity_traces(n: int = 60, seed: int = 0, chance: str = "exact", mode: str = "adaptive", alpha_range=VALIDITY_ALPHA_RANGE, scenario_name: str = "validity", **kw) -> list:
    """Trials 0..n-1 of the study replayed step by step: [{"stats", "time", "distance"}]."""
    scn = scenario(scenario_name, filter={**kw.get("filter", {}), "mode": mode, "chance": chance}, random=kw.get("random"))
    out = []
    for i in range(n):
        r = _core.validity_trial_trace(scn, i, seed=seed, alpha_range=tuple(alpha_range))
        tr = r["trace"]
        out.append({"stats": r["stats"], "time": tr["time"], "distance": tr["distances"].min(axis=1), "trace": tr})
    return out


def validity_grid(trials: int, seed: int = 0, modes=MODES, chances=CHANCES, progress: bool = False, **kw) -> list:
    """The validity study for every filter mode and chance form."""
    return [validity(trials, seed, chance=c, mode=m, progress=progress, **kw) for m in modes for c in chances]


def alpha_sweep(trials: int = 100_000, seed: int = 0, bins=SWEEP_BINS, variants: Optional[dict] = None, progress: bool = False) -> dict:
    """The validity study with ᾱ ~ U(0.1, 15), binned by ᾱ: where the 0-collision claim stops.

    `variants` maps a label to keyword arguments of `validity` (default: adaptive, U_min = -8,
    Δt = 0.05 with 600 steps, the same 30 s). Returns {"bins": [(lo, hi)], "rows": {label: [per-bin dict]}}.
    """
    variants = variants or {
        "adaptive, dt=0.1, U_min=-5": {},
        "adaptive, dt=0.05": {"filter": {"dt": 0.05}, "overrides": {"steps": 600}},
        "adaptive, U_min=-8": {"filter": {"u_min": -8.0}},
    }
    pairs = list(zip(bins[:-1], bins[1:]))
    rows = {}
    for label, kw in variants.items():
        r = validity(trials, seed, alpha_range=(bins[0], bins[-1]), columns=True, progress=progress, **kw)
        col = r["columns"]
        a = col["alpha_nominal"]
        per = []
        for lo, hi in pairs:
            m = (a >= lo) & (a < hi)
            n = int(m.sum())
            per.append({
                "lo": lo,
                "hi": hi,
                "trials": n,
                "violation_rate": float(col["violation"][m].mean()) if n else float("nan"),
                "collision_rate": float(col["collision"][m].mean()) if n else float("nan"),
                "min_distance": float(col["min_distance"][m].min()) if n else float("nan"),
                "alpha_dt_trials": int((col["alpha_dt_steps"][m] > 0).sum()),
            })
        rows[label] = per
    return {"bins": pairs, "rows": rows, "trials": trials, "seed": seed}


# ---------------------------------------------------------------------------------------------
# 2. Fixed α against adaptive α


def _run(tr: dict, alpha_bar: float) -> dict:
    """Adds the derived quantities of one trace."""
    d = tr["distances"]
    md = d.min(axis=1)
    feasible = tr["feasible"]
    raised = np.nan_to_num(tr["alpha"], nan=alpha_bar) > alpha_bar * (1 + 1e-12) + 1e-12
    return {
        **tr,
        "min_distance": float(md.min()),
        "min_distance_step": int(md.argmin()),
        "violation_steps": int(tr["violation"].sum()),
        "first_violation": _first(tr["violation"]),
        "collision": bool(tr["collision"].any()),
        "infeasible_steps": int((~feasible).sum()),
        "infeasible_intervals": _intervals(~feasible),
        "raised_intervals": _intervals(raised),
        "first_active": _first(tr["active"]),
        "alpha_dt_steps": int(tr["alpha_dt_exceeds"].sum()),
        "max_alpha": float(np.nanmax(tr["alpha"])) if len(tr["alpha"]) > 1 else float("nan"),
    }


def fixed_vs_adaptive(seed: int = 0, scenario_name: str = "fixed_vs_adaptive") -> dict:
    """The traditional CBF with fixed α against adaptive α on the same start and noise (paper Fig. 3).

    Three runs: `adaptive` (α = max(ᾱ, α*)), `fixed_nominal` (fixed α whose QP simply fails when
    the set is empty, so ū is applied: the traditional CBF), and `fixed` (this library's fixed
    mode, which applies the least-violation action instead).
    """
    base = scenario(scenario_name)
    alpha_bar = base["filter"]["alpha"]
    runs = {}
    for key, mode, fallback in (("adaptive", "adaptive", "least_violation"), ("fixed_nominal", "fixed", "nominal"), ("fixed", "fixed", "least_violation")):
        s = scenario(scenario_name, filter={"mode": mode, "infeasible": fallback})
        runs[key] = _run(_core.trace(s, seed=seed), alpha_bar)
    same = bool(np.allclose(runs["fixed"]["u"][1:], runs["adaptive"]["u"][1:], atol=1e-6))
    return {"scenario": scenario_name, "alpha_bar": alpha_bar, "dt": base["filter"]["dt"], "r_safe": base["filter"]["r_safe"], "seed": seed, "runs": runs, "fixed_equals_adaptive": same}


# ---------------------------------------------------------------------------------------------
# 3. The effect of α


def alpha_effect(alphas: Sequence[float] = ALPHAS, seed: int = 0, extra: Sequence[float] = (8.0,)) -> dict:
    """Merging behind and ahead with several ᾱ, the same start and noise (paper Figs. 4, 5).

    Per scenario and ᾱ: the trace, the first step at which the filter is active, and the first
    step at which the trajectory departs from the others' (all ᾱ share it before any is active).
    `extra` ᾱ are run for the table only (not drawn).
    """
    out = {}
    for name, key in (("alpha_behind", "behind"), ("alpha_ahead", "ahead")):
        runs = {}
        for a in list(alphas) + [a for a in extra if a not in alphas]:
            tr = _core.trace(name, alpha_nominal=float(a), seed=seed)
            runs[float(a)] = _run(tr, float(a))
            runs[float(a)]["drawn"] = a in alphas
            runs[float(a)]["final_gap"] = float(tr["ego_s"][-1] - tr["others_s"][-1, 0])
        drawn = [runs[float(a)] for a in alphas]
        n = min(len(r["ego_s"]) for r in drawn)
        diff = np.zeros(n, dtype=bool)
        for r in drawn[1:]:
            diff |= np.abs(r["ego_s"][:n] - drawn[0]["ego_s"][:n]) > 1e-9
        firsts = [runs[float(a)]["first_active"] for a in alphas]
        out[key] = {
            "scenario": name,
            "runs": runs,
            "alphas": [float(a) for a in alphas],
            "first_active": firsts,
            "identical_until": (n if _first(diff) is None else _first(diff)) - 1,
            "ordered": all(x is not None for x in firsts) and all(a < b for a, b in zip(firsts, firsts[1:])),
        }
    return out


# ---------------------------------------------------------------------------------------------
# 4. The effect of initial conditions


def initial_conditions(alphas: Sequence[float] = CASE_ALPHAS, seed: int = 0, seeds: int = 1) -> dict:
    """Two merging vehicles, R_safe = 5 m, cases 1 and 2, ᾱ = 1 and 15: the slot the ego ends in
    when it passes merge_end (paper Fig. 7). With `seeds` > 1, the slot of seeds seed..seed+seeds-1
    is tallied too. Also runs each to the full 30 s to show what happens after the merge zone.
    """
    out = {}
    for case in ("case1", "case2"):
        name = f"two_vehicles_{case}"
        res = {}
        for a in alphas:
            a = float(a)
            tr = _core.trace(name, alpha_nominal=a, seed=seed, stop_at_end=True)
            full = _core.trace(name, alpha_nominal=a, seed=seed)
            behind = int((tr["others_s"][-1] < tr["ego_s"][-1]).sum())
            tally = {}
            for s in range(seed, seed + seeds):
                t = _core.trace(name, alpha_nominal=a, seed=s, stop_at_end=True)
                k = SLOTS[int((t["others_s"][-1] < t["ego_s"][-1]).sum())]
                tally[k] = tally.get(k, 0) + 1
            res[a] = {
                **_run(tr, a),
                "slot": SLOTS[behind],
                "paper_slot": PAPER_SLOTS[case].get(a),
                "end_time": float(tr["time"][-1]),
                "slots_over_seeds": tally,
                "full": _run(full, a),
                # A recording stops at a collision: there is no slot after it.
                "full_slot": f"collided at {full['time'][-1]:.1f} s" if full["collision"].any()
                else SLOTS[int((full["others_s"][-1] < full["ego_s"][-1]).sum())],
            }
        out[case] = res
    return out


# ---------------------------------------------------------------------------------------------
# 5. Beyond the paper


def beyond(trials: int = 100_000, seed: int = 0, progress: bool = False) -> list:
    """One table: the validity study with three merging vehicles, IDM drivers (a model the filter
    does not assume), both, and η ∈ {0.9, 0.99, 0.999}; adaptive α and the exact chance term unless
    the label says otherwise."""
    variants = [
        ("1 vehicle, constant (the paper)", {}),
        ("3 vehicles, constant", {"random": {"n_merging": [3, 3]}}),
        ("3 vehicles, constant, fixed α (least-violation fallback)", {"random": {"n_merging": [3, 3]}, "mode": "fixed"}),
        ("3 vehicles, constant, paper's Algorithm 1", {"random": {"n_merging": [3, 3]}, "mode": "paper"}),
        ("1 vehicle, IDM", {"random": {"driver": "idm"}}),
        ("3 vehicles, IDM", {"random": {"n_merging": [3, 3], "driver": "idm"}}),
        ("1 vehicle, eta = 0.9", {"filter": {"eta": 0.9}}),
        ("1 vehicle, eta = 0.999", {"filter": {"eta": 0.999}}),
        ("3 vehicles, eta = 0.9", {"random": {"n_merging": [3, 3]}, "filter": {"eta": 0.9}}),
        ("3 vehicles, eta = 0.999", {"random": {"n_merging": [3, 3]}, "filter": {"eta": 0.999}}),
        ("1 vehicle, random u_bar in [-2, 2]", {"u_nominal_range": (-2.0, 2.0)}),
    ]
    rows = []
    for label, kw in variants:
        r = validity(trials, seed, progress=progress, **kw)
        r["label"] = label
        rows.append(r)
    return rows


# ---------------------------------------------------------------------------------------------
# Figures (matplotlib, Agg)


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_validity(traces: list, study: dict, path) -> Path:
    """Distance to the merging vehicle over time for a sample of trials, with R_safe (paper Fig. 2),
    and the distribution of the minimum distance over the whole study."""
    plt = _plt()
    cfg = study["config"]
    fig, (ax, hx) = plt.subplots(1, 2, figsize=(11, 4.2), gridspec_kw={"width_ratios": [2, 1]})
    for t in traces:
        ahead = t["stats"]["ahead_of"] == t["stats"]["n_others"]
        ax.plot(t["time"], t["distance"], lw=0.8, alpha=0.7, color="tab:blue" if ahead else "tab:orange")
    ax.axhline(cfg["r_safe"], color="k", ls="--", lw=1.2, label=f"$R_{{safe}}$ = {cfg['r_safe']:g} m")
    ax.plot([], [], color="tab:blue", label="ego ends ahead")
    ax.plot([], [], color="tab:orange", label="ego ends behind")
    ax.set(xlabel="time [s]", ylabel="distance to the merging vehicle [m]", ylim=(0, None),
           title=f"{len(traces)} trials, {cfg['mode']} α, chance={cfg['chance']}, ᾱ∈[{cfg['alpha_range'][0]:g}, {cfg['alpha_range'][1]:g}]")
    ax.legend(loc="upper right", fontsize=8)
    if "columns" in study:
        md = study["columns"]["min_distance"]
        hx.hist(md, bins=80, color="tab:gray")
        hx.set_yscale("log")
    hx.axvline(cfg["r_safe"], color="k", ls="--", lw=1.2)
    s = study["summary"]
    hx.set(xlabel="minimum distance per trial [m]", ylabel="trials",
           title=f"{s['trials']} trials: {s['collisions']} collisions, {s['violation_trials']} below $R_{{safe}}$")
    fig.tight_layout()
    return _save(fig, path)


def plot_validity_grid(panels: list, path) -> Path:
    """The traces of `plot_validity` for every (mode, chance): panels = [(study, traces)]."""
    plt = _plt()
    modes = list(dict.fromkeys(st["config"]["mode"] for st, _ in panels))
    chances = list(dict.fromkeys(st["config"]["chance"] for st, _ in panels))
    fig, axs = plt.subplots(len(chances), len(modes), figsize=(3.6 * len(modes), 3.0 * len(chances)), sharex=True, sharey=True, squeeze=False)
    for st, traces in panels:
        cfg, s = st["config"], st["summary"]
        ax = axs[chances.index(cfg["chance"]), modes.index(cfg["mode"])]
        for t in traces:
            ahead = t["stats"]["ahead_of"] == t["stats"]["n_others"]
            ax.plot(t["time"], t["distance"], lw=0.7, alpha=0.7, color="tab:blue" if ahead else "tab:orange")
        ax.axhline(cfg["r_safe"], color="k", ls="--", lw=1)
        ax.set_title(f"{cfg['mode']} / chance={cfg['chance']}\n{s['collisions']} coll., {s['violation_trials']} < R_safe in {s['trials']}", fontsize=9)
        ax.set_ylim(0, 60)
    for ax in axs[-1]:
        ax.set_xlabel("time [s]")
    for ax in axs[:, 0]:
        ax.set_ylabel("distance [m]")
    fig.tight_layout()
    return _save(fig, path)


def _save(fig, path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    _plt().close(fig)
    return path


def plot_fixed_vs_adaptive(res: dict, path) -> Path:
    """Distance, α and u over time; green: steps at which adaptive α is raised above ᾱ; red: steps
    at which the fixed-α constraint set is empty (paper Fig. 3)."""
    plt = _plt()
    runs = res["runs"]
    fig, axs = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    styles = {"adaptive": ("tab:green", "-", "adaptive α"), "fixed_nominal": ("tab:red", "-", "fixed α, QP fails → ū (traditional CBF)"), "fixed": ("tab:gray", ":", "fixed α, least-violation fallback")}
    dt = res["dt"]
    for ax in axs:
        for lo, hi in runs["adaptive"]["raised_intervals"]:
            ax.axvspan((lo - 0.5) * dt, (hi + 0.5) * dt, color="tab:green", alpha=0.25, lw=0)
        for lo, hi in runs["fixed_nominal"]["infeasible_intervals"]:
            ax.axvspan((lo - 0.5) * dt, (hi + 0.5) * dt, color="tab:red", alpha=0.08, lw=0)
    for key, (c, ls, label) in styles.items():
        r = runs[key]
        axs[0].plot(r["time"], r["distances"][:, 0], color=c, ls=ls, label=label)
        axs[1].plot(r["time"], r["alpha"], color=c, ls=ls)
        axs[2].plot(r["time"], r["u"], color=c, ls=ls)
    axs[1].plot(runs["adaptive"]["time"], runs["adaptive"]["alpha_min"], color="k", lw=0.8, ls="--", label="α* (smallest feasible α)")
    axs[0].axhline(res["r_safe"], color="k", ls="--", lw=1)
    fi = runs["fixed_nominal"]["infeasible_intervals"]
    ri = runs["adaptive"]["raised_intervals"]
    axs[0].set(ylabel="distance [m]", ylim=(0, 40),
               title=f"fixed α infeasible at steps {', '.join(f'{a}–{b}' for a, b in fi)}; adaptive α raised at steps {', '.join(f'{a}–{b}' for a, b in ri)}")
    axs[0].legend(fontsize=8, loc="upper right")
    top = max(2.0, 1.3 * max(r["max_alpha"] for r in runs.values()))
    axs[1].set(ylabel="α [1/s]", ylim=(0, top))
    axs[1].legend(fontsize=8, loc="upper right")
    axs[2].set(ylabel="applied u [m/s²]", xlabel="time [s]")
    fig.tight_layout()
    return _save(fig, path)


def plot_alpha(res: dict, key: str, path) -> Path:
    """Distance, velocity and acceleration over time for each ᾱ (paper Figs. 4, 5)."""
    plt = _plt()
    r = res[key]
    fig, axs = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    cmap = plt.get_cmap("viridis")
    alphas = r["alphas"]
    for i, a in enumerate(alphas):
        run = r["runs"][a]
        c = cmap(i / max(len(alphas) - 1, 1))
        label = f"ᾱ = {a:g} (active from step {run['first_active']})"
        axs[0].plot(run["time"], run["distances"][:, 0], color=c, label=label)
        axs[1].plot(run["time"], run["ego_v"], color=c)
        axs[2].plot(run["time"], run["u"], color=c)
        if run["first_active"] is not None:
            for ax in axs:
                ax.axvline(run["time"][run["first_active"]], color=c, lw=0.6, ls=":")
    axs[1].plot(r["runs"][alphas[0]]["time"], r["runs"][alphas[0]]["others_v"][:, 0], color="k", lw=0.8, ls="--", label="merging vehicle")
    axs[0].axhline(scenario(r["scenario"])["filter"]["r_safe"], color="k", ls="--", lw=1, label="R_safe")
    what = "merging behind" if key == "behind" else "merging ahead"
    axs[0].set(ylabel="distance [m]", title=f"{what}: identical until step {r['identical_until']}", ylim=(0, None))
    axs[0].legend(fontsize=8)
    axs[1].set(ylabel="ego speed [m/s]")
    axs[1].legend(fontsize=8)
    axs[2].set(ylabel="applied u [m/s²]", xlabel="time [s]")
    fig.tight_layout()
    return _save(fig, path)


def _world(s: float, lane: str, theta: float) -> tuple:
    if lane == "ramp" and s < 0:
        return (s * np.cos(theta), s * np.sin(theta))
    return (s, 0.0)


def plot_initial_conditions(res: dict, path) -> Path:
    """Top: the start of both cases (paper Fig. 6). Bottom: distance to m1 and m2 over time,
    solid ᾱ = 1, dashed ᾱ = 15 (paper Fig. 7)."""
    plt = _plt()
    fig, axs = plt.subplots(2, 2, figsize=(12, 7.5), gridspec_kw={"height_ratios": [1, 2]})
    for j, case in enumerate(("case1", "case2")):
        scn = _core.load_scenario(f"two_vehicles_{case}")
        th = np.deg2rad(scn["road"]["ramp_angle_deg"])
        ax = axs[0, j]
        ax.plot([-130, 40], [0, 0], color="0.6", lw=6, solid_capstyle="butt", zorder=0)
        ax.plot([-130 * np.cos(th), 0], [-130 * np.sin(th), 0], color="0.6", lw=6, solid_capstyle="butt", zorder=0)
        e = _world(scn["ego"]["s"], scn["ego"]["lane"], th)
        ax.scatter(*e, color="tab:red", s=60, zorder=3)
        ax.annotate(f"ego {scn['ego']['v']:g} m/s", e, xytext=(0, 8), textcoords="offset points", ha="center", fontsize=8)
        for k, v in enumerate(scn["vehicles"]):
            p = _world(v["s"], v["lane"], th)
            ax.scatter(*p, color="tab:blue", s=60, zorder=3)
            ax.annotate(f"m{k + 1} {v['v']:g} m/s", p, xytext=(0, -14), textcoords="offset points", ha="center", fontsize=8)
        ax.set(xlim=(-130, 40), ylim=(-40, 12), aspect="equal", title=f"{case}: start", xlabel="x [m]")
        ax = axs[1, j]
        for a, ls in zip(CASE_ALPHAS, ("-", "--")):
            r = res[case][a]
            full = r["full"]
            for k, c in ((0, "tab:blue"), (1, "tab:orange")):
                ax.plot(full["time"], full["distances"][:, k], color=c, ls=ls, label=f"to m{k + 1}, ᾱ = {a:g}")
            ax.axvline(r["end_time"], color="k", ls=ls, lw=0.7)
        ax.axhline(scn["filter"]["r_safe"], color="k", ls="--", lw=1)
        ax.set(xlabel="time [s] (vertical lines: the ego passes merge_end, where the slot is read)", ylabel="distance [m]", ylim=(0, 60),
               title="; ".join(f"ᾱ = {a:g}: {res[case][a]['slot']}" for a in CASE_ALPHAS))
        ax.legend(fontsize=8)
    fig.tight_layout()
    return _save(fig, path)


def plot_alpha_sweep(sweep: dict, path) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 4))
    mids = [0.5 * (lo + hi) for lo, hi in sweep["bins"]]
    for label, rows in sweep["rows"].items():
        ax.plot(mids, [r["violation_rate"] for r in rows], marker="o", label=f"{label}: below R_safe")
        ax.plot(mids, [r["collision_rate"] for r in rows], marker="x", ls="--", label=f"{label}: collision")
    ax.set(xlabel="ᾱ (bin centre)", ylabel="fraction of trials", xscale="log", title=f"validity study, ᾱ ~ U(0.1, 15), {sweep['trials']} trials per curve")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return _save(fig, path)


# ---------------------------------------------------------------------------------------------
# Tables (Markdown) and the CLI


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


def _run_validity(args) -> None:
    modes = MODES if args.mode == "all" else (args.mode,)
    chances = CHANCES if args.chance == "all" else (args.chance,)
    trials = 400 if args.trials is None else args.trials
    ar = tuple(args.alpha_range) if args.alpha_range else VALIDITY_ALPHA_RANGE
    studies, panels = [], []
    for m in modes:
        for c in chances:
            r = validity(trials, args.seed, chance=c, mode=m, alpha_range=ar, progress=trials >= 20_000, columns=len(modes) * len(chances) == 1)
            studies.append(r)
            if args.out:
                panels.append((r, validity_traces(min(args.sample, trials), args.seed, chance=c, mode=m, alpha_range=ar)))
    _print(f"\n## validity: {trials} trials, seed {args.seed}, ᾱ ~ U({ar[0]:g}, {ar[1]:g}), one merging vehicle, η = 0.99, R_safe = 8 m\n")
    _print(validity_table(studies))
    if args.out:
        custom = "" if ar == VALIDITY_ALPHA_RANGE else f"_alpha{ar[0]:g}-{ar[1]:g}"
        if len(panels) == 1:
            m, c = modes[0], chances[0]
            name = f"validity{custom}.png" if (m, c) == ("adaptive", "exact") else f"validity_{m}_{c}{custom}.png"
            path = plot_validity(panels[0][1], panels[0][0], Path(args.out) / name)
        else:
            path = plot_validity_grid(panels, Path(args.out) / f"validity_grid{custom}.png")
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


def main(args) -> int:
    """`safemerge experiment NAME`: prints the tables (Markdown) and writes the figures to --out."""
    if args.out:
        Path(args.out).mkdir(parents=True, exist_ok=True)
    which = ["validity", "fixed_vs_adaptive", "alpha", "initial_conditions", "beyond"] if args.name == "all" else [args.name]
    t0 = time.perf_counter()
    for name in which:
        {"validity": _run_validity, "fixed_vs_adaptive": _run_fixed, "alpha": _run_alpha, "initial_conditions": _run_cases, "beyond": _run_beyond}[name](args)
    _print(f"\n(total {time.perf_counter() - t0:.1f} s)")
    return 0
