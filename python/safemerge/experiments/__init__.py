"""The experiments of the paper's Section IV (docs/experiments.md), apart from the library:

- `studies`: runs the Rust studies and computes the results as plain dicts and numpy arrays,
- `figures`: draws them (matplotlib),
- `report`: prints their tables; its `main` is the `safemerge experiment` command.

    from safemerge import experiments as ex
    res = ex.validity(trials=400)                 # {"summary": ..., "min_distance": ..., ...}
    ex.fixed_vs_adaptive()["runs"]["fixed_nominal"]["infeasible_intervals"]
    ex.initial_conditions()["case1"][15.0]["slot"]  # "in front of m2"
"""

from .figures import (
    plot_alpha,
    plot_alpha_sweep,
    plot_fixed_vs_adaptive,
    plot_initial_conditions,
    plot_validity,
    plot_validity_grid,
)
from .report import main, validity_table
from .studies import (
    ALPHAS,
    CASE_ALPHAS,
    PAPER_SLOTS,
    SLOTS,
    SWEEP_ALPHA_RANGE,
    SWEEP_BINS,
    VALIDITY_ALPHA_RANGE,
    alpha_effect,
    alpha_sweep,
    beyond,
    fixed_vs_adaptive,
    initial_conditions,
    scenario,
    validity,
    validity_grid,
    validity_traces,
)
