"""Episode GIFs (or animated PNGs) from the Rust renderer, or for SafeMerge-SUMO-v0 from
`safemerge.sumo_render` (Pillow writes the file and draws the text overlay and the key)."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import numpy as np
import gymnasium as gym

from ._preflight import MissingExtra, require_extra


def _load_policy(name: str) -> tuple[Optional[object], dict]:
    """A trained model and the env keywords it was trained with (none for random and constant)."""
    if name in ("random", "constant"):
        return None, {}
    try:
        from .sb3 import load_run
    except ImportError as e:
        raise MissingExtra(f"`policy` {name!r} is a trained model, which needs Stable-Baselines3: pip install 'safemerge[sb3]'") from e
    try:
        model, _, env_kwargs = load_run(name)
    except ValueError as e:
        raise ValueError(f"invalid value for `policy`: {e} (expected random, constant or a trained SB3 model)") from e
    return model, env_kwargs


def _policy(name: str, model, env):
    if name == "random":
        return lambda obs: env.action_space.sample()
    if name == "constant":
        # The action whose u_bar is 0 under the env's bounds.
        cfg = env.unwrapped.filter_config
        action = np.full(env.action_space.shape, -2.0 * cfg["u_min"] / (cfg["u_max"] - cfg["u_min"]) - 1.0, dtype=np.float32)
        return lambda obs: action
    if model.action_space.shape != env.action_space.shape or model.observation_space.shape != env.observation_space.shape:
        raise ValueError(
            f"invalid value for `policy`: {name!r} acts on observations {model.observation_space.shape} with actions "
            f"{model.action_space.shape}, the env has {env.observation_space.shape} and {env.action_space.shape} "
            "(a model without the config.json training.train writes beside it is rendered with the default env keywords)"
        )
    return lambda obs: model.predict(obs, deterministic=True)[0]


#: The colours of the Rust renderer (rust/core/src/render.rs) and what they mean, the key drawn
#: on every GIF frame: the ego's three colours, the other vehicles', the rings and the tick.
EGO_COLOURS = {
    "ego: filter lets u_bar through": (40, 110, 230),
    "ego: filter modifies u_bar": (245, 150, 30),
    "ego: no alpha feasible": (220, 40, 40),
}
OTHERS_COLOUR = (225, 225, 225)
TICK_COLOUR = (240, 240, 240)
KEY = [
    *EGO_COLOURS.items(),
    ("other vehicles", OTHERS_COLOUR),
    ("rings: R_safe/2 (overlap = closer than R_safe)", None),
    ("white tick: end of the merge zone", TICK_COLOUR),
]


def _font(size: int = 13):
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1: the fixed-size bitmap font
        return ImageFont.load_default()


#: The files `write_gif` writes, by suffix: an animated GIF or an animated PNG.
FORMATS = (".gif", ".png")


def check_out(path) -> Path:
    """`path` as a Path, when its suffix is one of `FORMATS`; else ValueError naming `--out`."""
    path = Path(path)
    if path.suffix.lower() not in FORMATS:
        raise ValueError(f"invalid value for `--out`: {str(path)!r} (expected a file ending in {' or '.join(FORMATS)})")
    return path


def overlay(frame: np.ndarray, lines: list[str], key: Optional[list] = KEY):
    """The frame as a PIL image with `lines` of text in a dark box at its top left and `key`
    (rows of label and colour, as `KEY`; None: no key) in a box at its bottom right (over the
    grass: the ramp joins from the lower left)."""
    from PIL import Image, ImageDraw

    image = Image.fromarray(frame)
    draw = ImageDraw.Draw(image, "RGBA")
    font = _font(13)
    text = "\n".join(lines)
    left, top, right, bottom = draw.multiline_textbbox((8, 6), text, font=font, spacing=3)
    draw.rectangle((left - 5, top - 4, right + 5, bottom + 4), fill=(0, 0, 0, 150))
    draw.multiline_text((8, 6), text, font=font, fill=(255, 255, 255, 255), spacing=3)
    if key:
        _draw_key(draw, image.size, key)
    return image


def _draw_key(draw, size: tuple[int, int], key: list) -> None:
    font = _font(11)
    row, swatch, pad = 13, 10, 5
    width = max(draw.textlength(label, font=font) for label, _ in key) + swatch + 3 * pad
    x0, y0 = size[0] - width - 4, size[1] - row * len(key) - 2 * pad - 4
    draw.rectangle((x0, y0, size[0] - 4, size[1] - 4), fill=(0, 0, 0, 150))
    for i, (label, colour) in enumerate(key):
        y = y0 + pad + i * row
        box = (x0 + pad, y + 1, x0 + pad + swatch, y + 1 + swatch)
        if colour is None:  # a ring
            draw.ellipse(box, outline=(225, 225, 225, 255), width=1)
        elif colour == TICK_COLOUR:
            draw.rectangle((box[0] + swatch // 2 - 1, box[1], box[0] + swatch // 2, box[3]), fill=(*colour, 255))
        else:
            draw.rectangle(box, fill=(*colour, 255))
        draw.text((box[2] + pad, y), label, font=font, fill=(255, 255, 255, 255))


def _caption(t: float, filter: str, info: Optional[dict]) -> list[str]:
    # ASCII only: Pillow's default font has no α or ².
    head = f"t = {t:.1f} s   filter {filter}"
    if info is None:  # the start, before any action
        return [head, "u -   alpha -"]
    return [head, f"u {info['u_safe']:+.2f} m/s^2 (nominal {info['u_nominal']:+.2f})   alpha {info['alpha']:.2f} 1/s"]


def write_gif(path, env_id: str = "SafeMerge-v0", filter: str = "adaptive", policy: str = "random", seed: int = 0, max_steps: int = 300) -> Path:
    """One episode as an animated GIF (or, for a path ending in .png, an animated PNG) with a text
    overlay (time, filter mode, applied u, α) and the key of the picture's colours and marks
    (`KEY`, or the env's own `render_key`: SafeMerge-SUMO-v0's), one frame per step. A
    trained model (its .zip or run folder) runs with the env keywords it was trained with
    (`config.json` beside it), the filter mode excepted."""
    path = check_out(path)
    require_extra("PIL.Image", "render", "writing a GIF")
    model, env_kwargs = _load_policy(policy)
    env = gym.make(env_id, filter=filter, render_mode="rgb_array", **env_kwargs)
    key = getattr(env.unwrapped, "render_key", KEY)
    env.action_space.seed(seed)
    act = _policy(policy, model, env)
    dt = env.unwrapped.filter_config["dt"]
    obs, _ = env.reset(seed=seed)
    frames = [overlay(env.render(), _caption(0.0, filter, None), key)]
    for step in range(1, max_steps + 1):
        obs, _, term, trunc, info = env.step(act(obs))
        frames.append(overlay(env.render(), _caption(step * dt, filter, info), key))
        if term or trunc:
            break
    frame_ms = round(1000 / env.metadata["render_fps"])  # one frame per env step of dt
    env.close()
    path.parent.mkdir(parents=True, exist_ok=True)
    frames[0].save(path, save_all=True, append_images=frames[1:], duration=frame_ms, loop=0)
    return path
