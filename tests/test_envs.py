"""Gymnasium and SB3 envs: API checkers, seeding, single/vector equivalence, safety, rendering."""

import re

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.error import ResetNeeded
from gymnasium.utils.env_checker import check_env

import safemerge as sm
from safemerge.envs import SafeMergeVectorEnv


@pytest.mark.parametrize("env_id", list(sm.ENV_IDS))
def test_gymnasium_check_env(env_id):
    env = gym.make(env_id, render_mode="rgb_array")
    check_env(env.unwrapped)
    assert env.spec.max_episode_steps == sm.load_scenario(sm.ENV_IDS[env_id])["steps"]


@pytest.mark.parametrize("env_id", list(sm.ENV_IDS))
def test_sb3_check_env(env_id):
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    sb3_check_env(gym.make(env_id).unwrapped, warn=False)


def _episode(env, seed, n_steps=120, action_seed=0):
    rng = np.random.default_rng(action_seed)
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for _ in range(n_steps):
        obs, r, term, trunc, info = env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
        out.append(np.concatenate([obs, [r, term, trunc, info["u_safe"], info["alpha"]]]))
        if term or trunc:
            break
    return out


def test_reset_seed_is_bit_reproducible():
    env = gym.make("SafeMerge-v0")
    a, b = _episode(env, 11), _episode(env, 11)
    assert len(a) == len(b)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    c = _episode(env, 12)
    assert not all(np.array_equal(x, y) for x, y in zip(a, c))


@pytest.mark.parametrize("action", ["accel", "accel_alpha"])
def test_vector_env_matches_single_envs(action):
    n, seed, steps = 4, 100, 400
    venv = gym.make_vec("SafeMerge-v0", num_envs=n, vectorization_mode="vector_entry_point", action=action)
    assert isinstance(venv.unwrapped, SafeMergeVectorEnv)
    assert venv.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP
    singles = [gym.make("SafeMerge-v0", action=action) for _ in range(n)]
    vobs, _ = venv.reset(seed=seed)
    sobs = [e.reset(seed=seed + i)[0] for i, e in enumerate(singles)]
    np.testing.assert_array_equal(vobs, np.stack(sobs))
    rng = np.random.default_rng(0)
    needs_reset = [False] * n
    episodes_ended = 0
    for _ in range(steps):
        act = rng.uniform(-1, 1, (n, venv.unwrapped.single_action_space.shape[0])).astype(np.float32)
        vobs, vrew, vterm, vtrunc, vinfo = venv.step(act)
        for i, e in enumerate(singles):
            if needs_reset[i]:  # NEXT_STEP autoreset: this step resets env i
                o, _ = e.reset()
                np.testing.assert_array_equal(vobs[i], o)
                assert vrew[i] == 0 and not vterm[i] and not vtrunc[i] and not vinfo["_u_safe"][i]
                needs_reset[i] = False
                continue
            o, r, te, tr, info = e.step(act[i])
            np.testing.assert_array_equal(vobs[i], o)
            assert vrew[i] == r and vterm[i] == te and vtrunc[i] == tr
            assert vinfo["u_safe"][i] == info["u_safe"] and vinfo["alpha"][i] == info["alpha"]
            if te or tr:
                needs_reset[i] = True
                episodes_ended += 1
    assert episodes_ended >= n  # the comparison crossed autoresets


def test_observations_stay_in_space():
    venv = SafeMergeVectorEnv(64)
    obs, _ = venv.reset(seed=0)
    rng = np.random.default_rng(1)
    for _ in range(400):
        assert venv.observation_space.contains(obs)
        obs, *_ = venv.step(rng.uniform(-1, 1, (64, 1)))


