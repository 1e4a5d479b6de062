"""safemerge: ramp merging with a probabilistic CBF safety filter (adaptive alpha).

    import safemerge as sm
    flt = sm.SafetyFilter(r_safe=8.0, eta=0.99, mode="adaptive")
    res = flt.filter(ego_pos, ego_vel, ego_dir, others_pos, others_vel, u_nominal)

    import gymnasium as gym
    env = gym.make("SafeMerge-v0")          # registered on import
"""

from ._core import (
    BatchEnv,
    FilterResult,
    MergeEnv,
    SafetyFilter,
    Simulator,
    __version__,
    load_scenario,
    scenario_names,
    serve,
)
from ._config import core_configs
from ._registration import ENV_IDS, register_envs

register_envs()

__all__ = [
    "BatchEnv",
    "ENV_IDS",
    "FilterResult",
    "MergeEnv",
    "SafetyFilter",
    "Simulator",
    "__version__",
    "core_configs",
    "load_scenario",
    "scenario_names",
    "serve",
]
