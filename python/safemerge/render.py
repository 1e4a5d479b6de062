"""Episode GIFs from the Rust renderer (Pillow writes the file and draws the text overlay)."""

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


def overlay(frame: np.ndarray, lines: list[str]):
    """The frame as a PIL image with `lines` of text in a dark box at its top left."""
    from PIL import Image, ImageDraw, ImageFont

    image = Image.fromarray(frame)
    draw = ImageDraw.Draw(image, "RGBA")
    try:
        font = ImageFont.load_default(size=13)
    except TypeError:  # Pillow < 10.1: the fixed-size bitmap font
        font = ImageFont.load_default()
    text = "\n".join(lines)
    left, top, right, bottom = draw.multiline_textbbox((8, 6), text, font=font, spacing=3)
    draw.rectangle((left - 5, top - 4, right + 5, bottom + 4), fill=(0, 0, 0, 150))
    draw.multiline_text((8, 6), text, font=font, fill=(255, 255, 255, 255), spacing=3)
    return image


def _caption(t: float, filter: str, info: Optional[dict]) -> list[str]:
    # ASCII only: Pillow's default font has no α or ².
    head = f"t = {t:.1f} s   filter {filter}"
    if info is None:  # the start, before any action
        return [head, "u -   alpha -"]
    return [head, f"u {info['u_safe']:+.2f} m/s^2 (nominal {info['u_nominal']:+.2f})   alpha {info['alpha']:.2f} 1/s"]


def write_gif(path, env_id: str = "SafeMerge-v0", filter: str = "adaptive", policy: str = "random", seed: int = 0, max_steps: int = 300) -> Path:
    """One episode as an animated GIF with a text overlay (time, filter mode, applied u, α). A
    trained model (its .zip or run folder) runs with the env keywords it was trained with
    (`config.json` beside it), the filter mode excepted."""
    require_extra("PIL.Image", "render", "writing a GIF")
    model, env_kwargs = _load_policy(policy)
    env = gym.make(env_id, filter=filter, render_mode="rgb_array", **env_kwargs)
    env.action_space.seed(seed)
    act = _policy(policy, model, env)
    dt = env.unwrapped.filter_config["dt"]
    obs, _ = env.reset(seed=seed)
    frames = [overlay(env.render(), _caption(0.0, filter, None))]
    for step in range(1, max_steps + 1):
        obs, _, term, trunc, info = env.step(act(obs))
        frames.append(overlay(env.render(), _caption(step * dt, filter, info)))
        if term or trunc:
            break
    frame_ms = round(1000 / env.metadata["render_fps"])  # one frame per env step of dt
    env.close()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    frames[0].save(path, save_all=True, append_images=frames[1:], duration=frame_ms, loop=0)
    return path
