"""The figures of docs/experiments.md (matplotlib with the Agg backend, imported on first use)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .. import _core
from .studies import CASE_ALPHAS, scenario


#: One colour per filter mode in every figure (the evaluation's in training/evaluate.py too).
MODE_COLOURS = {"none": "tab:gray", "fixed": "tab:orange", "paper": "tab:purple", "adaptive": "tab:green", "backup": "tab:blue"}
# Lines of several modes often coincide (fixed, paper and adaptive apply the same actions on most
# steps): adaptive is drawn wide and pale underneath, the others narrower, dashed or dotted, on top,
# each with markers at its own offset so that every mode shows even where all lines are one.
_MODE_LINES = {
    "none": {"ls": "-", "lw": 1.4, "zorder": 3},
    "fixed": {"ls": "--", "lw": 1.6, "zorder": 4, "marker": "s", "ms": 4, "markevery": (0, 15)},
    "paper": {"ls": ":", "lw": 2.2, "zorder": 5, "marker": "^", "ms": 5, "markevery": (5, 15)},
    "adaptive": {"ls": "-", "lw": 4.0, "alpha": 0.45, "zorder": 2},
    "backup": {"ls": "-.", "lw": 1.6, "zorder": 6, "marker": "o", "ms": 4, "markevery": (10, 15)},
}


def mode_style(mode: str) -> dict:
    """Matplotlib line keywords of filter mode `mode`: its colour and a style that stays visible
    where its line coincides with another mode's."""
    return {"color": MODE_COLOURS[mode], **_MODE_LINES[mode]}


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


#: Which starts the randomized studies accept (docs/experiments.md, "Which starts"), as the
#: validity figure states it. Up to commit a7791de the rule checked each vehicle alone.
START_RULE = "starts: those with a valid backup maneuver of mode backup (the current start rule)"
EARLIER_START_RULE = "starts: the earlier start rule's, each vehicle checked alone (commit a7791de; docs/experiments.md, \"Which starts\")"


