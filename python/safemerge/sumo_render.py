"""The picture of SafeMerge-SUMO-v0: SUMO's lanes and vehicles top-down, in the look of the Rust
renderer (rust/core/src/render.rs: its size, scale, colours and R_safe/2 rings), drawn with Pillow
from the lane shapes and vehicle states the env reads from SUMO. The Rust renderer draws its own
road and cannot take SUMO's lane shapes, hence this one."""

from __future__ import annotations

import numpy as np

from .boxes import corners
from .render import EGO_COLOURS, OTHERS_COLOUR, TICK_COLOUR

WIDTH, HEIGHT = 800, 240  # the Rust renderer's
SCALE = 4.0  # pixels per metre, the Rust renderer's
GRASS, ASPHALT, MARKING = (96, 140, 80), (70, 70, 74), (150, 150, 154)
SUPERSAMPLE = 2  # Pillow's polygons and lines have no anti-aliasing: draw larger, then shrink
#: Where the ego may sit lowest in the picture (share of its height): below the main road's
#: 35 % line the view follows the ego down the ramp.
LOWEST = 0.8

#: The key drawn on every frame (safemerge.render.overlay).
KEY = [
    *EGO_COLOURS.items(),
    ("other vehicles (SUMO's)", OTHERS_COLOUR),
    ("rings: R_safe/2 (overlap = closer than R_safe)", None),
    ("white tick: end of the acceleration lane", TICK_COLOUR),
]


def network(ls) -> list[tuple[str, np.ndarray, float]]:
    """The lanes of the network libsumo `ls` has loaded: (id, shape as points x 2, width)."""
    return [(lane, np.asarray(ls.lane.getShape(lane), dtype=np.float64), float(ls.lane.getWidth(lane))) for lane in ls.lane.getIDList()]


def ego_colour(active: bool, feasible: bool) -> tuple[int, int, int]:
    """The Rust renderer's rule: red where no α was feasible, orange where the filter modified ū."""
    lets, modifies, infeasible = EGO_COLOURS.values()
    return infeasible if not feasible else modifies if active else lets


def _half_normal(a, b, width: float) -> np.ndarray:
    """Half a lane's width along the left normal of its segment a -> b."""
    t = (b - a) / np.linalg.norm(b - a)
    return 0.5 * width * np.array([-t[1], t[0]])


def draw(lanes, state: dict, r_safe: float, colour, wall: str) -> np.ndarray:
    """One frame (HEIGHT x WIDTH x 3 uint8): `lanes` as `network` gives them, the vehicles of
    `state` (SafeMergeSumoEnv.state()) as rectangles of their size with R_safe/2 rings, the ego
    in `colour` on top, and a white tick across lane `wall`'s end. The view follows the ego, a
    third from the left; the main road's right lane (y = 0) is 35 % from the top unless the ego
    would be lower than `LOWEST`."""
    from PIL import Image, ImageDraw

    k = SCALE * SUPERSAMPLE
    ego = state["pos"]
    x0 = ego[0] - WIDTH / SCALE / 3.0
    row0 = min(HEIGHT * 0.35, HEIGHT * LOWEST + ego[1] * SCALE)  # the pixel row of y = 0

    def px(p) -> list[tuple[float, float]]:
        p = np.asarray(p, dtype=np.float64).reshape(-1, 2)
        return [((x - x0) * k, (row0 * SUPERSAMPLE) - y * k) for x, y in p]

    image = Image.new("RGB", (WIDTH * SUPERSAMPLE, HEIGHT * SUPERSAMPLE), GRASS)
    pen = ImageDraw.Draw(image)
    for _, shape, width in lanes:
        pen.line(px(shape), fill=ASPHALT, width=max(1, round(width * k)), joint="curve")
    for lane, shape, width in lanes:
        if lane.startswith(":"):  # junction lanes: asphalt only, their edges are the edges' ends
            continue
        for a, b in zip(shape[:-1], shape[1:]):
            n = _half_normal(a, b, width)
            for side in (n, -n):
                pen.line(px([a + side, b + side]), fill=MARKING, width=SUPERSAMPLE)
    for lane, shape, width in lanes:
        if lane == wall:
            b, n = shape[-1], _half_normal(shape[-2], shape[-1], width)
            pen.line(px([b + n, b - n]), fill=TICK_COLOUR, width=2 * SUPERSAMPLE)
    ring = r_safe / 2.0 * k
    bodies = [(p, d, size, OTHERS_COLOUR) for p, d, size in zip(state["others_pos"], state["others_dir"], state["others_size"])]
    for p, d, (length, width), fill in [*bodies, (ego, state["dir"], state["size"], tuple(colour))]:
        pen.polygon(px(corners(p, d, length, width)), fill=fill)
        (cx, cy), = px(p)
        pen.ellipse((cx - ring, cy - ring, cx + ring, cy + ring), outline=fill, width=round(1.5 * SUPERSAMPLE))
    return np.asarray(image.resize((WIDTH, HEIGHT), Image.BOX))  # BOX: a uniform inside keeps its colour
