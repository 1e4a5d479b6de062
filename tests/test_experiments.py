"""The paper's experiments (Section IV) on short runs: the qualitative outcomes."""

import numpy as np
import pytest

from safemerge import experiments as ex


def test_validity_backup_has_no_violations_and_separates_causes():
    r = ex.validity(trials=300, seed=0, mode="backup", chance="exact", columns=True)
    s = r["summary"]
    assert s["trials"] == 300 and s["unrecoverable_starts"] == 0
    assert s["collisions"] == 0 and s["violation_trials"] == 0
    assert r["min_distance"]["q0"] > 8.0
    col = r["columns"]
    assert np.all((col["alpha_nominal"] >= 0.1) & (col["alpha_nominal"] < 1.0))
    assert len(np.unique(col["ego_s0"])) == 300  # every trial has its own start
    # The one-step CBF loses some of these starts, every one of which has a way out.
    assert ex.validity(trials=300, seed=0, mode="adaptive")["summary"]["collisions"] > 0
    # No filter: collisions, every one of them counted exactly once.
    none = ex.validity(trials=300, seed=0, mode="none")["summary"]
    assert none["collisions"] > 0
    assert none["collisions_while_feasible"] + none["collisions_after_infeasible"] == none["collisions"]


def test_validity_is_reproducible_and_trials_replay():
    a = ex.validity(trials=50, seed=3, columns=True)["columns"]
    b = ex.validity(trials=50, seed=3, columns=True)["columns"]
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])
    t = ex.validity_traces(3, seed=3)
    for i in range(3):
        assert t[i]["stats"]["min_distance"] == pytest.approx(a["min_distance"][i], abs=0)
        assert t[i]["distance"].min() == a["min_distance"][i]


def test_large_alpha_breaks_the_validity_claim():
    # Outside the documented alpha range the claim does not hold (see docs/experiments.md).
    s = ex.validity(trials=300, seed=0, alpha_range=(5.0, 15.0))["summary"]
    assert s["violation_trials"] > 0
    assert s["violations_after_infeasible"] == 0  # adaptive: infeasible only after h <= 0


def test_fixed_alpha_is_infeasible_for_a_stretch_and_adaptive_is_not():
    r = ex.fixed_vs_adaptive(seed=0)
    fixed, trad, adaptive = r["runs"]["fixed"], r["runs"]["fixed_nominal"], r["runs"]["adaptive"]
    assert fixed["infeasible_intervals"] and trad["infeasible_intervals"]
    assert trad["infeasible_steps"] >= 15  # a stretch of steps (77 to the collision at 95)
    assert trad["violation_steps"] > 0  # the traditional CBF violates R_safe ...
    assert adaptive["infeasible_steps"] == 0 and adaptive["violation_steps"] == 0  # ... adaptive does not
    # Adaptive raises alpha exactly where the fixed-alpha set is empty.
    assert adaptive["raised_intervals"][0][0] == fixed["infeasible_intervals"][0][0]
    # One vehicle: the least-violation action is the singleton set at alpha*.
    assert r["fixed_equals_adaptive"]
    # The traditional CBF collides, and its recording ends there (nothing after vehicles overlap).
    assert trad["collision"]
    assert trad["distances"][-1].min() < 5.0 and (trad["distances"][:-1].min(axis=1) >= 5.0).all()


def test_alpha_orders_activation_and_trajectories_agree_before():
    res = ex.alpha_effect(extra=())
    for key in ("behind", "ahead"):
        r = res[key]
        assert r["ordered"], r["first_active"]
        assert r["identical_until"] == r["first_active"][0] - 1
        for run in r["runs"].values():
            assert run["violation_steps"] == 0
    assert all(run["final_gap"] < 0 for run in res["behind"]["runs"].values())
    assert all(run["final_gap"] > 0 for run in res["ahead"]["runs"].values())


def test_initial_conditions_reproduce_the_papers_slots():
    res = ex.initial_conditions(seeds=3)
    for case in ("case1", "case2"):
        for a in ex.CASE_ALPHAS:
            r = res[case][a]
            assert r["slot"] == r["paper_slot"], (case, a, r["slot"])
            assert r["slots_over_seeds"] == {r["paper_slot"]: 3}
            assert r["violation_steps"] == 0
        # alpha = 1 acts first (alpha = 15 later or never before the merge zone ends).
        f1, f15 = res[case][1.0]["full"]["first_active"], res[case][15.0]["full"]["first_active"]
        assert f1 is not None and (f15 is None or f1 < f15)
    # Past merge_end, a run that collides reports the collision, not a slot.
    for case in ("case1", "case2"):
        for a in ex.CASE_ALPHAS:
            full = res[case][a]
            assert full["full_slot"].startswith("collided") == bool(full["full"]["collision"]), (case, a)


def test_figures_are_written(tmp_path):
    pytest.importorskip("matplotlib")
    study = ex.validity(trials=20, columns=True)
    assert ex.plot_validity(ex.validity_traces(5), study, tmp_path / "v.png").stat().st_size > 0
    assert ex.plot_fixed_vs_adaptive(ex.fixed_vs_adaptive(), tmp_path / "f.png").stat().st_size > 0
    assert ex.plot_initial_conditions(ex.initial_conditions(), tmp_path / "c.png").stat().st_size > 0


def test_cli_experiment_runs(tmp_path, capsys):
    from safemerge.cli import main

    assert main(["experiment", "validity", "--trials", "30", "--out", str(tmp_path), "--sample", "3"]) == 0
    assert "adaptive / exact" in capsys.readouterr().out
    assert (tmp_path / "validity.png").exists()


def test_cli_trial_counts(capsys):
    from safemerge.cli import main

    assert main(["experiment", "validity", "--trials", "0", "--out", ""]) == 0
    assert "| adaptive / exact | 0 |" in capsys.readouterr().out  # zero trials is zero, not the default
    with pytest.raises(SystemExit):
        main(["experiment", "validity", "--trials", "-5"])
    assert "--trials" in capsys.readouterr().err


def test_every_filter_mode_has_one_colour_and_a_style():
    from safemerge import _core
    from safemerge.experiments.figures import MODE_COLOURS, mode_style

    assert set(MODE_COLOURS) == set(_core.FILTER_MODES)
    assert len(set(MODE_COLOURS.values())) == len(MODE_COLOURS)  # one colour per mode, none shared
    styles = {m: mode_style(m) for m in _core.FILTER_MODES}
    assert all(s["color"] == MODE_COLOURS[m] for m, s in styles.items())
    # Modes whose lines coincide differ in dash pattern or width, so none hides another.
    assert len({(s["ls"], s["lw"]) for s in styles.values()}) == len(styles)


def test_alpha_sweep_figure_is_written(tmp_path):
    pytest.importorskip("matplotlib")
    sweep = ex.alpha_sweep(200, seed=0)
    assert ex.plot_alpha_sweep(sweep, tmp_path / "s.png").stat().st_size > 0