def _first_episode_collisions(filter_mode, n, seed=0):
    env = sm.BatchEnv(n, "random", {"mode": filter_mode}, None, seed, "same_step")
    env.reset(seed)
    rng = np.random.default_rng(seed)
    ended = np.zeros(n, bool)
    collided = np.zeros(n, bool)
    while not ended.all():
        _, _, term, trunc, _, _, info = env.step(rng.uniform(-1, 1, (n, 1)))
        collided |= info["collision"] & ~ended
        ended |= term | trunc
    return collided.sum()


def test_random_policy_is_safe_with_backup_filter_and_collides_without():
    # 2000 starts of seeds 0 + i, every one with a way out (the start rule). The look-ahead
    # keeps it; the one-step CBF loses the squeezes among them; without a filter a random
    # policy collides often (README, "Headline results").
    n = 2000
    assert _first_episode_collisions("backup", n) == 0
    assert _first_episode_collisions("adaptive", n) > 0
    assert _first_episode_collisions("none", n) > 0.2 * n


def test_sb3_vec_env_contract():
    from safemerge.sb3 import make_vec_env

    venv = make_vec_env(8, seed=5, filter="adaptive")
    obs = venv.reset()
    assert obs.shape == (8, venv.observation_space.shape[0])
    seen_end = False
    rng = np.random.default_rng(0)
    for _ in range(400):
        obs, rew, dones, infos = venv.step(rng.uniform(-1, 1, (8, 1)))
        assert rew.dtype == np.float32 and len(infos) == 8
        for i in np.flatnonzero(dones):
            seen_end = True
            assert infos[i]["terminal_observation"].shape == obs[i].shape
            assert "TimeLimit.truncated" in infos[i]
    assert seen_end
    # Seeding: env i of the SB3 batch is the single env seeded with seed + i.
    venv.seed(42)
    obs = venv.reset()
    single = gym.make("SafeMerge-v0")
    np.testing.assert_array_equal(obs[3], single.reset(seed=45)[0])


def test_render_rgb_array():
    env = gym.make("SafeMerge-v0", render_mode="rgb_array")
    env.reset(seed=0)
    env.step(env.action_space.sample())
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 3  # road, grass, vehicles


def test_vector_render_and_sb3_images():
    from safemerge.sb3 import make_vec_env

    venv = SafeMergeVectorEnv(3, render_mode="rgb_array")
    venv.reset(seed=0)
    frames = venv.render()
    assert len(frames) == 3 and all(f.dtype == np.uint8 and f.shape[2] == 3 for f in frames)
    assert not np.array_equal(frames[0], frames[1])  # different starts
    images = make_vec_env(2, seed=0).get_images()
    assert len(images) == 2 and images[0].ndim == 3


def test_nan_action_raises_and_leaves_env_unchanged():
    env = gym.make("SafeMerge-v0").unwrapped
    env.reset(seed=3)
    before = env.state()
    with pytest.raises(ValueError, match="action"):
        env.step(np.array([np.nan], dtype=np.float32))
    with pytest.raises(ValueError, match="action"):
        env.step(np.array([np.inf], dtype=np.float32))
    after = env.state()
    np.testing.assert_array_equal(before["positions"], after["positions"])
    # A finite out-of-range action is clipped, identical to the bound.
    a = gym.make("SafeMerge-v0")
    b = gym.make("SafeMerge-v0")
    a.reset(seed=1)
    b.reset(seed=1)
    oa = a.step(np.array([7.0], dtype=np.float32))
    ob = b.step(np.array([1.0], dtype=np.float32))
    np.testing.assert_array_equal(oa[0], ob[0])
    assert oa[4]["u_nominal"] == 3.0


def test_vector_nan_action_raises_and_leaves_envs():
    venv = SafeMergeVectorEnv(4)
    venv.reset(seed=0)
    bad = np.zeros((4, 1))
    bad[2, 0] = np.nan
    with pytest.raises(ValueError, match=r"actions\[2, 0\]"):
        venv.step(bad)
    ref = SafeMergeVectorEnv(4)
    ref.reset(seed=0)
    np.testing.assert_array_equal(venv.step(np.zeros((4, 1)))[0], ref.step(np.zeros((4, 1)))[0])


