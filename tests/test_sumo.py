"""SafeMerge-SUMO-v0: SUMO's traffic around the project's ego and filter (skipped without libsumo)."""

import os
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("libsumo")

import gymnasium as gym  # noqa: E402
from gymnasium.utils.env_checker import check_env  # noqa: E402

import safemerge as sm  # noqa: E402
import safemerge.policies  # noqa: E402,F401
from safemerge.sumo_env import SafeMergeSumoEnv  # noqa: E402

KINDS = sm._core.COLLISION_KINDS


def _tmp_entries() -> set:
    return {n for n in os.listdir("/tmp") if "sumo" in n.lower() or "safemerge" in n.lower()} if os.path.isdir("/tmp") else set()


@pytest.fixture(scope="module", autouse=True)
def no_stray_tmp_files():
    before = _tmp_entries()
    yield
    assert _tmp_entries() - before == set()


@pytest.fixture(autouse=True)
def closes_its_envs(monkeypatch):
    """Every env a test makes is closed after it, failed or not (libsumo holds one per process)."""
    made = []
    init = SafeMergeSumoEnv.__init__

    def tracked(self, *a, **kw):
        init(self, *a, **kw)
        made.append(self)

    monkeypatch.setattr(SafeMergeSumoEnv, "__init__", tracked)
    yield
    for env in made:
        env.close()


def _run(env, action, steps=300, each=None):
    for k in range(steps):
        if each is not None:
            each(k)
        obs, reward, terminated, truncated, info = env.step(np.asarray(action, np.float32))
        if terminated or truncated:
            break
    return obs, reward, terminated, truncated, info


def _lone_ego(**kw):
    return gym.make("SafeMerge-SUMO-v0", main_flow=0, warmup=0, ego_v=(20, 20), **kw)


@pytest.mark.parametrize("mode", ["none", "backup"])
def test_full_throttle_into_a_slower_leader(mode):
    """Full throttle behind a leader at 6 m/s on the ramp: without the filter the project's check
    reports a collision with the vehicle ahead (SUMO reports it too); behind the backup filter none."""
    env = _lone_ego(filter=mode, ego_s=(-220, -220))
    env.reset(seed=0)
    ls = env.unwrapped.sumo
    ls.vehicle.add("lead", "ramp", typeID="average", departLane="0", departPos=str(ls.vehicle.getLanePosition("ego") + 110), departSpeed="6")

    def hold(k):
        if k == 1:
            ls.vehicle.setSpeedMode("lead", 0)
            ls.vehicle.setSpeed("lead", 6.0)

    _, reward, terminated, _, info = _run(env, [1.0], 200, hold)
    if mode == "none":
        assert terminated and info["collision"] and KINDS[info["collision_kind"]] == "ahead"
        assert info["min_distance"] < 5.0 and info["cost"] == 1.0 and reward < -5.0
        assert env.unwrapped.sumo_collisions >= 1
    else:
        assert not info["collision"] and env.unwrapped.sumo_collisions == 0
    env.close()


@pytest.mark.parametrize("cooperative", [True, False])
def test_main_road_driver_yields(cooperative):
    """A main-road driver 10 m behind the ego at its speed, a car beside it on the left lane so it
    cannot move over: a cooperative one (lcCooperative = lcCooperativeSpeed = 1) slows down and the
    ego, at constant speed, merges in front of it; a selfish one (0) keeps its speed and the ego
    stops at the acceleration lane's end, a failed merge."""
    c = 1.0 if cooperative else 0.0
    env = _lone_ego(filter="none", ego_s=(-150, -150), population={"d": {"lcCooperative": c, "lcCooperativeSpeed": c, "sigma": 0.0, "speedDev": 0.0}})
    env.reset(seed=0)
    u = env.unwrapped
    ls = u.sumo
    front = u.state()["pos"][0] - 10.0 + 2.5 + 600.0  # main_up starts at x = -600
    ls.vehicle.add("h", "main", typeID="d", departLane="0", departPos=str(front), departSpeed="20")
    ls.vehicle.add("b", "main", typeID="d", departLane="1", departPos=str(front), departSpeed="20")
    speeds = []

    def each(k):
        if k == 1:
            for w in "hb":
                ls.vehicle.setMaxSpeed(w, 20.0)
            ls.vehicle.setLaneChangeMode("b", 0)
        if "h" in ls.vehicle.getIDList():
            speeds.append(ls.vehicle.getSpeed("h"))

    action = sm.policies.Scales.of().to_action(np.zeros(1))[0]  # u_bar = 0
    _, _, terminated, _, info = _run(env, action, 300, each)
    assert terminated and not info["collision"]
    if cooperative:
        assert info["success"] and min(speeds) < 18.0
        assert u.state()["pos"][0] > ls.vehicle.getPosition("h")[0]
    else:
        assert not info["success"] and min(speeds) > 19.9
        assert u.state()["lane"] == "merge_zone_0" and u.state()["v"] == 0.0
    env.close()


