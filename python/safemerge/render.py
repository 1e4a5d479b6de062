"""Episode GIFs from the Rust renderer (Pillow writes the file)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import gymnasium as gym


def _policy(name: str, env):
    if name == "random":
        return lambda obs: env.action_space.sample()
    if name == "constant":
        return lambda obs: np.array([0.25], dtype=np.float32)  # u_bar = 0 with [-5, 3] bounds
    from stable_baselines3 import PPO, SAC

    for cls in (PPO, SAC):
        try:
            model = cls.load(name, device="cpu")
            return lambda obs: model.predict(obs, deterministic=True)[0]
        except Exception:  # noqa: BLE001 - try the next algorithm
            continue
    raise ValueError(f"invalid value for `policy`: {name!r} (expected random, constant or a model path)")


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
