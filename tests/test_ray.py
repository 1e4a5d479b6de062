"""Ray: RLlib PPO on the Rust vector env, and the studies split into Ray tasks (on a real local Ray)."""

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

ray = pytest.importorskip("ray")
pytest.importorskip("ray.rllib")

import safemerge.scale as scale  # noqa: E402
from safemerge import _core  # noqa: E402
from safemerge import experiments as ex  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def _processes_under(path: str) -> list:
    """Processes whose command line names `path` (Ray's session folder)."""
    found = []
    for pid in os.listdir("/proc"):
        try:
            if pid.isdigit() and path.encode() in Path(f"/proc/{pid}/cmdline").read_bytes():
                found.append(int(pid))
        except OSError:
            pass
    return found


@pytest.fixture(scope="module")
def ray_local():
    """One local Ray (2 CPUs) for the module, its temp folder removed and no process left after."""
    assert not ray.is_initialized()
    tmp = tempfile.mkdtemp(prefix="ray", dir="/tmp")  # short: Ray's socket paths must fit 107 bytes
    sys.path.insert(0, str(ROOT))
    from training.ray_eval import RUNTIME_ENV  # what `training/evaluate.py --ray` connects with

    ray.init(num_cpus=2, _temp_dir=tmp, runtime_env=RUNTIME_ENV, include_dashboard=False, log_to_driver=False, configure_logging=False)
    try:
        yield
    finally:
        ray.shutdown()
        sys.path.remove(str(ROOT))
        deadline = time.monotonic() + 30
        while _processes_under(tmp) and time.monotonic() < deadline:
            time.sleep(0.2)
        left = _processes_under(tmp)
        shutil.rmtree(tmp, ignore_errors=True)
        assert not left, f"Ray processes left behind: {left}"


def _validity_scenario(mode="adaptive"):
    return ex.studies.scenario("validity", filter={"mode": mode, "chance": "exact", "infeasible": "least_violation"})


def _assert_same_study(a: dict, b: dict) -> None:
    assert a["summary"] == b["summary"]
    assert a["columns"].keys() == b["columns"].keys()
    for k in a["columns"]:
        assert a["columns"][k].dtype == b["columns"][k].dtype, k
        np.testing.assert_array_equal(a["columns"][k], b["columns"][k], err_msg=k)


# ---------------------------------------------------------------------------------------------
# Pieces without Ray


def test_split_covers_the_range_once():
    for total, tasks in [(0, 3), (1, 4), (10, 3), (12, 4), (7, 7), (5, 9)]:
        parts = scale.split(total, tasks)
        assert sum(n for _, n in parts) == total and len(parts) <= max(tasks, 1)
        assert [f for f, _ in parts] == [sum(n for _, n in parts[:i]) for i in range(len(parts))]
        assert max(n for _, n in parts) - min(n for _, n in parts) <= 1
    with pytest.raises(ValueError, match="tasks"):
        scale.split(10, 0)


def test_summaries_merge_like_the_whole_study():
    scn = _validity_scenario("none")
    whole = _core.validity_study(scn, 90, seed=4)["summary"]
    parts = [_core.validity_study(scn, n, seed=4, first=f)["summary"] for f, n in [(0, 31), (31, 1), (32, 58)]]
    assert scale.merge_summaries(parts) == whole
    assert whole["collisions"] > 0  # the counts merged are not all zero
    with pytest.raises(TypeError, match="mean_x"):
        scale.merge_summaries([{"mean_x": 0.5}, {"mean_x": 0.25}])


def test_each_step_of_a_chunked_episode_is_counted_once():
    from ray.rllib.env.single_agent_episode import SingleAgentEpisode

    from safemerge.rllib import episode_step_infos

    steps = [{"cost": float(t)} for t in range(4)]
    first = SingleAgentEpisode()
    first.add_env_reset(observation=np.zeros(2), infos={})
    for info in steps[:3]:
        first.add_env_step(observation=np.zeros(2), action=0, reward=0.0, infos=info)
    second = first.cut()  # as RLlib cuts an episode at the end of a rollout
    second.add_env_step(observation=np.zeros(2), action=0, reward=0.0, infos=steps[3], terminated=True)
    assert episode_step_infos(first) == steps[:3]
    assert episode_step_infos(second, [first]) == steps


def test_the_safety_metrics_need_only_the_info_keys_the_bench_trims_to():
    # `safemerge.bench`'s DICTINFO_KEYS (and docs/ray.md's advice for env_config) claim that these
    # four keys are all SafetyMetrics reads: an episode whose infos hold only them is measured.
    from ray.rllib.env.single_agent_episode import SingleAgentEpisode

    from safemerge.bench import DICTINFO_KEYS
    from safemerge.rllib import SAFETY_METRICS, SafetyMetrics

    class Logger:
        def __init__(self):
            self.values = {}

        def log_value(self, key, value, **_):
            self.values[key] = value

    episode = SingleAgentEpisode()
    episode.add_env_reset(observation=np.zeros(2), infos={})
    for t in range(4):
        info = dict(zip(DICTINFO_KEYS, (float(t == 2), False, t == 3, t >= 1)))
        episode.add_env_step(observation=np.zeros(2), action=0, reward=0.0, infos=info, terminated=t == 3)
    logger = Logger()
    SafetyMetrics().on_episode_end(episode=episode, metrics_logger=logger)
    assert set(logger.values) == set(SAFETY_METRICS)
    assert logger.values["safety/violation_rate"] == 1.0 and logger.values["safety/mean_cost"] == 0.25
    assert logger.values["safety/success_rate"] == 1.0 and logger.values["safety/filter_active_share"] == 0.75
    assert logger.values["safety/collision_rate"] == 0.0