def test_step_before_reset_raises_gymnasium_error():
    with pytest.raises(ResetNeeded):
        gym.make("SafeMerge-v0").step(np.zeros(1, dtype=np.float32))
    with pytest.raises(ResetNeeded):
        SafeMergeVectorEnv(2).step(np.zeros((2, 1)))


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"filter": "magic"}, "filter"),
        ({"chance": "magic"}, "chance"),
        ({"k_nearest": 0}, "k_nearest"),
        ({"alpha_range": (1.0, 0.5)}, "alpha_range"),
        ({"bogus": 1}, "bogus"),
        ({"eta": 2.0}, "eta"),
        ({"action": "steer"}, "action"),
        ({"render_mode": "ascii"}, "render_mode"),
        ({"reward": {"w_bogus": 1.0}}, "reward"),
        ({"scenario": "nowhere"}, "scenario"),
        ({"others_acc_bounds": (1.0, 2.0)}, "others_acc_bounds"),
        ({"others_acc_bounds": (float("nan"), 0.0)}, "others_acc_bounds"),
    ],
)
# gymnasium.make itself warns about an unknown render_mode before the env raises.
@pytest.mark.filterwarnings("ignore:.*render_mode.*:UserWarning")
def test_bad_make_kwargs(kwargs, field):
    with pytest.raises(ValueError, match=field):
        gym.make("SafeMerge-v0", **kwargs)



@pytest.mark.parametrize(
    "make, own",
    [
        (lambda **kw: gym.make("SafeMerge-v0", **kw), ("scenario", "render_mode")),
        (lambda **kw: gym.make_vec("SafeMerge-v0", num_envs=2, vectorization_mode="vector_entry_point", **kw),
         ("num_envs", "scenario", "render_mode", "max_episode_steps", "info_keys")),
        (lambda **kw: pytest.importorskip("safemerge.sb3").make_vec_env(2, **kw), ("n_envs", "scenario", "render_mode", "info_keys")),
        # A remote env checks its keywords before it connects (no server is listening there).
        (lambda **kw: gym.make("SafeMerge-v0", server="127.0.0.1:1", connect_timeout=0.1, **kw), ("scenario", "server", "connect_timeout")),
    ],
    ids=["make", "make_vec", "sb3", "remote"],
)
def test_an_unknown_keyword_lists_every_keyword_the_env_takes(make, own):
    with pytest.raises(ValueError) as e:
        make(fitler="adaptive")
    message = str(e.value)
    assert message.startswith("unknown keyword `fitler`"), message
    assert "did you mean `filter`?" in message
    listed = re.findall(r"`(\w+)`", message.split("expected one of", 1)[1])
    for k in (*own, *sm._core.FILTER_KEYWORDS, *sm._core.ENV_KEYWORDS):
        assert k in listed, (k, message)


def test_info_keys():
    env = gym.make("SafeMerge-v0")
    env.reset(seed=0)
    *_, info = env.step(env.action_space.sample())
    assert list(info) == list(sm._core.INFO_KEYS)
    for key in ("u_nominal", "u_safe", "alpha", "alpha_min", "filter_active", "feasible", "min_distance", "cost", "collision", "success"):
        assert key in info
    assert info["cost"] in (0.0, 1.0)
    venv = gym.make_vec("SafeMerge-v0", num_envs=2, vectorization_mode="vector_entry_point")
    venv.reset(seed=0)
    *_, vinfo = venv.step(np.zeros((2, 1)))
    assert set(vinfo) == {k for key in sm._core.INFO_KEYS for k in (key, "_" + key)}



