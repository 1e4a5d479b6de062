"""The vector env's lean Gymnasium layer: `info_keys=`, the `_key` masks, masked resets, and
batch/single equivalence over seeds, sizes and filters (hypothesis)."""

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

import safemerge  # noqa: F401  (registers the ids)
from safemerge import _core
from safemerge.sb3 import SafeMergeVecEnv


def _vec(n, **kw):
    return gym.make_vec("SafeMerge-v0", num_envs=n, vectorization_mode="vector_entry_point", **kw)


def test_info_keys_default_is_every_key_with_its_mask():
    venv = _vec(3)
    venv.reset(seed=0)
    *_, info = venv.step(np.zeros((3, 1), np.float32))
    assert venv.unwrapped.info_keys == _core.INFO_KEYS
    assert set(info) == set(_core.INFO_KEYS) | {"_" + k for k in _core.INFO_KEYS}


def test_info_keys_chooses_the_keys_and_their_values_are_the_full_envs():
    n, keys = 5, ("cost", "collision", "backup", "u_safe")
    full, lean = _vec(n, filter="backup"), _vec(n, filter="backup", info_keys=keys)
    assert lean.unwrapped.info_keys == keys
    full.reset(seed=3)
    lean.reset(seed=3)
    rng = np.random.default_rng(1)
    for _ in range(60):
        act = rng.uniform(-1, 1, (n, 1)).astype(np.float32)
        of, rf, tf, trf, inf = full.step(act)
        ol, rl, tl, trl, inl = lean.step(act)
        np.testing.assert_array_equal(of, ol)
        np.testing.assert_array_equal(rf, rl)
        assert set(inl) == set(keys) | {"_" + k for k in keys}
        for k in keys:
            assert inl[k].dtype == inf[k].dtype, k
            np.testing.assert_array_equal(inl[k], inf[k])
            np.testing.assert_array_equal(inl["_" + k], inf["_" + k])


def test_no_info_keys_gives_an_empty_info():
    venv = _vec(2, info_keys=())
    venv.reset(seed=0)
    assert venv.step(np.zeros((2, 1)))[4] == {}


@pytest.mark.parametrize(
    "bad, shown",
    [(("cost", "costs"), "'costs'"), ("cost", "'cost'"), (("cost", "cost"), "twice"), ((1,), "(1,)")],
)
def test_bad_info_keys_name_the_keyword_and_the_value(bad, shown):
    for make in (lambda: _vec(2, info_keys=bad), lambda: SafeMergeVecEnv(2, info_keys=bad)):
        with pytest.raises(ValueError, match="info_keys") as e:
            make()
        assert shown.strip("'") in str(e.value), str(e.value)


def test_masks_are_separate_writable_arrays_that_mark_the_autoreset_envs():
    n = 6
    venv = _vec(n, info_keys=("cost", "alpha", "collision"), max_episode_steps=3)
    venv.reset(seed=0)
    act = np.zeros((n, 1), np.float32)
    for k in range(4):
        *_, info = venv.step(act)
        # Step 4 is the autoreset step of every env (truncated at step 3): no env holds info.
        want = np.full(n, k < 3)
        for key in ("cost", "alpha", "collision"):
            np.testing.assert_array_equal(info["_" + key], want)
    info["_alpha"][:] = True
    info["_cost"][0] = True
    assert not info["_collision"].any()
    assert info["_cost"].tolist() == [True] + [False] * (n - 1)
    # Gymnasium's own merge of infos writes into the masks in place and keeps the others.
    merged = venv.unwrapped._add_info(info, {"cost": 2.0}, 1)
    assert merged["_cost"][1] and not merged["_collision"][1] and merged["cost"][1] == 2.0


def test_masked_reset_returns_the_current_observation_of_the_other_envs():
    n = 4
    venv = _vec(n)
    venv.reset(seed=5)
    for _ in range(7):
        obs, *_ = venv.step(np.full((n, 1), 0.5, np.float32))
    mask = np.array([False, True, False, True])
    again, _ = venv.reset(seed=50, options={"reset_mask": mask})
    np.testing.assert_array_equal(again[~mask], obs[~mask])
    single = gym.make("SafeMerge-v0")
    np.testing.assert_array_equal(again[1], single.reset(seed=51)[0])
    np.testing.assert_array_equal(again[3], single.reset(seed=53)[0])


def test_sb3_vec_env_info_keys():
    venv = SafeMergeVecEnv(3, info_keys=("cost", "success"))
    assert venv.info_keys == ("cost", "success")
    venv.seed(0)
    venv.reset()
    full = SafeMergeVecEnv(3)
    full.seed(0)
    full.reset()
    ended = 0
    for _ in range(200):
        act = np.zeros((3, 1), np.float32)
        _, _, dones, infos = venv.step(act)
        _, _, _, full_infos = full.step(act)
        for i, (a, b) in enumerate(zip(infos, full_infos)):
            extra = {"terminal_observation", "TimeLimit.truncated"} if dones[i] else set()
            assert set(a) == {"cost", "success"} | extra
            assert a["cost"] == b["cost"] and a["success"] == b["success"]
            assert type(a["cost"]) is float and type(a["success"]) is bool
        ended += int(dones.sum())
    assert ended > 0  # the comparison crossed the end of an episode
    none = SafeMergeVecEnv(2, info_keys=())
    none.reset()
    _, _, _, infos = none.step(np.zeros((2, 1)))
    assert all(set(i) <= {"terminal_observation", "TimeLimit.truncated"} for i in infos)


@settings(max_examples=12, deadline=None)
@given(
    seed=st.integers(0, 2**63),
    n=st.integers(1, 5),
    filt=st.sampled_from(_core.FILTER_MODES),
    keys=st.lists(st.sampled_from(_core.INFO_KEYS), unique=True, max_size=4),
)
def test_vector_env_i_is_single_env_seeded_s_plus_i(seed, n, filt, keys):
    """Env i of the vector env seeded s is `gymnasium.make` seeded s + i, bit for bit, with any
    info_keys, across NEXT_STEP autoresets."""
    steps = 12
    venv = _vec(n, filter=filt, info_keys=tuple(keys), max_episode_steps=steps)
    singles = [gym.make("SafeMerge-v0", filter=filt, max_episode_steps=steps) for _ in range(n)]
    vobs, _ = venv.reset(seed=seed)
    for i, e in enumerate(singles):
        np.testing.assert_array_equal(vobs[i], e.reset(seed=seed + i)[0])
    rng = np.random.default_rng(seed % 1000)
    pending = [False] * n
    for _ in range(2 * steps + 3):
        act = rng.uniform(-1.1, 1.1, (n, 1)).astype(np.float32)
        vobs, vrew, vterm, vtrunc, vinfo = venv.step(act)
        for i, e in enumerate(singles):
            if pending[i]:
                np.testing.assert_array_equal(vobs[i], e.reset()[0])
                assert vrew[i] == 0 and all(not vinfo["_" + k][i] for k in keys)
                pending[i] = False
                continue
            o, r, te, tr, info = e.step(act[i])
            np.testing.assert_array_equal(vobs[i], o)
            assert (vrew[i], vterm[i], vtrunc[i]) == (r, te, tr)
            for k in keys:
                assert vinfo["_" + k][i]
                np.testing.assert_array_equal(vinfo[k][i], info[k])
            pending[i] = te or tr
