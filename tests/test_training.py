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
    assert policies == {"random", "constant", "gap", "ppo_adaptive", "ppo_none", "ppo_lag_none"}
    for policy in policies:
        assert cell[(policy, "backup")]["collision_rate"] == 0.0, policy
    assert cell[("random", "none")]["collision_rate"] > 0.0
    for run in ("ppo_adaptive", "ppo_none", "ppo_lag_none"):
        config = json.loads((tmp_path / run / "config.json").read_text())
        t = config["timings"]
        assert 0.0 < t["env_s"] < t["wall_s"] and t["learn_s"] > 0.0  # both parts measured
        assert (tmp_path / run / "model.zip").exists()
        # The curve: a row per rollout in which episodes ended, in order.
        steps = [r["timesteps"] for r in config["curve"]]
        assert steps and steps == sorted(steps) and steps[-1] <= config["num_timesteps"]
        assert all(r["episodes"] > 0 and r["ep_cost"] >= 0 for r in config["curve"])
        assert ("lambda" in config["curve"][-1]) == (run == "ppo_lag_none")
    lag = json.loads((tmp_path / "ppo_lag_none" / "config.json").read_text())
    assert lag["cost_limit"] > 0 and lag["final_lambda"] >= 0.0 and lag["final_ep_cost"] >= 0.0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert set(summary["versions"]) >= {"torch", "stable_baselines3", "gymnasium", "numpy"} and summary["cpu"]
    for png in ("eval/bars.png", "eval/example.png", "curves.png"):
        assert (tmp_path / png).stat().st_size > 0, png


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
        ("training.train", ["--algo", "ppo", "--cost-limit", "1"]),
        ("training.train", ["--algo", "sac", "--lambda-lr", "0.1"]),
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
    assert "error" in err and ("--" in err or "nothing to evaluate" in err or "invalid policy 'nowhere/model.zip'" in err), err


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


def test_a_second_training_run_refuses_without_force_and_keeps_the_first(tmp_path, capsys, training_on_path):
    from training import train as train_script

    out = tmp_path / "run"
    argv = ["--timesteps", "256", "--n-envs", "2", "--no-progress", "--out", str(out)]
    assert train_script.main(argv) == 0
    before = {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in out.iterdir() if p.is_file()}
    assert set(before) == {"model.zip", "config.json"}
    capsys.readouterr()
    with pytest.raises(SystemExit) as e:
        train_script.main(argv)
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "--force" in err and str(out) in err, err
    assert {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in out.iterdir() if p.is_file()} == before
    assert train_script.main([*argv, "--seed", "1", "--force"]) == 0
    assert (out / "model.zip").read_bytes() != before["model.zip"][0]


def test_main_job_refuses_an_earlier_run_before_training(tmp_path, training_on_path):
    from training.main_job import run

    (tmp_path / "eval").mkdir()
    (tmp_path / "eval" / "eval.json").write_text("[]")
    with pytest.raises(FileExistsError, match="eval.json"):
        run(tmp_path, timesteps=256, episodes=2, progress_bar=False)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["eval"]  # nothing trained, nothing written
    assert (tmp_path / "eval" / "eval.json").read_text() == "[]"


def test_main_job_quick_has_its_own_folder(training_on_path, monkeypatch):
    from training import main_job

    seen = []
    monkeypatch.setattr(main_job, "run", lambda out, *a, **kw: seen.append((out, a, kw)))
    main_job.main(["--quick"])
    main_job.main([])
    main_job.main(["--quick", "--out", "elsewhere", "--threads", "2"])
    assert [s[0] for s in seen] == ["runs/main-quick", "runs/main", "elsewhere"]
    assert seen[0][1][:2] == (4096, 20) and seen[1][1][:2] == (1_000_000, 500)
    assert [s[2]["threads"] for s in seen] == [1, 1, 2]