def test_info_dicts_are_fresh_and_agree_with_the_vector_envs_columns():
    """The single env's info dict is copied from a stored one each step: a caller's changes to
    one dict do not reach the next, and its values are the vector env's (another code path)."""
    env = gym.make("SafeMerge-v0")
    venv = gym.make_vec("SafeMerge-v0", num_envs=1, vectorization_mode="vector_entry_point")
    env.reset(seed=5)
    venv.reset(seed=5)
    rng = np.random.default_rng(0)
    for k in range(40):
        a = rng.uniform(-1, 1, (1,)).astype(np.float32)
        *_, info = env.step(a)
        *_, vinfo = venv.step(a[None])
        assert list(info) == list(sm._core.INFO_KEYS)
        for key, value in info.items():
            assert type(value) in (float, bool, int), key
            assert value == vinfo[key][0] or (np.isnan(value) and np.isnan(vinfo[key][0])), (k, key)
        info["cost"] = "changed"
        info["extra"] = 1
    *_, info = env.step(np.zeros(1, np.float32))
    assert "extra" not in info and info["cost"] in (0.0, 1.0)

def test_docstring_is_generated_from_the_cores_names_and_layout():
    from safemerge.envs import SafeMergeEnv

    doc = SafeMergeEnv.__doc__
    assert "{" not in doc.replace("reward={...}", "")  # every placeholder filled
    for name in sm._core.FILTER_MODES + sm._core.CHANCE_MODES + sm._core.ACTION_MODES:
        assert f'"{name}"' in doc, name
    assert ", ".join(f"`{k}`" for k in sm._core.INFO_KEYS) in " ".join(doc.split())
    table = [line for line in doc.splitlines() if line.strip().startswith("|") and "---" not in line][1:]
    fields = sm._core.OBS_EGO_FIELDS + sm._core.OBS_VEHICLE_FIELDS
    assert len(table) == len(fields)
    for row, (_, description, scale) in zip(table, fields):
        assert f"| {description} " in row and re.search(re.escape(f"| {scale}") + r" *\|$", row.rstrip()), row
    e = sm.core_configs()[1]
    n = len(sm._core.OBS_EGO_FIELDS) + len(sm._core.OBS_VEHICLE_FIELDS) * e["k_nearest"]
    assert gym.make("SafeMerge-v0").observation_space.shape == (n,)
    assert f"({len(sm._core.OBS_EGO_FIELDS)} + {len(sm._core.OBS_VEHICLE_FIELDS)}*K,)" in doc


def test_human_render_mode_opens_and_closes_a_window():
    pytest.importorskip("pygame")
    env = gym.make("SafeMerge-v0", render_mode="human")
    env.reset(seed=0)
    for _ in range(3):
        assert env.step(env.action_space.sample())[0] in env.observation_space
    env.close()


def test_vector_reset_with_seed_list_and_mask():
    venv = gym.make_vec("SafeMerge-v0", num_envs=3, vectorization_mode="vector_entry_point")
    single = gym.make("SafeMerge-v0")
    obs, _ = venv.reset(seed=[5, None, 7])
    np.testing.assert_array_equal(obs[0], single.reset(seed=5)[0])
    np.testing.assert_array_equal(obs[2], single.reset(seed=7)[0])
    stepped, *_ = venv.step(np.zeros((3, 1), np.float32))
    # reset_mask: only env 1 restarts (with its own seed from the list); the others keep their state.
    obs, _ = venv.reset(seed=[None, 11, None], options={"reset_mask": np.array([False, True, False])})
    np.testing.assert_array_equal(obs[[0, 2]], stepped[[0, 2]])
    np.testing.assert_array_equal(obs[1], single.reset(seed=11)[0])
    # An int seed with a mask seeds env i with seed + i, as Gymnasium's SyncVectorEnv does.
    obs, _ = venv.reset(seed=20, options={"reset_mask": np.array([False, False, True])})
    np.testing.assert_array_equal(obs[2], single.reset(seed=22)[0])
    np.testing.assert_array_equal(obs[0], stepped[0])


