"""The SafetyFilter's Python API: hand-derived values, shapes, bounds and bad input."""

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from statistics import NormalDist

import safemerge as sm


def test_hand_derived_terms_ego_behind_faster():
    # Δx = (-15, 0), Δv = (5, 0), no noise: A = -2·0.1·(-15) = 3, T = -2·(-15)·5 = 150,
    # h = 225 - 64 = 161, b(1) = 11; α_feasible = (U_min·A + T)/h = 135/161, α_active = 159/161.
    flt = sm.SafetyFilter(mode="fixed", alpha=1.0)
    res = flt.filter([0, 0], [20, 0], [1, 0], [[15, 0]], [[15, 0]], 2.0)
    assert res.a == pytest.approx([3.0])
    assert res.b == pytest.approx([11.0])
    assert res.h == pytest.approx([161.0])
    assert res.alpha_feasible == pytest.approx([135 / 161])
    assert res.alpha_active == pytest.approx([159 / 161])
    assert res.u == pytest.approx(2.0) and not res.active and res.feasible
    # ū = 3 = U_max exceeds b/A = 11/3? No (3 < 3.67): still inactive; at α = 0.5, b = -69.5 -> u <= -23 infeasible.
    flt2 = sm.SafetyFilter(mode="fixed", alpha=0.5)
    res2 = flt2.filter([0, 0], [20, 0], [1, 0], [[15, 0]], [[15, 0]], 2.0)
    assert not res2.feasible
    assert -5.0 <= res2.u <= 3.0


def test_exact_and_paper_chance_factor_with_noise():
    # Δx = (0, 10) ⟂ dir: A = 0. S = 2·I·0.25 -> ΔxᵀSΔx = 50, z = Φ⁻¹(0.99).
    z = NormalDist().inv_cdf(0.99)
    cov = [[[0.25, 0.0], [0.0, 0.25]]]
    for chance, k in (("exact", 2.0), ("paper", 1.0)):
        flt = sm.SafetyFilter(chance=chance, mode="fixed")
        res = flt.filter([0, 10], [20, 0], [1, 0], [[0, 0]], [[20, 0]], 0.0,
                         ego_noise_cov=[[0.25, 0], [0, 0.25]], others_noise_cov=cov)
        t = k * z * math.sqrt(50.0)
        assert res.a == pytest.approx([0.0])
        assert res.b == pytest.approx([1.0 * 36.0 - t])
        assert res.alpha_feasible == pytest.approx([t / 36.0])


def test_others_acc_enters_as_relative_velocity():
    # u_m = (2, 0) for the vehicle ahead is Δv − u_m·Δt: Δv = 5 − 0.2 = 4.8, T = 2·15·4.8 = 144.
    flt = sm.SafetyFilter(mode="fixed")
    res = flt.filter([0, 0], [20, 0], [1, 0], [[15, 0]], [[15, 0]], 0.0, others_acc=[[2.0, 0.0]])
    assert res.b == pytest.approx([161.0 - 144.0])


def test_no_other_vehicles():
    flt = sm.SafetyFilter()
    res = flt.filter([0, 0], [20, 0], [1, 0], np.zeros((0, 2)), np.zeros((0, 2)), 9.0)
    assert res.u == 3.0 and res.alpha_min == 0.0 and res.feasible and res.a.shape == (0,)
    res = flt.filter([0, 0], [20, 0], [1, 0], [], [], -1.0)
    assert res.u == -1.0


def test_planar_returns_2d_action():
    flt = sm.SafetyFilter()
    res = flt.filter_planar([0, 0], [20, 0], [[15, 0]], [[15, 0]], [3.0, 0.0])
    assert res.u.shape == (2,)
    assert np.all(res.u >= -5) and np.all(res.u <= 3)
    assert res.a[0] * res.u[0] <= res.b[0] + 1e-6


