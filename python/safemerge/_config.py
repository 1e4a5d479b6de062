"""Keyword arguments of the Gymnasium envs -> the dicts the Rust core takes."""

from __future__ import annotations

from typing import Any, Mapping, Optional

FILTER_MODES = ("adaptive", "paper", "fixed", "none")


def filter_overrides(
    filter: str = "adaptive",
    alpha: Optional[float] = None,
    eta: Optional[float] = None,
    r_safe: Optional[float] = None,
    chance: Optional[str] = None,
) -> dict:
    """The filter settings layered over the scenario's; None keeps the scenario's value."""
    out: dict[str, Any] = {"mode": filter}
    for key, value in (("alpha", alpha), ("eta", eta), ("r_safe", r_safe), ("chance", chance)):
        if value is not None:
            out[key] = value
    return out


def env_config(
    action: str = "accel",
    alpha_range: tuple[float, float] = (0.0, 1.0),
    k_nearest: int = 4,
    reward: Optional[Mapping[str, float]] = None,
    time_limit: bool = True,
) -> dict:
    return {
        "action": action,
        "alpha_range": [float(alpha_range[0]), float(alpha_range[1])],
        "k_nearest": int(k_nearest),
        "reward": dict(reward or {}),
        "time_limit": bool(time_limit),
    }


FILTER_KEYS = ("filter", "alpha", "eta", "r_safe", "chance")
ENV_KEYS = ("action", "alpha_range", "k_nearest", "reward")


def core_configs(**kwargs: Any) -> tuple[dict, dict]:
    """The keywords of `gymnasium.make("SafeMerge-v0", ...)` (but `scenario` and `render_mode`)
    split into the (filter, env) dicts that `safemerge.MergeEnv` and `safemerge.BatchEnv` take."""
    unknown = set(kwargs) - set(FILTER_KEYS) - set(ENV_KEYS)
    if unknown:
        raise ValueError(f"invalid keyword arguments: {sorted(unknown)} (expected some of {FILTER_KEYS + ENV_KEYS})")
    f = filter_overrides(**{k: kwargs[k] for k in FILTER_KEYS if k in kwargs})
    e = env_config(**{k: kwargs[k] for k in ENV_KEYS if k in kwargs})
    return f, e
