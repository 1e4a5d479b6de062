"""The main job's smoke version end to end: the adaptive filter keeps every policy collision-free,
and without a filter the random policy collides."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("matplotlib")

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def training_on_path(monkeypatch):
    """The repository's `training` scripts importable (they are not part of the wheel)."""
    monkeypatch.syspath_prepend(str(ROOT))


def test_main_job_quick(tmp_path):
    cmd = [sys.executable, "-m", "training.main_job", "--quick", "--no-progress", "--out", str(tmp_path)]
    subprocess.run(cmd, cwd=ROOT, check=True, timeout=900)
    rows = json.loads((tmp_path / "eval" / "eval.json").read_text())
    cell = {(r["policy"], r["filter"]): r for r in rows}
    policies = {r["policy"] for r in rows}
    assert policies == {"random", "constant", "gap", "ppo_adaptive", "ppo_none"}
    for policy in policies:
        assert cell[(policy, "backup")]["collision_rate"] == 0.0, policy
    assert cell[("random", "none")]["collision_rate"] > 0.0
    for run in ("ppo_adaptive", "ppo_none"):
        t = json.loads((tmp_path / run / "config.json").read_text())["timings"]
        assert 0.0 < t["env_s"] < t["wall_s"] and t["learn_s"] > 0.0  # both parts measured
        assert (tmp_path / run / "model.zip").exists()
    assert (tmp_path / "eval" / "bars.png").exists() and (tmp_path / "eval" / "example.png").exists()


def test_a_models_training_keywords_carry_into_evaluation(tmp_path, training_on_path):
    from training.evaluate import evaluate
    from training.policies import load_model
    from training.train import train

    run = train("ppo", "fixed", alpha=0.2, timesteps=256, n_envs=2, out=tmp_path / "m", progress_bar=False)
    policy = load_model(tmp_path / "m")  # a run folder is accepted as well as its model.zip
    assert policy.env_kwargs == {"alpha": 0.2}
    f, _ = policy.env_configs("adaptive")
    assert f == {"mode": "adaptive", "alpha": 0.2}
    # The same model twice: two sets of rows, the repeat numbered, none overwritten.
    rows = evaluate([], [run["model"], run["model"]], filters=["adaptive"], episodes=3)
    assert [r["policy"] for r in rows] == [run["name"], run["name"] + "#2"]
    assert rows[0]["mean_return"] == rows[1]["mean_return"]


@pytest.mark.parametrize(
    "module, argv",
    [
        ("training.train", ["--timesteps", "0"]),
        ("training.train", ["--n-envs", "-1"]),
        ("training.evaluate", ["--episodes", "0"]),
        ("training.evaluate", ["--policies"]),
        ("training.evaluate", ["--models", "nowhere/model.zip", "--policies"]),
        ("training.main_job", ["--episodes", "0"]),
    ],
)
def test_bad_flags_are_refused_by_name(module, argv, capsys, training_on_path):
    import importlib

    with pytest.raises(SystemExit) as e:
        importlib.import_module(module).main(argv)
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "error" in err and ("--" in err or "nothing to evaluate" in err or "invalid model" in err), err


@pytest.mark.parametrize("script", ["train", "evaluate", "main_job"])
def test_scripts_run_as_files_and_as_modules(script, tmp_path):
    # As a file from anywhere (python training/x.py), and as a module from the repository root.
    for cmd, cwd in (([str(ROOT / "training" / f"{script}.py")], tmp_path), (["-m", f"training.{script}"], ROOT)):
        done = subprocess.run([sys.executable, *cmd, "--help"], cwd=cwd, capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, done.stderr
        assert done.stdout.startswith("usage:"), done.stdout


def test_baselines_follow_the_scenarios_bounds(training_on_path):
    # Other bounds than the shipped [-5, 3]: the constant policy still asks for u_bar = 0, and the
    # evaluation reads speeds with the scenario's speed scale (v_max).
    import safemerge as sm
    from training.evaluate import evaluate
    from training.policies import Scales, make_policy

    scn = sm.load_scenario("random")
    scn["filter"].update(u_min=-4.0, u_max=2.0, v_max=22.0)
    scales = Scales.of(scn)
    assert (scales.u_min, scales.u_max, scales.speed_scale) == (-4.0, 2.0, 22.0)
    policy = make_policy("constant", scenario=scn)
    env = sm.MergeEnv(scn, *policy.env_configs("none"), 0)
    obs = env.reset(3)
    assert env.step(policy(obs[None])[0])[4]["u_nominal"] == pytest.approx(0.0, abs=1e-6)
    row = evaluate(["constant"], filters=["none"], episodes=8, scenario=scn)[0]
    # u_bar = 0 from starts at 16-24 m/s, capped at v_max = 22: the mean speed lies in [16, 22].
    assert 16.0 <= row["mean_speed"] <= 22.0 + 1e-9, row["mean_speed"]


def test_evaluation_defaults_to_every_filter_mode(training_on_path, monkeypatch):
    from safemerge import _core
    from training import evaluate

    seen = {}
    monkeypatch.setattr(evaluate, "evaluate", lambda policies, models, filters, *a: seen.setdefault("filters", filters) and [])
    monkeypatch.setattr(evaluate, "format_table", lambda rows: "")
    evaluate.main(["--policies", "constant"])
    assert tuple(seen["filters"]) == _core.FILTER_MODES