def test_paper_mode_is_stateful_and_resets():
    flt = sm.SafetyFilter(mode="paper", alpha=0.5)
    args = ([0, 0], [20, 0], [1, 0], [[15, 0]], [[15, 0]], 2.0)
    first = flt.filter(*args)
    second = flt.filter(*args)
    assert first.alpha == 0.5
    assert second.alpha > 0.5  # raised by the prediction of step 1
    flt.reset()
    assert flt.filter(*args).alpha == 0.5


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"eta": 1.0}, "eta"),
        ({"eta": 0.0}, "eta"),
        ({"r_safe": 0.0}, "r_safe"),
        ({"dt": -0.1}, "dt"),
        ({"u_min": 3.0, "u_max": 3.0}, "u_min"),
        ({"alpha": float("nan")}, "alpha"),
        ({"mode": "bogus"}, "mode"),
        ({"chance": "approx"}, "chance"),
        ({"v_max": float("inf")}, "v_max"),
    ],
)
def test_bad_config_names_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        sm.SafetyFilter(**kwargs)


@pytest.mark.parametrize(
    "override, field",
    [
        ({"ego_pos": [0.0, float("nan")]}, "ego_pos"),
        ({"ego_pos": [0.0, 0.0, 1.0]}, "ego_pos"),
        ({"ego_dir": [0.0, 0.0]}, "ego_dir"),
        ({"others_pos": [[1.0, 2.0, 3.0]]}, "others_pos"),
        ({"others_vel": [[1.0, 2.0], [3.0, 4.0]]}, "others_vel"),
        ({"u_nominal": float("inf")}, "u_nominal"),
        ({"ego_noise_cov": [[1.0, 0.5], [0.0, 1.0]]}, "ego_noise_cov"),
        ({"ego_noise_cov": [[-1.0, 0.0], [0.0, 1.0]]}, "ego_noise_cov"),
        ({"others_noise_cov": [[[1.0, 2.0], [2.0, 1.0]]]}, "others_noise_cov"),
        ({"others_noise_mean": [[0.0, 0.0], [0.0, 0.0]]}, "others_noise_mean"),
        ({"ego_vel": "fast"}, "ego_vel"),
    ],
)
def test_bad_inputs_name_the_parameter(override, field):
    args = dict(ego_pos=[0.0, 0.0], ego_vel=[20.0, 0.0], ego_dir=[1.0, 0.0], others_pos=[[15.0, 0.0]], others_vel=[[15.0, 0.0]], u_nominal=0.0)
    args.update(override)
    flt = sm.SafetyFilter()
    with pytest.raises(ValueError, match=field):
        flt.filter(**args)