def test_evaluation_without_matplotlib_names_the_extra_before_any_work(tmp_path, capsys, monkeypatch, training_on_path):
    from training import evaluate

    for name in [m for m in sys.modules if m == "matplotlib" or m.startswith("matplotlib.")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    monkeypatch.setattr(evaluate, "run_cell", lambda *a: pytest.fail("the matrix ran before the check"))
    with pytest.raises(SystemExit) as e:
        evaluate.main(["--policies", "constant", "--out", str(tmp_path / "eval")])
    assert e.value.code == 2
    assert "pip install 'safemerge[plot]'" in capsys.readouterr().err
    assert not (tmp_path / "eval").exists()


def test_the_progress_bar_total_is_the_steps_sb3_takes(tmp_path, training_on_path, monkeypatch):
    # SB3 ends only after a whole rollout: PPO's 128 steps x 16 envs make 200,000 asked 98 rollouts
    # (200,704 steps); SAC collects 1 step per env per call.
    from stable_baselines3 import PPO, SAC

    from safemerge.sb3 import make_vec_env
    from training.train import steps_to_run, train

    ppo = PPO("MlpPolicy", make_vec_env(16, seed=0), n_steps=128, batch_size=512, device="cpu")
    assert steps_to_run(ppo, 200_000) == 200_704 and steps_to_run(ppo, 2048) == 2048 and steps_to_run(ppo, 2049) == 4096
    sac = SAC("MlpPolicy", make_vec_env(3, seed=0), learning_starts=0, device="cpu")
    assert steps_to_run(sac, 100) == 102
    totals = []
    for cls in (PPO, SAC):  # the total SB3's progress bar is given
        learn = cls.learn
        monkeypatch.setattr(cls, "learn", lambda self, total_timesteps, *a, _learn=learn, **kw: totals.append(total_timesteps) or _learn(self, total_timesteps, *a, **kw))
    for algo, asked in (("ppo", 300), ("sac", 301)):
        run = train(algo, "adaptive", timesteps=asked, n_envs=2, out=tmp_path / algo, progress_bar=False)
        config = json.loads(Path(run["config"]).read_text())
        assert config["timesteps"] == asked
        assert config["num_timesteps"] == totals[-1] == {"ppo": 512, "sac": 302}[algo]


def test_evaluation_of_an_unknown_scenario_is_one_line(tmp_path, capsys, training_on_path):
    from training import evaluate

    with pytest.raises(SystemExit) as e:
        evaluate.main(["--scenario", "nosuch", "--out", str(tmp_path / "eval")])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "`scenario`" in err and "nosuch" in err, err
    assert not (tmp_path / "eval").exists()


def test_safety_study_counts_collisions_by_kind(tmp_path, training_on_path):
    """The study's rows: collisions split into the ego-responsible ones and the rest, by kind,
    for every kind of human; a second run refuses to overwrite the first."""
    from training import safety_study

    out = tmp_path / "safety"
    argv = ["--episodes", "60", "--humans", "constant,interactive", "--policies", "full", "--modes", "none,backup", "--out", str(out)]
    assert safety_study.main(argv) == 0
    rows = json.loads((out / "safety.json").read_text())["rows"]
    assert [(r["humans"], r["filter"]) for r in rows] == [("constant", "none"), ("constant", "backup"), ("interactive", "none"), ("interactive", "backup")]
    for r in rows:
        assert r["collisions"] == r["ego_responsible"] + r["other"] == r["kind_ahead"] + r["kind_behind"] + r["kind_side"]
        assert r["ego_responsible"] == r["kind_ahead"] and 0.0 <= r["success_rate"] <= 1.0
    cell = {(r["humans"], r["filter"]): r for r in rows}
    assert cell[("interactive", "none")]["ego_responsible"] > 0  # full throttle, no filter
    assert cell[("constant", "backup")]["collisions"] == 0
    with pytest.raises(SystemExit):
        safety_study.main(argv)


def test_the_final_episode_cost_weighs_rollouts_by_their_episodes(training_on_path):
    from training.train import final_ep_cost

    curve = [{"episodes": 5, "ep_cost": 9.0}, {"episodes": 2, "ep_cost": 1.0}, {"episodes": 1, "ep_cost": 4.0}]
    assert final_ep_cost(curve, rollouts=2) == pytest.approx((2 * 1.0 + 1 * 4.0) / 3)
    assert final_ep_cost(curve, rollouts=10) == pytest.approx((45 + 2 + 4) / 8)
    assert final_ep_cost([]) is None
