"""The lane-aware safe set, `safe_set="ellipse"`, from Python: the standalone SafetyFilter beside a
car one lane over, the env keywords and scenario table, and bad input."""

import copy
import pickle

import gymnasium as gym
import numpy as np
import pytest

import safemerge as sm

LANE = 3.2  # SUMO's lane spacing (m)


def _pass_beside(flt, steps=60):
    """The ego (x = 0, 20 m/s along x) wants to pass a car 3 m ahead of it on the next lane,
    3.2 m over, at the same speed: ū = 2 m/s² every step, kinematics of the filter's own step.
    Returns the applied actions and the ego's final lead over the car (m)."""
    dt = flt.config["dt"]
    ego, ego_v = np.array([0.0, 0.0]), np.array([20.0, 0.0])
    car, car_v = np.array([3.0, LANE]), np.array([20.0, 0.0])
    us = []
    for _ in range(steps):
        res = flt.filter(ego, ego_v, [1.0, 0.0], [car], [car_v], 2.0)
        us.append(res.u)
        ego_v = ego_v + np.array([res.u * dt, 0.0])
        ego = ego + ego_v * dt
        car = car + car_v * dt
    return np.array(us), ego[0] - car[0]


@pytest.mark.parametrize("mode", ["fixed", "paper", "adaptive"])
def test_the_ellipse_lets_the_ego_pass_a_car_one_lane_over_where_the_circle_brakes(mode):
    us, lead = _pass_beside(sm.SafetyFilter(mode=mode, safe_set="ellipse"))
    # h = 9/64 + 3.2²/2.5² − 1 > 0 throughout; ū is never changed, and the ego passes.
    assert np.all(us == 2.0), us
    assert lead > 10.0, lead
    us_c, lead_c = _pass_beside(sm.SafetyFilter(mode=mode))
    # The circle: 3.2 m over is inside R_safe = 8; the filter brakes the ego behind the car.
    assert us_c[0] < 0.0 and lead_c < -5.0, (us_c[:5], lead_c)


def test_the_ellipse_reports_its_own_barrier():
    flt = sm.SafetyFilter(mode="fixed", safe_set="ellipse", safe_radii=(8.0, 2.5))
    beside = flt.filter([0, 0], [20, 0], [1, 0], [[0, LANE]], [[20, 0]], 0.0)
    assert beside.h == pytest.approx([LANE**2 / 2.5**2 - 1.0]) and beside.feasible
    assert beside.cost_nominal == 0.0
    ahead = flt.filter([0, 0], [20, 0], [1, 0], [[7, 0]], [[20, 0]], 0.0)
    assert ahead.h == pytest.approx([49 / 64 - 1.0]) and not ahead.feasible
    circle = sm.SafetyFilter(mode="fixed").filter([0, 0], [20, 0], [1, 0], [[0, LANE]], [[20, 0]], 0.0)
    assert circle.h == pytest.approx([LANE**2 - 64.0]) and circle.cost_nominal == 1.0


def test_equal_radii_are_the_circle():
    args = ([0, 0], [18, 0.5], [1, 0], [[12, 4], [-14, -2]], [[15, 0], [22, 0]], 1.5)
    for mode in ("fixed", "paper", "adaptive"):
        c = sm.SafetyFilter(mode=mode).filter(*args)
        e = sm.SafetyFilter(mode=mode, safe_set="ellipse", safe_radii=(8.0, 8.0)).filter(*args)
        assert e.u == pytest.approx(c.u) and e.alpha_min == pytest.approx(c.alpha_min)
        assert e.h * 64.0 == pytest.approx(c.h)


def test_the_planar_ellipse_follows_the_heading_and_refuses_a_standing_ego():
    flt = sm.SafetyFilter(safe_set="ellipse")
    res = flt.filter_planar([0, 0], [20, 0], [[3, LANE]], [[20, 0]], [2.0, 0.0])
    assert res.feasible and res.u == pytest.approx([2.0, 0.0], abs=1e-5)
    with pytest.raises(ValueError, match=r"ego_vel.*safe_set"):
        flt.filter_planar([0, 0], [0, 0], [[3, LANE]], [[20, 0]], [2.0, 0.0])


