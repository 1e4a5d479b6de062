"""The paper's Section IV experiments as data: each function runs a study in Rust
(`safemerge._core.validity_study`, `validity_trial_trace`, `trace`) and returns plain dicts, lists
and numpy arrays. Scenarios are the files in `envs/paper/`; the parameters the paper leaves open
are documented there and in `docs/experiments.md`.
"""

from __future__ import annotations

import copy
import functools
import sys
import time
from typing import Any, Optional, Sequence

import numpy as np

from .. import _core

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


def _intervals(mask: np.ndarray, first: int = 0) -> list:
    """[(first, last)] index ranges where `mask` is true, row i numbered `first + i`."""
    mask = np.asarray(mask, dtype=bool)
    out, start = [], None
    for i, m in enumerate(mask):
        if m and start is None:
            start = i
        elif not m and start is not None:
            out.append((first + start, first + i - 1))
            start = None
    if start is not None:
        out.append((first + start, first + len(mask) - 1))
    return out


def _first(mask: np.ndarray, first: int = 0) -> Optional[int]:
    idx = np.flatnonzero(mask)
    return first + int(idx[0]) if len(idx) else None


# A trace's decision row k is the decision taken in state k; the studies number it by the state it
# led to, step k + 1 (the time axis of the figures, `time[1:]`).
STEP = 1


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
    ray: bool = False,
) -> dict:
    """The validity study (paper IV-A): `trials` random starts against the scenario's merging
    vehicle(s), ᾱ ~ U(alpha_range) per trial, each run to the end of its episode.

    Returns {"config", "summary" (counts), "min_distance" (quantiles), "seconds", and with
    `columns=True` the per-trial arrays}. The summary separates collisions and R_safe violations
    that happened while the filter was feasible at every step so far from those after a step at
    which the constraint set was empty (in `adaptive` mode: after some h <= 0). `filter`, `random`
    and `overrides` (top-level fields such as `steps`) replace fields of the scenario. With
    `ray=True` the trials run as Ray tasks (`safemerge.scale`; connect first), bit-identical;
    the columns are then `min_distance` alone.
    """
    scn = scenario(scenario_name, filter={**(filter or {}), "mode": mode, "chance": chance, "infeasible": fallback}, random=random, **(overrides or {}))
    bar = _Progress(trials, f"validity {mode}/{chance}") if progress else None
    t0 = time.perf_counter()
    try:
        if ray:
            from .. import scale

            # Only min_distance comes back (8 bytes a trial): 10^8 trials stay in memory.
            study = functools.partial(scale.validity_study, columns=False)
        else:
            study = _core.validity_study
        out = study(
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


def validity_grid(trials: int, seed: int = 0, modes=_core.FILTER_MODES, chances=_core.CHANCE_MODES, progress: bool = False, **kw) -> list:
    """The validity study for every filter mode and chance form (`_core.FILTER_MODES`, `CHANCE_MODES`)."""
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
    raised = tr["alpha"] > alpha_bar * (1 + 1e-12) + 1e-12
    return {
        **tr,
        "min_distance": float(md.min()),
        "min_distance_step": int(md.argmin()),
        "violation_steps": int(tr["violation"].sum()),
        "first_violation": _first(tr["violation"]),
        "collision": bool(tr["collision"].any()),
        "infeasible_steps": int((~feasible).sum()),
        "infeasible_intervals": _intervals(~feasible, STEP),
        "raised_intervals": _intervals(raised, STEP),
        "first_active": _first(tr["active"], STEP),
        "alpha_dt_steps": int(tr["alpha_dt_exceeds"].sum()),
        "max_alpha": float(np.max(tr["alpha"])) if len(tr["alpha"]) else float("nan"),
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
    same = bool(np.allclose(runs["fixed"]["u"], runs["adaptive"]["u"], atol=1e-6))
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
