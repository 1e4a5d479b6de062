"""Wrappers for the step APIs of other libraries.

`SafetyGymnasiumStep` gives the safe-RL step API of Safety-Gymnasium and the CMDP libraries built
on it: `step` returns `(obs, reward, cost, terminated, truncated, info)`, the cost read from
`info["cost"]` (1.0 when a distance is below R_safe after the step; `cost_key="cost_nominal"`
reads the cost of the policy's own action before the filter instead). It needs nothing of
safety-gymnasium.

Apply it outermost: Gymnasium's own wrappers (the passive env checker that `gymnasium.make`
adds, `TimeLimit`, `RecordEpisodeStatistics`, SB3's `Monitor`, ...) expect the 5-tuple of the
env beneath them, so they go inside it:

    env = SafetyGymnasiumStep(gymnasium.make("SafeMerge-v0"))
    obs, info = env.reset(seed=0)
    obs, reward, cost, terminated, truncated, info = env.step(env.action_space.sample())
"""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium as gym


class SafetyGymnasiumStep(gym.Wrapper):
    """`step` returns `(obs, reward, cost, terminated, truncated, info)` with `cost =
    float(info[cost_key])`; `reset` and everything else are the wrapped env's."""

    def __init__(self, env: gym.Env, cost_key: str = "cost"):
        if not isinstance(cost_key, str):
            raise ValueError(f"invalid cost_key {cost_key!r} (expected an info key, a str)")
        super().__init__(env)
        self.cost_key = cost_key

    def step(self, action) -> tuple[Any, SupportsFloat, float, bool, bool, dict[str, Any]]:
        out = self.env.step(action)
        if len(out) != 5:
            raise TypeError(
                f"SafetyGymnasiumStep: the env beneath returned a {len(out)}-tuple, not Gymnasium's "
                "5-tuple (is a SafetyGymnasiumStep already applied? apply it once, outermost)"
            )
        obs, reward, terminated, truncated, info = out
        if self.cost_key not in info:
            raise KeyError(f"SafetyGymnasiumStep: info has no {self.cost_key!r} (cost_key); its keys: {sorted(info)}")
        return obs, reward, float(info[self.cost_key]), terminated, truncated, info