@pytest.mark.parametrize(
    "seed, field",
    [([1, -2, 3], r"seed\[1\]"), ([1, 2], "seed"), ([1, 2.5, 3], r"seed\[1\]")],
)
def test_vector_reset_bad_seed_list_names_the_entry_and_changes_nothing(seed, field):
    venv = gym.make_vec("SafeMerge-v0", num_envs=3, vectorization_mode="vector_entry_point")
    before, _ = venv.reset(seed=0)
    with pytest.raises(ValueError, match=field):
        venv.reset(seed=seed)
    after, *_ = venv.step(np.zeros((3, 1), np.float32))
    ref = gym.make_vec("SafeMerge-v0", num_envs=3, vectorization_mode="vector_entry_point")
    ref.reset(seed=0)
    expected, *_ = ref.step(np.zeros((3, 1), np.float32))
    np.testing.assert_array_equal(after, expected)


def test_sb3_sub_env_attributes_and_methods():
    from gymnasium.error import ResetNeeded
    from safemerge.sb3 import SafeMergeVecEnv, make_vec_env

    with pytest.raises(ValueError, match="render_mode"):
        SafeMergeVecEnv(2, render_mode="human")  # SB3 would recurse through env_method("render")
    venv = make_vec_env(3, seed=1, render_mode="rgb_array")
    with pytest.raises(ResetNeeded):
        venv.step(np.zeros((3, 1)))
    venv.reset()
    with pytest.raises(RuntimeError, match="step_async"):
        venv.step_wait()
    assert venv.get_attr("metadata")[0]["render_fps"] == 10
    assert venv.get_attr("filter_config", indices=[2])[0]["mode"] == "adaptive"
    venv.set_attr("level", 7, indices=[1])
    assert venv.get_attr("level", indices=1) == [7]
    with pytest.raises(AttributeError, match="level"):
        venv.get_attr("level")  # env 0 never had it set
    with pytest.raises(AttributeError, match="render_mode"):
        venv.set_attr("render_mode", None)
    frames = venv.env_method("render", indices=[1])
    assert len(frames) == 1
    np.testing.assert_array_equal(frames[0], venv.get_images()[1])
    states = venv.env_method("state", indices=[0, 2])
    single = gym.make("SafeMerge-v0").unwrapped
    single.reset(seed=3)  # env 2 of a batch seeded 1
    np.testing.assert_array_equal(states[1]["positions"], single.state()["positions"])
    assert not np.array_equal(states[0]["positions"], states[1]["positions"])
    assert venv.env_method("get_wrapper_attr", "render_mode") == ["rgb_array"] * 3
    with pytest.raises(AttributeError, match="reset"):
        venv.env_method("reset", indices=[0])


@pytest.mark.parametrize("action", ["accel", "accel_alpha"])
def test_batched_actions_must_have_the_batch_shape(action):
    from safemerge.sb3 import make_vec_env

    venv = gym.make_vec("SafeMerge-v0", num_envs=3, vectorization_mode="vector_entry_point", action=action)
    venv.reset(seed=0)
    d = venv.single_action_space.shape[0]
    bad = [np.zeros((3 * d,)), np.zeros((1, 3 * d)), np.zeros((3, d, 1))] if d == 2 else [np.zeros((1, 3)), np.zeros((3, 2))]
    if d == 2:
        bad.append(np.zeros((d, 3)))  # transposed: would hand env i another env's components
    for a in bad:
        with pytest.raises(ValueError, match=r"actions.*\(3, "):
            venv.step(a)
    venv.step(np.zeros((3, d)))
    if d == 1:
        venv.step(np.zeros(3))  # (N,) is unambiguous when each action is a scalar
    sb3 = make_vec_env(3, seed=0, action=action)
    sb3.reset()
    with pytest.raises(ValueError, match="actions"):
        sb3.step(np.zeros((1, 3 * d)))


def test_vector_info_masks_are_separate_arrays():
    venv = gym.make_vec("SafeMerge-v0", num_envs=2, vectorization_mode="vector_entry_point")
    venv.reset(seed=0)
    *_, info = venv.step(np.zeros((2, 1)))
    info["_alpha"][0] = False
    assert info["_collision"][0]


