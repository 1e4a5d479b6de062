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
    reports a collision with the vehicle ahead, in the step SUMO first reports it; behind the
    backup filter none."""
    env = _lone_ego(filter=mode, ego_s=(-220, -220))
    env.reset(seed=0)
    ls = env.unwrapped.sumo
    ls.vehicle.add("lead", "ramp", typeID="average", departLane="0", departPos=str(ls.vehicle.getLanePosition("ego") + 110), departSpeed="6")

    reported = []  # SUMO's count of ego collisions before each step

    def hold(k):
        reported.append(env.unwrapped.sumo_collisions)
        if k == 1:
            ls.vehicle.setSpeedMode("lead", 0)
            ls.vehicle.setSpeed("lead", 6.0)

    _, reward, terminated, _, info = _run(env, [1.0], 200, hold)
    if mode == "none":
        assert terminated and info["collision"] and KINDS[info["collision_kind"]] == "ahead"
        assert info["min_distance"] < 5.0 and info["cost"] == 1.0 and reward < -5.0
        assert reported[-1] == 0 and env.unwrapped.sumo_collisions == 1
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
    """training/evaluate.py --env SafeMerge-SUMO-v0: the matrix's rows and files; a scenario is
    refused, naming the option."""
    pytest.importorskip("matplotlib")
    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parents[1]))
    from training.evaluate import evaluate, main

    rows = evaluate(["constant"], filters=["none", "backup"], episodes=2, env="SafeMerge-SUMO-v0", out=tmp_path)
    assert [(r["policy"], r["filter"], r["episodes"]) for r in rows] == [("constant", "none", 2), ("constant", "backup", 2)]
    assert {p.name for p in tmp_path.iterdir()} == {"eval.csv", "eval.json", "bars.png", "example.png"}
    assert rows[1]["mean_abs_du"] > 0.0 == rows[0]["mean_abs_du"]
    with pytest.raises(ValueError, match="--scenario"):
        evaluate(["constant"], env="SafeMerge-SUMO-v0", scenario="idm")
    with pytest.raises(SystemExit):
        main(["--env", "SafeMerge-SUMO", "--episodes", "1"])


def test_evaluate_passes_the_sumo_keywords(monkeypatch, capsys):
    """--sumo KEY=VALUE reaches the env (the ellipse lets the ego keep its speed beside cars the
    circle brakes for); a bad keyword, one the matrix sets, or one for SafeMerge-v0 is refused
    before any episode, naming it."""
    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parents[1]))
    from training.evaluate import evaluate, main, sumo_keyword

    assert sumo_keyword("safe_radii=[8, 2.0]") == ("safe_radii", [8, 2.0])
    assert sumo_keyword("safe_set=ellipse") == ("safe_set", "ellipse")
    assert sumo_keyword("collision_distance=null") == ("collision_distance", None)
    run = dict(filters=["adaptive"], episodes=2, env="SafeMerge-SUMO-v0")
    circle, ellipse = (evaluate(["constant"], **run, sumo_keywords={"safe_set": s})[0] for s in ("circle", "ellipse"))
    assert ellipse["mean_abs_du"] != circle["mean_abs_du"]
    assert evaluate(["constant"], **run, sumo_keywords={"safe_set": "circle"}) == [circle]  # the keywords, not chance
    for keywords, name in [({"main_flw": 900}, "main_flw"), ({"main_flow": -1}, "main_flow"), ({"filter": "none"}, "--sumo filter"), ({"safe_radii": [8, "a"]}, "safe_radii")]:
        with pytest.raises(ValueError, match=name):
            evaluate(["constant"], **run, sumo_keywords=keywords)
    with pytest.raises(ValueError, match="--sumo main_flow: only SafeMerge-SUMO-v0"):
        evaluate(["constant"], episodes=1, sumo_keywords={"main_flow": 900})
    with pytest.raises(SystemExit):
        main(["--env", "SafeMerge-SUMO-v0", "--sumo", "safe_set"])
    assert "KEY=VALUE" in capsys.readouterr().err


def _beside_on_the_next_lane(env, behind, speed, steps):
    """Resets `env` (seed 0), puts a main-road car `behind` m behind the ego on the lane beside the
    acceleration lane, 3.2 m over, held at `speed` m/s, keeps both in their lanes, and steps
    u_bar = 0 (the ego keeps its 20 m/s) for up to `steps` steps. Returns the infos."""
    env.reset(seed=0)
    u = env.unwrapped
    ls = u.sumo
    ls.vehicle.setLaneChangeMode("ego", 0)  # the ego stays beside the car
    front = u.state()["pos"][0] - behind + 2.5 + 600.0  # its front bumper; main_up starts at x = -600
    ls.vehicle.add("p", "main", typeID="average", departLane="0", departPos=str(front), departSpeed=str(speed))
    action = sm.policies.Scales.of().to_action(np.zeros(1))[0]
    infos = []
    for k in range(steps):
        if k == 1:
            ls.vehicle.setSpeedMode("p", 0)
            ls.vehicle.setLaneChangeMode("p", 0)
        if "p" in ls.vehicle.getIDList():
            ls.vehicle.setSpeed("p", speed)
        *_, terminated, truncated, info = env.step(action)
        infos.append(info)
        if terminated or truncated:
            break
    return infos


@pytest.mark.parametrize("collision_distance", [None, 5.0])
def test_a_car_passing_on_the_next_lane(collision_distance):
    """A main-road car passes the ego on the lane beside the acceleration lane, 3.2 m to the side,
    5 m/s faster. The centres come closer than a car's length (5 m) and inside R_safe, but the
    1.8 m wide bodies keep 1.4 m apart: no collision. The centre-distance check of
    `collision_distance` = 5 counts it, as a "side" collision."""
    env = _lone_ego(filter="none", ego_s=(-20, -20), collision_distance=collision_distance)
    infos = _beside_on_the_next_lane(env, behind=15.0, speed=25.0, steps=60)
    u = env.unwrapped
    ls = u.sumo
    closest = min(i["min_distance"] for i in infos)
    assert closest < 5.0 and max(i["cost"] for i in infos) == 1.0
    assert env.unwrapped.sumo_collisions == 0
    if collision_distance is None:
        assert len(infos) == 60 and not any(i["collision"] for i in infos)
        assert 3.2 - 1e-6 <= closest < 3.3
        assert ls.vehicle.getPosition("p")[0] > u.state()["pos"][0] + 5.0  # it has passed
    else:
        assert infos[-1]["collision"] and KINDS[infos[-1]["collision_kind"]] == "side"
    env.close()


@pytest.mark.parametrize("safe_set", ["circle", "ellipse"])
def test_the_ellipse_lets_a_car_drive_abreast_on_the_next_lane(safe_set):
    """A main-road car drives abreast of the ego, 3.2 m to the side at the ego's 20 m/s, with
    `adaptive`, u_bar = 0 and no assumed noise (`noise_std` = 0: the geometry alone). The circle
    (R_safe = 8 m) has it inside the safe set and changes the action; the lane-aware ellipse
    (safe_radii [8, 2.5]) has it outside (h = 0.64) and not closing, and the action passes
    unchanged while the two drive abreast."""
    env = _lone_ego(filter="adaptive", ego_s=(-20, -20), safe_set=safe_set, noise_std=0.0)
    infos = _beside_on_the_next_lane(env, behind=0.0, speed=20.0, steps=30)
    assert len(infos) == 30 and infos[2]["min_distance"] < 4.0
    if safe_set == "circle":
        assert max(abs(i["u_safe"] - i["u_nominal"]) for i in infos[2:6]) > 0.5
    else:
        abreast = [i for i in infos[2:] if i["min_distance"] < 4.0]
        assert len(abreast) == 28
        assert max(abs(i["u_safe"] - i["u_nominal"]) for i in abreast) < 1e-9
        assert not any(i["filter_active"] for i in abreast)
    env.close()


def test_the_ellipse_is_refused_with_backup():
    with pytest.raises(ValueError, match="safe_set"):
        gym.make("SafeMerge-SUMO-v0", filter="backup", safe_set="ellipse")


def _frame_of(env):
    frame = env.render()
    assert frame.shape == (240, 800, 3) and frame.dtype == np.uint8
    return frame


def test_render_draws_the_ego_and_the_others_where_sumo_has_them():
    """The picture: the ego (blue: the filter lets u_bar through) a third from the left at its
    5 m x 1.8 m size (20 x 7 px at 4 px/m), a passing car in the others' colour 3.2 m (13 px)
    above it; render before reset refuses."""
    from safemerge.render import EGO_COLOURS, OTHERS_COLOUR

    env = _lone_ego(filter="none", ego_s=(-20, -20), render_mode="rgb_array")
    with pytest.raises(gym.error.ResetNeeded):
        env.render()
    env.reset(seed=0)
    ls = env.unwrapped.sumo
    ls.vehicle.setLaneChangeMode("ego", 0)
    front = env.unwrapped.state()["pos"][0] + 2.5 + 600.0  # beside the ego
    ls.vehicle.add("p", "main", typeID="average", departLane="0", departPos=str(front), departSpeed="20")
    env.step(sm.policies.Scales.of().to_action(np.zeros(1))[0])
    frame = _frame_of(env)
    blue = next(iter(EGO_COLOURS.values()))
    ys, xs = np.nonzero((frame == blue).all(axis=-1))
    body = (abs(xs - 800 / 3) < 12) & (abs(ys - np.median(ys)) < 8)  # not its R_safe/2 ring (16 px)
    ys, xs = ys[body], xs[body]
    assert 90 <= len(ys) <= 140  # the body's inside (20 x 7 px, less its blended edge)
    assert abs(xs.mean() - 800 / 3) < 1.5 and xs.max() - xs.min() >= 17 and ys.max() - ys.min() <= 7
    oy, ox = np.nonzero((frame == OTHERS_COLOUR).all(axis=-1))
    beside = (abs(ox - xs.mean()) < 12) & (oy < ys.min())
    assert beside.sum() >= 80 and abs(oy[beside].mean() - ys.mean() + 12.8) < 1.5
    assert "white tick: end of the acceleration lane" in dict(env.unwrapped.render_key)  # the GIF's key
    env.close()


@pytest.mark.parametrize("suffix", [".gif", ".png"])
def test_safemerge_render_writes_a_sumo_episode(tmp_path, suffix):
    """`safemerge render --env SafeMerge-SUMO-v0`: one frame per step and the start's."""
    PIL = pytest.importorskip("PIL.Image")
    from safemerge.cli import main

    out = tmp_path / f"sumo{suffix}"
    assert main(["render", "--env", "SafeMerge-SUMO-v0", "--filter", "backup", "--steps", "4", "--seed", "3", "--out", str(out)]) == 0
    with PIL.open(out) as im:
        assert im.format == suffix[1:].upper() and im.n_frames == 5 and im.size == (800, 240)
    assert out.stat().st_size > 1000


@pytest.mark.parametrize(
    "argv, name",
    [
        (["--out", "sumo.jpg"], "--out"),
        (["--env", "SafeMerge-SUMO"], "--env"),
        (["--steps", "-1"], "--steps"),
        (["--filter", "circle"], "--filter"),
        (["--policy", "no/such/model.zip"], "policy"),
    ],
)
def test_safemerge_render_names_a_bad_argument(tmp_path, capsys, argv, name):
    from safemerge.cli import main

    full = ["render", "--env", "SafeMerge-SUMO-v0", "--steps", "2", "--out", str(tmp_path / "x.gif"), *argv]
    with pytest.raises(SystemExit) as stop:
        main(full)
    assert stop.value.code == 2
    err = capsys.readouterr().err
    assert name in err and argv[1] in err
    assert list(tmp_path.iterdir()) == []
