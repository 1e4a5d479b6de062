"""The simulator: determinism, scenarios, records and bad input."""

import re

import numpy as np
import pytest

import safemerge as sm


def test_seeded_rollouts_are_bit_identical():
    a = sm.Simulator("default", seed=7).rollout(0.5, 200)
    b = sm.Simulator("default", seed=7).rollout(0.5, 200)
    c = sm.Simulator("default", seed=8).rollout(0.5, 200)
    for key in a:
        np.testing.assert_array_equal(a[key], b[key])
    assert not np.array_equal(a["positions"], c["positions"])


def test_reset_with_seed_reproduces_and_without_continues():
    sim = sm.Simulator("default", seed=3)
    first = sim.rollout(0.0, 50)["positions"]
    sim.reset(seed=3)
    again = sim.rollout(0.0, 50)["positions"]
    np.testing.assert_array_equal(first, again)
    sim.reset()
    other = sim.rollout(0.0, 50)["positions"]
    assert not np.array_equal(first, other)


def test_rollout_with_callable_policy_and_record_fields():
    sim = sm.Simulator("default", seed=0)
    seen = []

    def policy(state):
        seen.append(state["ego_v"])
        return 1.0

    tr = sim.rollout(policy, 20)
    assert len(seen) == 20
    assert tr["positions"].shape == (21, 2, 2)
    assert tr["distances"].shape == (21, 1)
    assert tr["u"].shape == (20,) and np.all(np.isfinite(tr["u"]))
    rec = sim.step(0.0)
    for key in ("u", "alpha", "alpha_min", "feasible", "active", "alpha_dt_exceeds", "min_distance", "collision", "distances", "positions"):
        assert key in rec


def test_adaptive_filter_keeps_default_scenario_safe_and_none_collides():
    flt = sm.SafetyFilter(mode="adaptive")
    tr = sm.Simulator("default", filter=flt, seed=0).rollout(None, 300)
    assert tr["distances"].min() > 5.0 and not tr["collision"].any()
    none = sm.Simulator("default", filter=sm.SafetyFilter(mode="none"), seed=0).rollout(None, 300)
    assert none["collision"].any()


def test_scenario_sources():
    assert "default" in sm.scenario_names() and "random" in sm.scenario_names()
    full = sm.load_scenario("default")
    assert full["filter"]["r_safe"] == 8.0
    sim = sm.Simulator({"steps": 10, "vehicles": [{"lane": "ramp", "s": -40.0, "v": 18.0}]}, seed=0)
    assert sim.n_others == 1


