"""Gymnasium ids: SafeMerge-v0 (randomized), SafeMerge-Interactive-v0 (its starts with humans who
react and vary), one id per paper scenario in envs/paper/, and SafeMerge-SUMO-v0 (SUMO's traffic,
docs/sumo.md)."""

from __future__ import annotations

import gymnasium as gym

from . import _core

# id -> embedded scenario name
ENV_IDS = {
    "SafeMerge-v0": "random",
    "SafeMerge-Interactive-v0": "interactive",
    "SafeMerge-Default-v0": "default",
    "SafeMerge-Validity-v0": "validity",
    "SafeMerge-FixedVsAdaptive-v0": "fixed_vs_adaptive",
    "SafeMerge-AlphaBehind-v0": "alpha_behind",
    "SafeMerge-AlphaAhead-v0": "alpha_ahead",
    "SafeMerge-TwoVehiclesCase1-v0": "two_vehicles_case1",
    "SafeMerge-TwoVehiclesCase2-v0": "two_vehicles_case2",
}


def register_envs() -> None:
    for env_id, scenario in ENV_IDS.items():
        if env_id in gym.registry:
            continue
        gym.register(
            id=env_id,
            entry_point="safemerge.remote:make_env",  # server=... gives the remote env
            vector_entry_point="safemerge.remote:make_vector_env",
            max_episode_steps=int(_core.load_scenario(scenario)["steps"]),
            kwargs={"scenario": scenario},
        )
    # SUMO's traffic around the same ego and filter (needs the `sumo` extra only when made).
    from .sumo_env import register as register_sumo

    register_sumo()