def test_vector_reset_mask_must_be_bools_of_the_batch_length():
    venv = gym.make_vec("SafeMerge-v0", num_envs=3, vectorization_mode="vector_entry_point")
    venv.reset(seed=0)
    for mask in ([0, 2, 1], [True, False]):
        with pytest.raises(ValueError, match="reset_mask"):
            venv.reset(options={"reset_mask": np.array(mask)})
    with pytest.raises(ValueError, match=r"seed\[0\]"):
        venv.reset(seed=[True, 2, 3])


def test_time_limit_is_gymnasiums_alone_for_the_single_env():
    # Longer than the scenario's own 300 steps: the TimeLimit wrapper decides, in single and vector.
    single = gym.make("SafeMerge-v0", max_episode_steps=320, filter="none")
    vector = gym.make_vec("SafeMerge-v0", num_envs=1, vectorization_mode="vector_entry_point",
                          max_episode_steps=320, filter="none")
    brake = np.array([-1.0], np.float32)
    for env_steps in (_steps_to_truncation_single(single, brake), _steps_to_truncation_vector(vector, brake)):
        assert env_steps == 320


def _steps_to_truncation_single(env, action):
    env.reset(seed=0)
    for k in range(1, 1000):
        _, _, terminated, truncated, _ = env.step(action)
        assert not terminated
        if truncated:
            return k


def _steps_to_truncation_vector(env, action):
    env.reset(seed=0)
    for k in range(1, 1000):
        _, _, terminated, truncated, _ = env.step(action[None, :])
        assert not terminated[0]
        if truncated[0]:
            return k


def test_batched_actions_are_read_the_same_whatever_their_memory_layout():
    """Contiguous float32 and float64 arrays are read directly, other layouts and dtypes through
    numpy's cast: every form of the same actions gives the same step, bit for bit."""
    rng = np.random.default_rng(3)
    actions = rng.uniform(-1, 1, (5, 2)).astype(np.float32)
    forms = [
        actions,
        actions.astype(np.float64),
        np.asfortranarray(actions),
        np.repeat(actions, 2, axis=0)[::2],
        actions.tolist(),
    ]
    results = []
    for a in forms:
        venv = gym.make_vec("SafeMerge-v0", num_envs=5, vectorization_mode="vector_entry_point", action="accel_alpha")
        venv.reset(seed=11)
        results.append(venv.step(a))
    for other in results[1:]:
        for x, y in zip(results[0][:4], other[:4]):
            np.testing.assert_array_equal(x, y)


@pytest.mark.parametrize(
    "action, shape",
    [(0.5, r"\(\)"), (np.float32(0.5), r"\(\)"), (np.zeros((1, 1), np.float32), r"\(1, 1\)"), ([[0.5]], r"\(1, 1\)"), ([0.5, 0.1], r"\(2,\)"), ([], r"\(0,\)")],
)
def test_step_takes_what_the_box_holds_and_refuses_the_rest_unchanged(action, shape):
    """Gymnasium's Box contract: an array-like of shape (1,) (a list is cast, as Box.contains
    casts it); a 0-d scalar, shape (1, 1) or another length is refused with the shape named, and
    the env continues as if the call had not happened."""
    env = gym.make("SafeMerge-v0")
    ref = gym.make("SafeMerge-v0")
    env.reset(seed=4)
    ref.reset(seed=4)
    assert not env.action_space.contains(np.asarray(action, dtype=np.float32))
    before = env.unwrapped.state()
    with pytest.raises(ValueError, match=rf"wrong shape for `action`: got {shape}, expected \(1,\)"):
        env.step(action)
    after = env.unwrapped.state()
    for key in before:
        np.testing.assert_array_equal(before[key], after[key])
    # Lists, float64, float32 (read directly), a strided view and float16 (cast): one action.
    strided = np.array([0.5, 9.0], np.float32)[::2]
    for a in ([0.5], (0.5,), np.array([0.5]), np.array([0.5], np.float32), strided, np.array([0.5], np.float16)):
        assert env.action_space.contains(np.asarray(a, dtype=np.float32))
        x, y = env.step(a), ref.step(np.array([0.5], np.float32))
        np.testing.assert_array_equal(x[0], y[0])
        assert x[1:4] == y[1:4] and x[4] == y[4]