def test_seeding_reproduces_the_trajectory():
    env = gym.make("SafeMerge-SUMO-v0", warmup=10, filter="adaptive")
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (60, 1)).astype(np.float32)

    def trajectory(seed):
        obs, _ = env.reset(seed=seed)
        out = [obs]
        for a in actions:
            obs, r, te, tr, info = env.step(a)
            out.append(np.append(obs, [r, info["u_safe"]]))
            if te or tr:
                break
        return np.concatenate(out)

    a, b, c = trajectory(5), trajectory(5), trajectory(6)
    assert np.array_equal(a, b)
    assert a.shape != c.shape or not np.array_equal(a, c)
    env.close()


def test_check_env_and_the_keys_of_safemerge_v0():
    env = gym.make("SafeMerge-SUMO-v0", warmup=5)
    check_env(env.unwrapped, skip_render_check=True)
    ref = gym.make("SafeMerge-v0")
    assert env.observation_space == ref.observation_space and env.action_space == ref.action_space
    env.reset(seed=1)
    _, _, _, _, info = env.step(env.action_space.sample())
    ref.reset(seed=1)
    _, _, _, _, ref_info = ref.step(ref.action_space.sample())
    assert list(info) == list(ref_info) == list(sm._core.INFO_KEYS)
    assert [type(v) for v in info.values()] == [type(v) for v in ref_info.values()]
    env.close()


@pytest.mark.parametrize(
    "kw, name",
    [
        ({"main_flw": 100}, "main_flw"),
        ({"main_flow": -1}, "main_flow"),
        ({"ego_s": (-10, -100)}, "ego_s"),
        ({"population": {"a": {"sigma": 2.0}}}, "population['a']['sigma']"),
        ({"population": {"a": {"lcCoop": 1.0}}}, "lcCoop"),
        ({"filter": "bogus"}, "filter"),
        ({"k_nearest": 0}, "k_nearest"),
        ({"sumo_args": "--foo"}, "sumo_args"),
        ({"render_mode": "human"}, "render_mode"),
    ],
)
def test_keyword_errors_name_the_keyword(kw, name):
    with pytest.raises(ValueError, match=name.replace("[", r"\[").replace("]", r"\]")):
        SafeMergeSumoEnv(**kw)


def test_options_sumo_refuses_name_sumo_args():
    env = SafeMergeSumoEnv(warmup=0, sumo_args=("--step-length", "0.2"))  # the env sets it already
    with pytest.raises(ValueError, match="sumo_args"):
        env.reset(seed=0)
    env.close()
    ok = SafeMergeSumoEnv(warmup=0)
    ok.reset(seed=0)  # the failed start left nothing behind
    ok.close()


def test_one_simulation_per_process():
    a, b = SafeMergeSumoEnv(warmup=0), SafeMergeSumoEnv(warmup=0)
    a.reset(seed=0)
    with pytest.raises(RuntimeError, match="one simulation per process"):
        b.reset(seed=0)
    a.close()
    b.reset(seed=0)
    b.close()


def test_make_vec_two_processes_and_nothing_left_behind():
    envs = gym.make_vec("SafeMerge-SUMO-v0", num_envs=2, warmup=5)
    assert isinstance(envs, gym.vector.AsyncVectorEnv)
    obs, _ = envs.reset(seed=3)
    assert obs.shape == (2, envs.single_observation_space.shape[0])
    for _ in range(20):
        obs, reward, terminated, truncated, info = envs.step(envs.action_space.sample())
    assert obs.shape[0] == 2 and "collision" in info and "_collision" in info
    procs = list(envs.processes)
    envs.close()
    assert not any(p.is_alive() for p in procs)
    single = gym.make("SafeMerge-SUMO-v0", warmup=5)
    first, _ = single.reset(seed=4)
    single.close()
    again = gym.make_vec("SafeMerge-SUMO-v0", num_envs=2, warmup=5)
    obs, _ = again.reset(seed=3)
    again.close()
    assert np.array_equal(obs[1], first)  # env i of a batch seeded s is the single env seeded s + i


def test_evaluate_takes_the_sumo_env(monkeypatch, tmp_path):
    """training/evaluate.py --env SafeMerge-SUMO-v0: the matrix's rows and files; a scenario or
    Ray is refused, naming the option."""
    pytest.importorskip("matplotlib")
    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parents[1]))
    from training.evaluate import evaluate, main

    rows = evaluate(["constant"], filters=["none", "backup"], episodes=2, env="SafeMerge-SUMO-v0", out=tmp_path)
    assert [(r["policy"], r["filter"], r["episodes"]) for r in rows] == [("constant", "none", 2), ("constant", "backup", 2)]
    assert {p.name for p in tmp_path.iterdir()} == {"eval.csv", "eval.json", "bars.png", "example.png"}
    assert rows[1]["mean_abs_du"] > 0.0 == rows[0]["mean_abs_du"]
    with pytest.raises(ValueError, match="--scenario"):
        evaluate(["constant"], env="SafeMerge-SUMO-v0", scenario="idm")
    with pytest.raises(ValueError, match="--ray"):
        evaluate(["constant"], env="SafeMerge-SUMO-v0", ray=True)
    with pytest.raises(SystemExit):
        main(["--env", "SafeMerge-SUMO", "--episodes", "1"])
