"""The simulator: determinism, scenarios, records and bad input."""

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
    assert np.isnan(tr["u"][0]) and np.all(np.isfinite(tr["u"][1:]))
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
