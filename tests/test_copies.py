"""Copies (`copy.deepcopy`, `pickle`) of the env, the simulator and the filter: the whole state, the
RNG stream and the filter's memory included, so that a copy continues bit for bit as the
original; a damaged pickle is a ValueError."""

import copy
import pickle

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import safemerge as sm


def _actions(n, seed, dim=1):
    return np.random.default_rng(seed).uniform(-1, 1, (n, dim)).astype(np.float32)


def _run(env, actions):
    """Steps through `actions`, resetting (without a seed: the stream continues) at an episode's end."""
    out = []
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(a)
        out.append((obs.tobytes(), np.float64(reward).tobytes(), terminated, truncated, _bits(info)))
        if terminated or truncated:
            out.append(("reset", env.reset()[0].tobytes()))
    return out


def _bits(d):
    """A dict's values bit for bit (NaN equal to NaN, -0.0 apart from 0.0)."""
    return {k: np.asarray(v).tobytes() for k, v in d.items()}


def _clones(obj):
    return {"pickle": pickle.loads(pickle.dumps(obj)), "deepcopy": copy.deepcopy(obj)}


@pytest.mark.parametrize("filter_mode", ["adaptive", "paper", "backup"])
def test_gym_env_copies_continue_bit_for_bit(filter_mode):
    env = gym.make("SafeMerge-v0", filter=filter_mode)
    env.reset(seed=7)
    _run(env, _actions(23, 0))  # mid-episode
    clones = _clones(env)
    acts = _actions(200, 1)
    ref = _run(env, acts)
    for how, c in clones.items():
        assert type(c) is type(env) and type(c.unwrapped) is type(env.unwrapped)
        assert _run(c, acts) == ref, how


def test_gym_env_copies_keep_the_wrappers_state():
    """TimeLimit's count and the env's np_random are part of the copy."""
    env = gym.make("SafeMerge-Default-v0", max_episode_steps=40)
    env.reset(seed=1)
    _run(env, _actions(25, 2))
    for how, c in _clones(env).items():
        assert c._elapsed_steps == env._elapsed_steps == 25, how
        assert c.unwrapped.np_random.bit_generator.state == env.unwrapped.np_random.bit_generator.state
        truncated = [c.step(np.zeros(1, np.float32))[3] for _ in range(15)]
        assert truncated == [False] * 14 + [True], how


def test_a_copy_is_independent_of_the_original():
    env = gym.make("SafeMerge-v0")
    env.reset(seed=3)
    c = copy.deepcopy(env)
    before = c.unwrapped.state()
    for _ in range(5):
        env.step(np.ones(1, np.float32))
    after = c.unwrapped.state()
    for key in before:
        np.testing.assert_array_equal(before[key], after[key])


def test_human_render_mode_env_pickles_without_its_window():
    env = gym.make("SafeMerge-v0", render_mode="human")
    env.unwrapped._window = object()  # stands for an open window: not picklable, not state
    c = pickle.loads(pickle.dumps(env))
    assert c.unwrapped._window is None and env.unwrapped._window is not None
    env.unwrapped._window = None


@pytest.mark.parametrize("action", ["accel", "accel_alpha"])
def test_merge_env_copies_continue_bit_for_bit(action):
    env = sm.MergeEnv("random", *sm.core_configs(filter="backup", action=action), 5)
    env.reset(5)
    acts = _actions(260, 3, env.action_dim)
    _run(env, acts[:60])
    clones = _clones(env)
    ref = _run(env, acts[60:])
    for how, c in clones.items():
        assert _run(c, acts[60:]) == ref, how


def test_simulator_copies_continue_bit_for_bit_and_keep_the_stream():
    sim = sm.Simulator("random", filter=sm.SafetyFilter(mode="paper"), seed=9)
    sim.rollout(0.3, 40)
    clones = _clones(sim)
    ref = [_bits(sim.rollout(0.3, 70)), _bits(sim.reset()), _bits(sim.rollout(-1.0, 50))]
    for how, c in clones.items():
        assert c.steps_done == 40, how
        assert [_bits(c.rollout(0.3, 70)), _bits(c.reset()), _bits(c.rollout(-1.0, 50))] == ref, how


def test_filter_copies_keep_the_rules_state():
    """Mode "paper" raises α by the prediction it carries from the previous call; "backup"
    carries its committed maneuver."""
    args = ([0, 0], [20, 0], [1, 0], [[15, 0]], [[15, 0]], 2.0)
    flt = sm.SafetyFilter(mode="paper", alpha=0.5)
    flt.filter(*args)
    fresh = sm.SafetyFilter(mode="paper", alpha=0.5).filter(*args)
    assert fresh.alpha == 0.5  # without the carried state α stays at ᾱ
    for how in ("pickle", "deepcopy"):
        c = _clones(flt)[how]
        a, b = flt.filter(*args), c.filter(*args)
        assert a.alpha > 0.5 and (a.u, a.alpha, a.alpha_min) == (b.u, b.alpha, b.alpha_min), how
    bk = sm.SafetyFilter(mode="backup")
    state = ([0, 0], [20, 0], [1, 0], [[20, 0], [-20, 0]], [[25, 0], [25, 0]], 3.0)
    first = bk.filter(*state)
    assert first.backup != 0
    for how, c in _clones(bk).items():
        assert c.config == bk.config
        a, b = bk.filter(*state), c.filter(*state)
        assert (a.u, a.backup, a.backup_min_distance) == (b.u, b.backup, b.backup_min_distance), how


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**64 - 1), before=st.integers(0, 120), after=st.integers(1, 120), mode=st.sampled_from(sm._core.FILTER_MODES))
def test_pickled_env_continues_bit_for_bit_for_any_seed_and_step(seed, before, after, mode):
    env = gym.make("SafeMerge-v0", filter=mode)
    env.reset(seed=seed)
    acts = _actions(before + after, seed % 2**32)
    _run(env, acts[:before])
    c = pickle.loads(pickle.dumps(env))
    assert _run(c, acts[before:]) == _run(env, acts[before:])


@pytest.mark.parametrize("cls, make", [(sm.MergeEnv, lambda: sm.MergeEnv("default")), (sm.Simulator, lambda: sm.Simulator("default")), (sm.SafetyFilter, lambda: sm.SafetyFilter())])
def test_damaged_or_foreign_states_raise_value_error(cls, make):
    state = make().__reduce__()[1][0]
    assert isinstance(state, bytes)
    others = [m().__reduce__()[1][0] for m in (lambda: sm.MergeEnv("default"), lambda: sm.SafetyFilter()) if not isinstance(m(), cls)]
    for bad in [b"", b"garbage", state[: len(state) // 2], *others]:
        with pytest.raises(ValueError, match="invalid value for `state`"):
            cls._from_state(bad)
    with pytest.raises(ValueError, match="state"):
        cls._from_state("not bytes")
    # Every single damaged byte: a ValueError or a working object, never another error.
    rng = np.random.default_rng(0)
    for i in rng.choice(len(state), size=min(len(state), 150), replace=False):
        damaged = bytearray(state)
        damaged[i] ^= 0xFF
        try:
            obj = cls._from_state(bytes(damaged))
        except ValueError:
            continue
        pickle.loads(pickle.dumps(obj))