def test_scenario_file_path(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text('steps = 5\n[ego]\nv = 10.0\n')
    sim = sm.Simulator(p, seed=0)
    assert sim.step(0.0)["ego_v"] == pytest.approx(10.0)


@pytest.mark.parametrize(
    "scenario, field",
    [
        ({"bogus": 1}, "bogus"),
        ({"ego": {"v": -1.0}}, "ego.v"),
        ({"filter": {"eta": 1.5}}, "eta"),
        ({"vehicles": [{"lane": "sidewalk"}]}, "vehicles"),
        ({"vehicles": [{"noise": {"cov": [[1.0, 2.0], [2.0, 1.0]]}}]}, "vehicles\\[0\\].noise.cov"),
        ({"road": {"ramp_angle_deg": 95.0}}, "ramp_angle_deg"),
        ("no_such_scenario", "scenario"),
    ],
)
def test_bad_scenarios_name_the_field(scenario, field):
    with pytest.raises(ValueError, match=field):
        sm.Simulator(scenario)


def test_bad_step_input_leaves_state():
    sim = sm.Simulator("default", seed=0)
    before = sim.reset(seed=0)["positions"]
    with pytest.raises(ValueError, match="u_nominal"):
        sim.step(float("nan"))
    with pytest.raises(ValueError, match="alpha_nominal"):
        sim.step(0.0, -1.0)
    assert sim.steps_done == 0
    np.testing.assert_array_equal(sim.reset(seed=0)["positions"], before)


DECISIONS = ("u_nominal", "u", "alpha", "alpha_min", "active", "feasible", "alpha_dt_exceeds", "backup", "backup_accepted", "backup_min_distance", "cost_nominal")


@pytest.mark.parametrize("mode", sm._core.FILTER_MODES)
@pytest.mark.parametrize("steps", [0, 1, 37])
def test_rollout_rows_decisions_t_states_t_plus_one_no_nan(mode, steps):
    sim = sm.Simulator("default", filter=sm.SafetyFilter(mode=mode), seed=2)
    tr = sim.rollout(0.5, steps)
    m = sim.n_others
    for key, col in tr.items():
        rows = steps if key in DECISIONS else steps + 1
        assert col.shape[0] == rows, key
        if col.dtype.kind == "f":
            assert not np.isnan(col).any(), key
    assert set(DECISIONS) <= set(tr)
    assert tr["positions"].shape == (steps + 1, m + 1, 2) and tr["h"].shape == (steps + 1, m)
    assert tr["time"][0] == 0.0


def test_rollout_row_k_is_the_decision_taken_in_state_k():
    """Row k of the decision columns is what `step` returned for the step out of state k; row k
    of the state columns is the state `reset`/`step` left."""
    policy = lambda state: 2.0 * np.sin(state["ego_s"])  # noqa: E731, depends on the state
    tr = sm.Simulator("default", filter=sm.SafetyFilter(mode="paper"), seed=5).rollout(policy, 30, alpha_nominal=0.4)
    sim = sm.Simulator("default", filter=sm.SafetyFilter(mode="paper"), seed=5)
    state = sim.reset(seed=5)
    assert tr["ego_s"][0] == state["ego_s"]
    for k in range(30):
        rec = sim.step(policy(state), 0.4)
        for key in DECISIONS:
            assert tr[key][k] == rec[key], (k, key)
        for key in ("time", "ego_s", "ego_v", "min_distance", "collision"):
            assert tr[key][k + 1] == rec[key], (k, key)
        np.testing.assert_array_equal(tr["positions"][k + 1], rec["positions"])
        state = rec
    assert tr["u"].mean() == pytest.approx(np.mean([tr["u"][k] for k in range(30)]))


def test_study_traces_are_the_simulators_rollout_without_a_placeholder_row():
    """`_core.trace` and `validity_trial_trace` return `Simulator.rollout`'s dict: T + 1 rows of
    states, T rows of decisions, no NaN row 0 (it once held placeholders)."""
    tr = sm._core.trace("default", u_nominal=0.5, steps=10, stop_at_collision=False)
    ref = sm.Simulator("default", seed=0).rollout(0.5, 10, stop_at_collision=False)
    assert set(tr) == set(ref)
    for key in ref:
        np.testing.assert_array_equal(tr[key], ref[key], err_msg=key)
    decisions = ("u_nominal", "u", "alpha", "alpha_min", "active", "feasible", "backup_min_distance")
    assert all(tr[k].shape == (10,) for k in decisions) and tr["ego_s"].shape == (11,)
    assert all(np.isfinite(tr[k]).all() for k in ("u_nominal", "u", "alpha", "alpha_min"))
    assert tr["u"][0] == ref["u"][0] and tr["u"].mean() == pytest.approx(np.mean(ref["u"]))
    replay = sm._core.validity_trial_trace("validity", 0)["trace"]
    assert len(replay["u"]) == len(replay["time"]) - 1 and np.isfinite(replay["u"]).all()


@pytest.mark.parametrize("value", [-1, 1.5, True, "3", 2**64])
@pytest.mark.parametrize(
    "call, name",
    [
        (lambda v: sm.Simulator("default").rollout(0.0, v), "steps"),
        (lambda v: sm.Simulator("default", seed=v), "seed"),
        (lambda v: sm.Simulator("default").reset(seed=v), "seed"),
        (lambda v: sm.MergeEnv("default", seed=v), "seed"),
        (lambda v: sm.MergeEnv("default").reset(seed=v), "seed"),
        (lambda v: sm.BatchEnv(v, "default"), "num_envs"),
        (lambda v: sm.BatchEnv(2, "default", seed=v), "seed"),
        (lambda v: sm.BatchEnv(2, "default").reset(seed=v), "seed"),
        (lambda v: sm.BatchEnv(2, "default").state_env(v), "index"),
        (lambda v: sm._core.trace("default", steps=v), "steps"),
        (lambda v: sm._core.trace("default", seed=v), "seed"),
        (lambda v: sm._core.validity_study("default", v), "trials"),
        (lambda v: sm._core.validity_study("default", 1, chunk=v), "chunk"),
        (lambda v: sm._core.validity_trial_trace("validity", v), "index"),
    ],
)
def test_unsigned_arguments_name_themselves_and_the_value(call, name, value):
    with pytest.raises(ValueError, match=rf"invalid value for `{name}`: {re.escape(repr(value))} \(expected an int"):
        call(value)


def test_unsigned_arguments_take_numpy_ints_and_a_refused_steps_leaves_the_state():
    sim = sm.Simulator("default", seed=np.uint8(4))
    before = sim.reset(seed=4)
    with pytest.raises(ValueError, match="steps"):
        sim.rollout(0.0, -1)
    assert sim.steps_done == 0
    tr = sim.rollout(0.0, np.int64(3))
    assert tr["u"].shape == (3,) and tr["ego_s"][0] == before["ego_s"]


@pytest.mark.parametrize(
    "make",
    [
        lambda **kw: sm.Simulator("random", **kw).rollout(0.0, 5)["positions"],
        lambda **kw: sm._core.MergeEnv("random", **kw).reset(),
        lambda **kw: sm._core.BatchEnv(2, "random", **kw).reset(),
    ],
    ids=["Simulator", "MergeEnv", "BatchEnv"],
)
def test_seed_none_draws_fresh_entropy_and_a_seed_reproduces(make):
    """Gymnasium's convention: a constructor given no seed is seeded from the OS's entropy (two
    such objects start apart, and apart from seed 0); an explicit seed reproduces exactly."""
    assert np.array_equal(make(seed=7), make(seed=7))
    assert not np.array_equal(make(seed=7), make(seed=8))
    fresh = [make(), make(), make(seed=None)]
    zero = make(seed=0)
    for i, a in enumerate(fresh):
        assert not np.array_equal(a, zero)
        assert not any(np.array_equal(a, b) for b in fresh[i + 1 :])
