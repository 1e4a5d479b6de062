"""safemerge.boxes: rectangles' corners and the separating-axis overlap test, against cases
worked out by hand."""

import math

import numpy as np
import pytest

from safemerge.boxes import corners, overlaps

L, W = 5.0, 1.8  # SafeMerge-SUMO-v0's cars
EAST, NORTH = (1.0, 0.0), (0.0, 1.0)


def hit(c1, h1, c2, h2, l1=L, w1=W, l2=L, w2=W) -> bool:
    one = overlaps(c1, h1, l1, w1, [c2], [h2], l2, w2)
    other = overlaps(c2, h2, l2, w2, [c1], [h1], l1, w1)
    assert one.shape == (1,) and one[0] == other[0]  # the test is symmetric
    return bool(one[0])


@pytest.mark.parametrize("dx, expected", [(4.9, True), (5.0, True), (5.001, False), (-5.0, True), (-5.001, False)])
def test_in_line_bumper_to_bumper(dx, expected):
    """Two cars on one line: the bodies meet when the centres are one length (5 m) apart."""
    assert hit((0, 0), EAST, (dx, 0), EAST) is expected


@pytest.mark.parametrize("dy, expected", [(1.79, True), (1.8, True), (1.81, False), (3.2, False)])
def test_side_by_side(dy, expected):
    """Side by side the bodies meet at one width (1.8 m): cars 3.2 m apart on neighbouring lanes
    do not, though their centres are closer than a car's length."""
    assert hit((0, 0), EAST, (0.5, dy), EAST) is expected


def test_next_lane_while_turning_into_it():
    """A car on the next lane (3.2 m) while the ego points 5° towards it: the ego reaches
    2.5 sin 5° + 0.9 cos 5° = 1.12 m sideways, the other 0.9 m: 1.18 m apart."""
    t = math.radians(5.0)
    assert not hit((0, 0), (math.cos(t), math.sin(t)), (0, 3.2), EAST)


@pytest.mark.parametrize("x, expected", [(3.39, True), (3.4, True), (3.41, False)])
def test_crossing_at_right_angles(x, expected):
    """One car pointing north at the origin (x in ±0.9), one pointing east at (x, 0) (x ± 2.5):
    they touch at x = 3.4."""
    assert hit((0, 0), NORTH, (x, 0), EAST) is expected


@pytest.mark.parametrize("c, expected", [(1.70, True), (1.71, False), (2.0, False)])
def test_diagonal_needs_the_rotated_axes(c, expected):
    """A 2 x 2 square at the origin and one turned 45° at (c, c). On the diagonal the turned one
    reaches 1 and the other sqrt 2, so they are apart for c sqrt 2 > 1 + sqrt 2, c > 1.7071.
    At c = 2 the axis-aligned projections still overlap (1 + sqrt 2 > 2): only the turned
    square's own axes separate them."""
    assert hit((0, 0), EAST, (c, c), (1, 1), 2, 2, 2, 2) is expected


def test_many_at_once_with_their_own_sizes():
    got = overlaps(
        (0, 0), EAST, L, W,
        [(4.0, 0.0), (0.0, 3.2), (6.0, 0.0), (0.0, 2.0)],
        [EAST, EAST, EAST, NORTH],
        [5.0, 5.0, 8.0, 1.0],  # an 8 m truck 6 m ahead reaches back to x = 2 (the ego to 2.5)
        [1.8, 1.8, 2.5, 2.0],  # 1 m long pointing north at y = 2: down to y = 1.5 (the ego up to 0.9)
    )
    assert got.tolist() == [True, False, True, False]
    assert overlaps((0, 0), EAST, L, W, np.zeros((0, 2)), np.zeros((0, 2)), L, W).shape == (0,)


def test_corners():
    assert np.allclose(corners((0, 0), (1, 0), 4, 2), [(2, 1), (-2, 1), (-2, -1), (2, -1)])
    # heading need not be unit: (0, 2) is north; front left is then west of the front
    assert np.allclose(corners((1, 1), (0, 2), 4, 2), [(0, 3), (0, -1), (2, -1), (2, 3)])