def test_config_copies_and_repr_keep_the_safe_set():
    flt = sm.SafetyFilter(safe_set="ellipse", safe_radii=(9.0, 2.0))
    assert flt.safe_set == "ellipse" and "safe_set='ellipse'" in repr(flt).replace('"', "'")
    cfg = flt.config
    assert cfg["safe_set"] == "ellipse" and list(cfg["safe_radii"]) == [9.0, 2.0]
    assert sm.SafetyFilter(**cfg).config == cfg
    for twin in (copy.deepcopy(flt), pickle.loads(pickle.dumps(flt))):
        assert twin.config == cfg
    assert sm._core.SAFE_SETS == ("circle", "ellipse")
    assert sm.SafetyFilter().config["safe_set"] == "circle"


@pytest.mark.parametrize(
    "kwargs, pattern",
    [
        ({"safe_radii": (0.0, 2.5)}, r"safe_radii`: \[0, 2\.5\]"),
        ({"safe_radii": (8.0, -1.0)}, r"safe_radii`: \[8, -1\]"),
        ({"safe_radii": (float("nan"), 2.5)}, r"safe_radii"),
        ({"safe_radii": (8.0,)}, r"safe_radii"),
        ({"safe_radii": (8.0, 2.5, 1.0)}, r"safe_radii"),
        ({"safe_set": "square"}, r"safe_set`: \"square\""),
        ({"safe_set": "ellipse", "mode": "backup"}, r"safe_set`: \"ellipse\" with mode = \"backup\""),
    ],
)
def test_bad_safe_settings_raise_naming_the_field_and_value(kwargs, pattern):
    with pytest.raises(ValueError, match=pattern):
        sm.SafetyFilter(**kwargs)


def test_env_keywords_and_scenario_table_take_the_safe_set():
    env = gym.make("SafeMerge-v0", safe_set="ellipse", safe_radii=(8.0, 2.0))
    cfg = env.unwrapped.filter_config
    assert cfg["safe_set"] == "ellipse" and list(cfg["safe_radii"]) == [8.0, 2.0]
    env.reset(seed=0)
    *_, info = env.step(np.zeros(1))
    assert info["cost_nominal"] in (0.0, 1.0)
    env.close()
    sim = sm.Simulator(scenario={"filter": {"safe_set": "ellipse", "mode": "fixed"}}, seed=0)
    sim.step(0.0)
    for kwargs, field in (
        ({"filter": "backup", "safe_set": "ellipse"}, "safe_set"),
        ({"safe_set": "oval"}, "safe_set"),
        ({"safe_radii": (8.0, 0.0)}, "safe_radii"),
    ):
        with pytest.raises(ValueError, match=field):
            gym.make("SafeMerge-v0", **kwargs)
    with pytest.raises(ValueError, match="safe_set"):
        sm.Simulator(scenario={"filter": {"safe_set": "ellipse", "mode": "backup"}}, seed=0)


@pytest.mark.parametrize("r_lat", [1.9, 2.0, 2.5, 3.0])
def test_a_car_abreast_under_noise_needs_the_hand_derived_alpha(r_lat):
    """A car abreast at lateral d with the ego's velocity and per-axis velocity noise σ: Δv = 0,
    QΔx = (0, d/r²), A = 0, so the condition α·h ≥ T reads α(d²/r² − 1) ≥ 2zσ·d/r² (k = 2):
    α* = 2zσd / (d² − r²). At d = 3.2 m, σ = 0.2 m/s, η = 0.99 it exceeds ᾱ = 0.5 for r_lat
    above 2.07 m (docs/design.md): the noise, not the geometry, then raises α."""
    from statistics import NormalDist

    d, sigma = LANE, 0.2
    z = NormalDist().inv_cdf(0.99)
    flt = sm.SafetyFilter(mode="adaptive", alpha=0.5, safe_set="ellipse", safe_radii=(8.0, r_lat))
    res = flt.filter(
        ego_pos=[0.0, 0.0], ego_vel=[20.0, 0.0], ego_dir=[1.0, 0.0], others_pos=[[0.0, d]],
        others_vel=[[20.0, 0.0]], u_nominal=0.0, others_noise_cov=[[[sigma**2, 0.0], [0.0, sigma**2]]],
    )
    want = 2.0 * z * sigma * d / (d * d - r_lat * r_lat)
    assert res.alpha_min == pytest.approx(want, rel=1e-9)
    assert res.alpha == pytest.approx(max(0.5, want), rel=1e-9)
    assert res.u == 0.0 and res.feasible
