"""Vehicle bodies as oriented rectangles: their corners, and whether two overlap (the
separating-axis test). Pure numpy; SafeMerge-SUMO-v0's collision check and its picture use it."""

from __future__ import annotations

import numpy as np


def _frame(heading) -> tuple[np.ndarray, np.ndarray]:
    """Unit heading u and its left normal v, per row (headings need not be unit vectors)."""
    h = np.asarray(heading, dtype=np.float64)
    u = h / np.linalg.norm(h, axis=-1, keepdims=True)
    return u, np.stack([-u[..., 1], u[..., 0]], axis=-1)


def corners(centre, heading, length: float, width: float) -> np.ndarray:
    """The 4 corners (4 x 2) of a rectangle: front left, rear left, rear right, front right."""
    u, v = _frame(heading)
    c = np.asarray(centre, dtype=np.float64)
    a, b = 0.5 * length * u, 0.5 * width * v
    return np.array([c + a + b, c - a + b, c - a - b, c + a - b])


def overlaps(centre, heading, length: float, width: float, centres, headings, lengths, widths) -> np.ndarray:
    """Whether rectangle (centre, heading, length, width) overlaps each of the N others (rows of
    `centres`, `headings`; `lengths`, `widths` scalars or per row): a bool array of N.

    Two convex shapes are apart exactly when some axis separates their projections; for two
    rectangles the four edge normals are the only candidates. On axis n a rectangle with axes
    (u, v) and half sizes (a, b) projects to its centre's ± a|u·n| + b|v·n|. The rectangles are
    closed: touching counts as overlapping."""
    c2 = np.asarray(centres, dtype=np.float64).reshape(-1, 2)
    n = len(c2)
    if n == 0:
        return np.zeros(0, dtype=bool)
    u1, v1 = _frame(heading)
    u2, v2 = _frame(np.asarray(headings, dtype=np.float64).reshape(-1, 2))
    a1, b1 = 0.5 * float(length), 0.5 * float(width)
    a2 = 0.5 * np.broadcast_to(np.asarray(lengths, dtype=np.float64), (n,))
    b2 = 0.5 * np.broadcast_to(np.asarray(widths, dtype=np.float64), (n,))
    d = c2 - np.asarray(centre, dtype=np.float64)
    apart = np.zeros(n, dtype=bool)
    for axis in (np.broadcast_to(u1, (n, 2)), np.broadcast_to(v1, (n, 2)), u2, v2):
        r1 = a1 * np.abs(axis @ u1) + b1 * np.abs(axis @ v1)
        r2 = a2 * np.abs(np.sum(axis * u2, axis=1)) + b2 * np.abs(np.sum(axis * v2, axis=1))
        apart |= np.abs(np.sum(d * axis, axis=1)) > r1 + r2
    return ~apart