def test_accel_alpha_step_needs_shape_two():
    env = gym.make("SafeMerge-v0", action="accel_alpha")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"got \(1,\), expected \(2,\)"):
        env.step([0.5])
    env.step([0.5, -0.5])


def test_filter_config_is_a_property_everywhere():
    env = gym.make("SafeMerge-v0", filter="paper", alpha=0.7)
    assert env.unwrapped.filter_config == env.unwrapped._core.filter_config
    assert env.unwrapped.filter_config["mode"] == "paper" and env.unwrapped.filter_config["alpha"] == 0.7
    assert sm.BatchEnv(2, "default").filter_config["mode"] == "adaptive"
    assert sm.SafetyFilter(mode="fixed").config["mode"] == "fixed"


def test_a_misspelt_filter_names_the_keyword_the_user_typed():
    with pytest.raises(ValueError, match=r'invalid value for `filter`: "adaptve" \(expected one of "none", "fixed"'):
        gym.make("SafeMerge-v0", filter="adaptve")


def test_render_fps_follows_the_scenarios_dt_in_every_env():
    """One frame per step at real time: render_fps is 1 / dt for the single, vector and SB3 envs."""
    from safemerge.sb3 import make_vec_env

    scn = sm._core.load_scenario("random")
    scn["filter"]["dt"] = 0.05
    assert gym.make("SafeMerge-v0", scenario=scn).metadata["render_fps"] == 20
    venv = gym.make_vec("SafeMerge-v0", num_envs=2, vectorization_mode="vector_entry_point", scenario=scn)
    assert venv.metadata["render_fps"] == 20
    assert make_vec_env(2, seed=0, scenario=scn).get_attr("metadata")[0]["render_fps"] == 20
    assert gym.make("SafeMerge-v0").metadata["render_fps"] == 10


def test_the_classes_render_fps_is_the_default_scenarios_step():
    """Before an env exists (the registry, `make_env.metadata`), render_fps is 1 / dt of the
    default scenario: from the one formula, not a number written twice."""
    from safemerge.envs import SafeMergeEnv, SafeMergeVectorEnv, fps_of_dt

    dt = sm._core.load_scenario("default")["filter"]["dt"]
    for cls in (SafeMergeEnv, SafeMergeVectorEnv):
        assert cls.metadata["render_fps"] == fps_of_dt(dt) == round(1 / dt)
    assert (fps_of_dt(0.04), fps_of_dt(0.1), fps_of_dt(0.3), fps_of_dt(5.0)) == (25, 10, 3, 1)


def test_interactive_env_reports_the_kind_of_every_collision():
    """SafeMerge-Interactive-v0 without a filter at full throttle runs into its humans; every
    info names the kind of its collision by COLLISION_KINDS (0: none), and the kinds are
    those of the step record."""
    env = gym.make("SafeMerge-Interactive-v0", filter="none")
    kinds = []
    for seed in range(40):
        env.reset(seed=seed)
        while True:
            *_, term, trunc, info = env.step(np.ones(1, dtype=np.float32))
            assert (info["collision_kind"] != 0) == info["collision"]
            if info["collision"]:
                kinds.append(sm._core.COLLISION_KINDS[info["collision_kind"]])
            if term or trunc:
                break
    assert len(kinds) > 10 and set(kinds) <= {"ahead", "behind", "side"}
    assert "ahead" in kinds  # full throttle into a vehicle ahead is the ego's own doing
    assert sm._core.COLLISION_KINDS[0] == "none"