finite = st.floats(-200, 200, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(
    mode=st.sampled_from(["none", "fixed", "paper", "adaptive"]),
    others=st.lists(st.tuples(finite, finite, finite, finite), min_size=0, max_size=6),
    ego_v=st.floats(-10, 60),
    u_nom=st.floats(-1e6, 1e6),
    alpha=st.floats(0, 50),
    sigma=st.floats(0, 5),
)
def test_output_is_finite_and_within_effective_bounds(mode, others, ego_v, u_nom, alpha, sigma):
    flt = sm.SafetyFilter(mode=mode, alpha=alpha)
    pos = np.array([[o[0], o[1]] for o in others]).reshape(-1, 2)
    vel = np.array([[o[2], o[3]] for o in others]).reshape(-1, 2) / 5
    cov = np.tile(np.eye(2) * sigma**2, (len(others), 1, 1))
    res = flt.filter([0, 0], [ego_v, 0], [1, 0], pos, vel, u_nom, others_noise_cov=cov)
    assert math.isfinite(res.u)
    assert -5.0 <= res.lo <= res.u <= res.hi <= 3.0
    if mode == "adaptive" and math.isfinite(res.alpha_min):
        assert res.feasible and res.alpha == pytest.approx(max(alpha, res.alpha_min))


def test_a_refused_call_leaves_the_rules_state():
    """Mode "paper" carries a prediction from call to call: a bad call in between changes
    nothing, the next call is the one an untouched copy makes."""
    import copy

    flt = sm.SafetyFilter(mode="paper", alpha=0.5)
    args = ([0, 0], [20, 0], [1, 0], [[15, 0]], [[15, 0]], 2.0)
    flt.filter(*args)
    twin = copy.deepcopy(flt)
    with pytest.raises(ValueError, match="others_vel"):
        flt.filter([0, 0], [20, 0], [1, 0], [[15, 0]], [[15, 0], [1, 1]], 2.0)
    with pytest.raises(ValueError, match="alpha_nominal"):
        flt.filter(*args, alpha_nominal=-1.0)
    a, b = flt.filter(*args), twin.filter(*args)
    assert (a.u, a.alpha, a.alpha_min) == (b.u, b.alpha, b.alpha_min) and a.alpha > 0.5


def test_the_signature_lists_the_cores_settings_in_their_order():
    """`SafetyFilter(...)`'s signature is written out in the bindings (PyO3 wants it literally);
    the settings are one list in the core (`filter_settings!` in filter/config.rs), whose order
    the config dict keeps: a setting added to one and not the other fails here."""
    import inspect

    sig = inspect.signature(sm.SafetyFilter)
    assert list(sig.parameters) == list(sm.SafetyFilter().config)


def test_filter_planar_takes_the_arguments_of_filter_but_the_1d_ones():
    """The two calls share their extraction (`inputs` in rust/py/src/filter.rs); their parameter
    lists are written out in each (PyO3), so they must agree here: the same names, order and
    defaults, but `ego_dir` and the look-ahead's per-call inputs."""
    import inspect

    one = inspect.signature(sm.SafetyFilter.filter).parameters
    planar = inspect.signature(sm.SafetyFilter.filter_planar).parameters
    only_1d = ("ego_dir", "others_acc_bounds", "others_id")
    assert list(planar) == [p for p in one if p not in only_1d]
    assert all(planar[p].default == one[p].default and planar[p].kind == one[p].kind for p in planar)


def test_config_is_a_property_with_the_constructors_arguments():
    flt = sm.SafetyFilter(r_safe=6.0, mode="backup", backup_margin=0.25)
    cfg = flt.config
    assert isinstance(cfg, dict) and cfg["r_safe"] == 6.0 and cfg["mode"] == "backup" and cfg["backup_margin"] == 0.25
    assert sm.SafetyFilter(**cfg).config == cfg


def _scene_steps(n_steps=60):
    """A straight-line scene stepped at constant speeds: the ego, a slower vehicle ahead, one on
    the next lane behind, one passing on the other side."""
    pos = np.array([[40.0, 0.0], [-30.0, -3.5], [10.0, 4.0]])
    vel = np.array([[16.0, 0.0], [18.0, 0.0], [25.0, 0.0]])
    ego, ego_v = np.zeros(2), np.array([20.0, 0.0])
    for _ in range(n_steps):
        yield ego.copy(), ego_v.copy(), pos.copy(), vel.copy()
        ego += ego_v * 0.1
        pos += vel * 0.1


def test_others_id_keeps_a_commitment_on_its_vehicle_however_the_arrays_are_ordered():
    """A caller that orders its vehicles differently at every call gets, with ids, exactly the
    decisions of one that never does: the committed "follow vehicle m" names the vehicle."""
    rng = np.random.default_rng(0)
    plain, shuffled = sm.SafetyFilter(mode="backup"), sm.SafetyFilter(mode="backup")
    codes = set()
    for ego, ego_v, pos, vel in _scene_steps():
        a = plain.filter(ego, ego_v, [1, 0], pos, vel, 1.5)
        perm = rng.permutation(3)
        b = shuffled.filter(ego, ego_v, [1, 0], pos[perm], vel[perm], 1.5, others_id=[7 * int(i) for i in perm])
        assert (a.u, a.feasible, a.backup_accepted) == (b.u, b.feasible, b.backup_accepted)
        # The same maneuver: follow the same vehicle, reported by its place in this call.
        if a.backup >= 3:
            assert perm[b.backup - 3] == a.backup - 3
        else:
            assert a.backup == b.backup
        codes.add(a.backup)
    assert any(c >= 3 for c in codes), "the scene never committed to following a vehicle"


def test_without_ids_a_follow_commitment_is_not_carried_to_another_vehicle():
    """Without ids the filter cannot know who is who after a reorder: it drops a commitment to
    follow a vehicle rather than follow whichever vehicle is now at that place. The next call is
    then the one a fresh filter makes."""
    steps = list(_scene_steps(2))
    flt = sm.SafetyFilter(mode="backup")
    ego, ego_v, pos, vel = steps[0]
    first = flt.filter(ego, ego_v, [1, 0], pos, vel, 1.5)
    assert first.backup >= 3
    ego, ego_v, pos, vel = steps[1]
    perm = [2, 0, 1]
    again = flt.filter(ego, ego_v, [1, 0], pos[perm], vel[perm], 1.5)
    fresh = sm.SafetyFilter(mode="backup").filter(ego, ego_v, [1, 0], pos[perm], vel[perm], 1.5)
    assert (again.u, again.backup, again.backup_min_distance) == (fresh.u, fresh.backup, fresh.backup_min_distance)


def test_bounds_on_a_braking_leader_make_the_filter_keep_a_braking_distance():
    """20 m behind a leader at equal speed: assumed to keep its speed, full throttle is kept
    (following it stays clear); assumed able to brake at 8 m/s² (harder than the ego can), the
    ego is held back: braking from the next step must keep it behind the leader's stop."""
    args = ([0, 0], [20, 0], [1, 0], [[20, 0]], [[20, 0]], 3.0)
    keeps = sm.SafetyFilter(mode="backup").filter(*args, others_acc_bounds=[[0.0, 0.0]])
    brakes = sm.SafetyFilter(mode="backup").filter(*args, others_acc_bounds=[[-8.0, 0.0]])
    assert keeps.u == pytest.approx(3.0) and keeps.feasible
    assert brakes.u < 0.0
    # The envelope caps what a call may give: [-8, 0] clipped into [-2, 0] is [-2, 0].
    capped = sm.SafetyFilter(mode="backup", others_acc_bounds=(-2.0, 0.0)).filter(*args, others_acc_bounds=[[-8.0, 0.0]])
    assert capped.u > brakes.u


@pytest.mark.parametrize(
    "override, field",
    [
        ({"others_acc_bounds": [[1.0, -1.0]]}, r"others_acc_bounds\[0\]"),
        ({"others_acc_bounds": [[float("nan"), 0.0]]}, "others_acc_bounds"),
        ({"others_acc_bounds": [[-1.0, 0.0], [-1.0, 0.0]]}, "others_acc_bounds"),
        ({"others_acc_bounds": [-1.0, 0.0]}, "others_acc_bounds"),
        ({"others_id": [1, 2]}, "others_id"),
        ({"others_id": [1.5]}, r"others_id\[0\]"),
        ({"others_id": "a"}, "others_id"),
    ],
)
def test_bad_bounds_and_ids_name_the_argument(override, field):
    args = dict(ego_pos=[0.0, 0.0], ego_vel=[20.0, 0.0], ego_dir=[1.0, 0.0], others_pos=[[15.0, 0.0]], others_vel=[[15.0, 0.0]], u_nominal=0.0)
    args.update(override)
    with pytest.raises(ValueError, match=field):
        sm.SafetyFilter(mode="backup").filter(**args)


def test_duplicate_ids_and_a_bad_envelope_are_refused():
    with pytest.raises(ValueError, match=r"others_id\[1\]"):
        sm.SafetyFilter(mode="backup").filter([0, 0], [20, 0], [1, 0], [[15, 0], [30, 0]], [[15, 0], [15, 0]], 0.0, others_id=[3, 3])
    for bad in [(1.0, 2.0), (-1.0, -0.5), (float("nan"), 0.0)]:
        with pytest.raises(ValueError, match="others_acc_bounds"):
            sm.SafetyFilter(others_acc_bounds=bad)