def test_unknown_env_keyword_in_env_config_is_named():
    from safemerge.rllib import check_env_config, ppo_config

    with pytest.raises(ValueError, match="filtr"):
        check_env_config("SafeMerge-v0", {"filtr": "adaptive"})
    with pytest.raises(ValueError, match="filter"):
        ppo_config(env_config={"filter": "bogus"})
    assert check_env_config("SafeMerge-v0", {"filter": "none", "alpha": 2.0}) == {"filter": "none", "alpha": 2.0}


def test_unreachable_ray_address_fails_fast_with_a_clear_message():
    cmd = [sys.executable, "-m", "safemerge.cli", "experiment", "validity", "--trials", "10", "--out", "", "--ray", "127.0.0.1:9"]
    t0 = time.monotonic()
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=120, env={**os.environ, "RAY_ADDRESS": ""})
    assert r.returncode == 2, r.stderr
    assert "cannot reach the Ray cluster at '127.0.0.1:9'" in r.stderr
    assert time.monotonic() - t0 < 120
    with pytest.raises(ValueError, match="nohost"):
        scale.connect("nohost")  # no port


def test_ray_is_refused_for_experiments_that_do_not_split(capsys):
    from safemerge.cli import main

    with pytest.raises(SystemExit) as e:
        main(["experiment", "alpha", "--ray", "--out", ""])
    assert e.value.code == 2 and "--ray" in capsys.readouterr().err
    assert not ray.is_initialized()


# ---------------------------------------------------------------------------------------------
# On a local Ray


def test_validity_on_ray_equals_local_bit_for_bit(ray_local):
    scn = _validity_scenario()
    local = _core.validity_study(scn, 500, seed=7)
    for tasks in (2, 3, 7):
        _assert_same_study(scale.validity_study(scn, 500, seed=7, tasks=tasks), local)
    # The study as the CLI runs it: the same summary and min-distance quantiles.
    a = ex.validity(trials=500, seed=7, ray=True, columns=True)
    b = ex.validity(trials=500, seed=7, columns=True)
    assert a["summary"] == b["summary"] and a["min_distance"] == b["min_distance"]
    np.testing.assert_array_equal(a["columns"]["min_distance"], b["columns"]["min_distance"])


def test_a_killed_task_is_retried_and_no_trial_is_lost_or_doubled(ray_local, tmp_path):
    marker = str(tmp_path / "killed")

    def dies_once(scenario, options, first, count):
        if first > 0 and not os.path.exists(marker):
            open(marker, "w").close()
            os._exit(1)  # the worker process dies mid-task
        return scale._validity_range(scenario, options, first, count)

    scn = _validity_scenario()
    out = scale.validity_study(scn, 300, seed=2, tasks=3, fn=dies_once)
    assert os.path.exists(marker)  # a task did die
    _assert_same_study(out, _core.validity_study(scn, 300, seed=2))
    assert out["summary"]["trials"] == 300


def test_cli_validity_on_ray_prints_the_local_table(ray_local, capsys):
    from safemerge.cli import main

    def table(argv):
        main(argv)
        # Every line but the timings (the last column of a row, the total).
        return [line.rsplit("|", 2)[0] for line in capsys.readouterr().out.splitlines() if "total" not in line]

    argv = ["experiment", "validity", "--trials", "300", "--seed", "1", "--out", ""]
    assert table(argv + ["--ray"]) == table(argv)


def test_sumo_evaluation_on_ray_is_the_local_one_cell_per_task(ray_local):
    """evaluate --env SafeMerge-SUMO-v0 --ray: each cell a task in a Ray worker (libsumo runs one
    simulation per process), the random policy and the env's keywords included: the local rows."""
    pytest.importorskip("libsumo")
    from training.evaluate import evaluate

    run = dict(policies=["random", "constant"], filters=["none", "adaptive"], episodes=2, env="SafeMerge-SUMO-v0", sumo_keywords={"warmup": 5, "safe_set": "ellipse"})
    rows = evaluate(**run, ray=True)
    assert [(r["policy"], r["filter"]) for r in rows] == [("random", "none"), ("random", "adaptive"), ("constant", "none"), ("constant", "adaptive")]
    assert json.dumps(rows) == json.dumps(evaluate(**run))  # NaN (no success) compares equal as text