def plot_validity(traces: list, study: dict, path, starts: str = START_RULE) -> Path:
    """Distance to the merging vehicle over time for a sample of trials, with R_safe (paper Fig. 2),
    and the distribution of the minimum distance over the whole study; `starts`, the start rule
    the trials were drawn with, is written under the panels."""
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
           title=f"{s['trials']} trials:\n{s['collisions']} collisions, {s['violation_trials']} below $R_{{safe}}$")
    fig.text(0.01, 0.01, starts, fontsize=8, color="0.3", ha="left", va="bottom")
    fig.tight_layout(rect=(0, 0.04, 1, 1))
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
    at which the fixed-α constraint set is empty (paper Fig. 3). Fixed α with the least-violation
    fallback applies adaptive α's actions, so its line lies on adaptive's: dashed, on top."""
    from matplotlib.patches import Patch

    plt = _plt()
    runs = res["runs"]
    fig, axs = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    fixed = MODE_COLOURS["fixed"]
    styles = {
        "adaptive": ("adaptive α", mode_style("adaptive")),
        "fixed_nominal": ("fixed α, QP fails → ū (traditional CBF)", {"color": fixed, "ls": "-", "lw": 1.4, "zorder": 3}),
        "fixed": ("fixed α, least-violation fallback", {"color": fixed, "ls": (0, (3, 3)), "lw": 1.6, "zorder": 4}),
    }
    dt = res["dt"]
    # The two kinds of step overlap: one is a fill, the other a hatching, so that where both hold
    # each still shows (two fills would blend into a third colour that no legend names).
    raised = {"facecolor": MODE_COLOURS["adaptive"], "alpha": 0.25, "lw": 0}
    empty = {"facecolor": "none", "edgecolor": "tab:red", "hatch": "///", "lw": 0, "alpha": 0.5}
    for ax in axs:
        for lo, hi in runs["adaptive"]["raised_intervals"]:
            ax.axvspan((lo - 0.5) * dt, (hi + 0.5) * dt, **raised)
        for lo, hi in runs["fixed_nominal"]["infeasible_intervals"]:
            ax.axvspan((lo - 0.5) * dt, (hi + 0.5) * dt, **empty)
    for key, (label, style) in styles.items():
        r = runs[key]
        axs[0].plot(r["time"], r["distances"][:, 0], label=label, **style)
        # A decision at the time of the state it led to (the steps of the bands).
        axs[1].plot(r["time"][1:], r["alpha"], label=label, **style)
        axs[2].plot(r["time"][1:], r["u"], **style)
    axs[1].plot(runs["adaptive"]["time"][1:], runs["adaptive"]["alpha_min"], color="k", lw=0.8, ls="--", zorder=5, label="α* (smallest feasible α)")
    axs[0].axhline(res["r_safe"], color="k", ls="--", lw=1, label="$R_{safe}$")

    def seconds(intervals) -> str:
        return ", ".join(f"{a * dt:.1f}–{b * dt:.1f} s" for a, b in intervals)

    top_d = 1.05 * max(float(np.max(runs[k]["distances"][:, 0])) for k in styles)
    axs[0].set(ylabel="distance [m]", ylim=(0, top_d),
               title=f"fixed α infeasible at {seconds(runs['fixed_nominal']['infeasible_intervals'])}; "
                     f"adaptive α raised at {seconds(runs['adaptive']['raised_intervals'])}")
    bands = [Patch(**raised, label="adaptive α raised above ᾱ"), Patch(**empty, label="fixed-α constraint set empty")]
    handles, _ = axs[0].get_legend_handles_labels()
    axs[0].legend(handles=handles + bands, fontsize=8, loc="upper right")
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
        axs[2].plot(run["time"][1:], run["u"], color=c)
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
    """The rate of trials below R_safe (left) and collided (right) per ᾱ bin, one colour and
    marker per variant; variants whose curves coincide stay visible (markers shrink, later on top)."""
    plt = _plt()
    fig, (ax_v, ax_c) = plt.subplots(1, 2, figsize=(11, 4.2), sharex=True)
    mids = [0.5 * (lo + hi) for lo, hi in sweep["bins"]]
    markers, dashes = ("o", "s", "^", "D", "v"), ("-", "--", ":", "-.", (0, (5, 1)))
    for i, (label, rows) in enumerate(sweep["rows"].items()):
        style = {"color": f"C{i}", "marker": markers[i % 5], "ls": dashes[i % 5], "ms": 9 - 2 * (i % 3), "mfc": "none", "mew": 1.5, "zorder": 2 + i}
        ax_v.plot(mids, [r["violation_rate"] for r in rows], label=label, **style)
        ax_c.plot(mids, [r["collision_rate"] for r in rows], label=label, **style)
    ax_v.set(xlabel="ᾱ (bin centre)", ylabel="fraction of trials", xscale="log", title="below $R_{safe}$")
    ax_c.set(xlabel="ᾱ (bin centre)", xscale="log", title="collision")
    ax_v.legend(fontsize=8)
    fig.suptitle(f"validity study, ᾱ ~ U(0.1, 15), {sweep['trials']} trials per curve")
    fig.tight_layout()
    return _save(fig, path)


def plot_squeeze(traces: dict, seed: int, policy: str, path) -> Path:
    """Smallest distance and u over one squeeze (`lookahead.squeeze_traces`), one line per mode.
    The time axis ends 2 s after the first mode's episode ends (the collision), and the distance
    axis holds every line over that window."""
    plt = _plt()
    r_safe = float(_core.load_scenario("random")["filter"]["r_safe"])
    t_end = min(tr["t"][-1] for tr in traces.values()) + 2.0
    fig, (ax_d, ax_u) = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True)
    top = 0.0
    for mode, tr in traces.items():
        t = np.asarray(tr["t"])
        shown = t <= t_end
        top = max(top, float(np.max(np.asarray(tr["distance"])[shown])))
        ax_d.plot(t, tr["distance"], color=MODE_COLOURS[mode], ls=_MODE_LINES[mode]["ls"], lw=1.8, label=f"{mode}{' (collides)' if tr['collision'] else ''}")
        ax_u.plot(t, tr["u"], color=MODE_COLOURS[mode], ls=_MODE_LINES[mode]["ls"], lw=1.8, label=f"u ({mode})")
    longest = max(traces.values(), key=lambda tr: len(tr["t"]))
    ax_u.plot(longest["t"], longest["u_nominal"], color="0.5", ls=":", label="ū (policy)")
    ax_d.axhline(r_safe, color="k", ls="--", lw=1, label="R_safe")
    ax_d.set(ylabel="smallest distance [m]", ylim=(0.0, 1.05 * max(top, r_safe)), xlim=(0.0, t_end),
             title=f"a squeeze: SafeMerge-v0 seed {seed}, policy {policy}")
    ax_d.legend(loc="upper left")
    ax_u.set(ylabel="acceleration [m/s²]", xlabel="time [s]")
    ax_u.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    return _save(fig, path)
