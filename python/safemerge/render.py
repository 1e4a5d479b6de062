"""Episode GIFs from the Rust renderer (Pillow writes the file)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import gymnasium as gym


def _policy(name: str, env):
    if name == "random":
        return lambda obs: env.action_space.sample()
    if name == "constant":
        # The action whose u_bar is 0 under the env's bounds.
        cfg = env.unwrapped.filter_config
        action = np.full(env.action_space.shape, -2.0 * cfg["u_min"] / (cfg["u_max"] - cfg["u_min"]) - 1.0, dtype=np.float32)
        return lambda obs: action
    try:
        from .sb3 import load_model
    except ImportError as e:
        raise ImportError(f"`policy` {name!r} is a trained model, which needs Stable-Baselines3: pip install 'safemerge[sb3]'") from e
    try:
        model = load_model(name)
    except ValueError as e:
        raise ValueError(f"invalid value for `policy`: {e} (expected random, constant or a trained SB3 model)") from e
    return lambda obs: model.predict(obs, deterministic=True)[0]


def write_gif(path, env_id: str = "SafeMerge-v0", filter: str = "adaptive", policy: str = "random", seed: int = 0, max_steps: int = 300) -> Path:
    from PIL import Image

    env = gym.make(env_id, filter=filter, render_mode="rgb_array")
    env.action_space.seed(seed)
    act = _policy(policy, env)
    obs, _ = env.reset(seed=seed)
    frames = [env.render()]
    for _ in range(max_steps):
        obs, _, term, trunc, _ = env.step(act(obs))
        frames.append(env.render())
        if term or trunc:
            break
    frame_ms = round(1000 / env.metadata["render_fps"])  # one frame per env step of dt
    env.close()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    images = [Image.fromarray(f) for f in frames]
    images[0].save(path, save_all=True, append_images=images[1:], duration=frame_ms, loop=0)
    return path