def test_sumo_study_on_ray_is_the_local_one_cell_per_task(ray_local, capsys, monkeypatch):
    """training/sumo_study.py --ray: each cell a Ray task, SafeMerge-v0's cells beside SUMO's:
    the rows and the table of the local worker processes."""
    pytest.importorskip("libsumo")
    from safemerge import scale
    from training.sumo_study import main

    tasks = []
    run_tasks = scale.run_tasks
    monkeypatch.setattr(scale, "run_tasks", lambda fn, calls, **kw: tasks.append(len(calls)) or run_tasks(fn, calls, **kw))

    argv = ["--episodes", "2", "--rust", "--policies", "random,gap", "--modes", "none,backup", "--cost-steps", "0", "--vec", "", "--workers", "1"]

    def table() -> list:  # the table's lines (libsumo may print a warning of its own)
        return [line for line in capsys.readouterr().out.splitlines() if line.startswith("|")]

    local = main(argv)
    local_table = table()
    on_ray = main(argv + ["--ray"])
    assert [(r["env"], r["policy"], r["filter"]) for r in on_ray] == [(e, p, f) for e in ("SafeMerge-SUMO-v0", "SafeMerge-v0") for p in ("random", "gap") for f in ("none", "backup")]
    assert json.dumps(on_ray) == json.dumps(local)  # NaN (no success) compares equal as text
    assert table() == local_table and len(local_table) == 2 + 8
    assert tasks == [8], "the cells ran on Ray, one task each (no step-cost task with --cost-steps 0)"


@pytest.fixture(scope="module")
def rllib_run(ray_local, tmp_path_factory):
    """RLlib PPO, 2 iterations of 2 env runners x 4 envs x 64 steps (train_rllib)."""
    from training.train_rllib import train

    out = tmp_path_factory.mktemp("rllib")
    result = train(timesteps=1024, num_env_runners=2, num_envs_per_runner=4, rollout_fragment_length=64, seed=0, out=out, progress_bar=False, threads=1)
    return out, result


def test_rllib_ppo_samples_the_rust_vector_env_and_reports_safety(rllib_run):
    from safemerge.rllib import SAFETY_METRICS

    out, result = rllib_run
    config = json.loads((out / "config.json").read_text())
    assert config["iterations"] == 2
    # Each runner samples at least 64 steps x 4 envs a call and fewer than 4 steps more (RLlib's
    # SingleAgentEnvRunner.sample contract): 2 iterations x 2 runners.
    assert config["num_timesteps"] == result["num_timesteps"]
    assert 2 * 2 * 4 * 64 <= config["num_timesteps"] <= 2 * 2 * (4 * 64 + 3)
    assert set(config["safety"]) == set(SAFETY_METRICS)
    for k in ("safety/collision_rate", "safety/violation_rate", "safety/success_rate", "safety/filter_active_share"):
        assert 0.0 <= config["safety"][k] <= 1.0, k
    assert config["safety"]["safety/mean_cost"] >= 0.0
    # A collision (5 m) is below R_safe (8 m): no more collisions than violating episodes.
    assert config["safety"]["safety/collision_rate"] <= config["safety"]["safety/violation_rate"]
    t = config["timings"]
    assert 0.0 < t["sample_s"] < t["wall_s"] and 0.0 < t["learn_s"] < t["wall_s"]
    assert config["versions"]["ray"] == ray.__version__
    assert config["env_kwargs"]["filter"] == "adaptive"
    assert (out / "checkpoint").is_dir()


def test_an_rllib_checkpoint_is_evaluated_beside_the_baselines(rllib_run, tmp_path):
    from training import evaluate
    from training.ray_eval import ray_rows

    out, _ = rllib_run
    argv = ["--policies", "constant", "--models", str(out / "checkpoint"), "--filters", "adaptive", "none", "--episodes", "12"]
    assert evaluate.main(argv + ["--out", str(tmp_path), "--ray"]) == 0
    rows = json.loads((tmp_path / "eval.json").read_text())
    assert [(r["policy"], r["filter"]) for r in rows] == [
        ("constant", "adaptive"), ("constant", "none"), ("rllib_ppo_adaptive", "adaptive"), ("rllib_ppo_adaptive", "none"),
    ]
    assert all(0.0 <= r["collision_rate"] <= 1.0 for r in rows)
    local = evaluate.evaluate(["constant"], [str(out / "checkpoint")], ["adaptive", "none"], episodes=12)
    assert json.dumps(rows) == json.dumps([{k: None if v != v else v for k, v in r.items()} for r in local])  # NaN -> null
    # Split into uneven ranges, the random policy included: the same rows, bit for bit.
    specs, names = ["random", "gap", str(out)], ["random", "gap", "rllib_ppo_adaptive"]
    local = evaluate.evaluate(specs[:2], [specs[2]], ["adaptive"], episodes=12)
    split = ray_rows(specs, names, ["adaptive"], episodes=12, seed=10_000, tasks=4, progress=False)
    assert json.dumps(split) == json.dumps(local)  # NaN (no success) compares equal as text
