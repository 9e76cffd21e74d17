"""Table 3: the robustness ranges, paper vs ours.

:func:`rasidctl.studies.robustness.robustness_sweep` — the library call of
``rasidctl sweep robustness [--step S]`` — plus the error on both sides of
each upper bound (is it a cliff?) and the paper's two heavier tips at
level 2 with the design nominal.
"""

from __future__ import annotations

import numpy as np

from rasidctl import paper
from rasidctl.reproduce.context import Context, clean, summary
from rasidctl.reproduce.laws_section import tip_masses, true_plant
from rasidctl.sim.loop import simulate_config
from rasidctl.studies.robustness import robustness_sweep


def _cliff(factors: np.ndarray, errors: np.ndarray, bound) -> dict | None:
    """Max tip error at the upper bound of a range and at the next grid point."""
    if bound is None:
        return None
    hi = bound[1] / 100.0
    i = int(np.argmin(np.abs(factors - hi)))
    if i + 1 >= len(factors):
        return None
    return {"at_pct": 100.0 * float(factors[i]), "error_mm": float(errors[i]),
            "next_pct": 100.0 * float(factors[i + 1]), "next_error_mm": float(errors[i + 1])}


def _level2_at(config, trajectory, m2: float) -> dict:
    true = true_plant(config, m2)
    return summary(simulate_config(config, 2, trajectory, true_params=true).metrics)


def run_table3(ctx: Context) -> dict:
    """The Table 3 sweep, the cliff at each upper bound and the heavier tips at level 2."""
    step = ctx.settings.robustness_step_pct
    result = robustness_sweep(ctx.config, ctx.trajectory, step_pct=step, level=2,
                              executor="serial" if ctx.settings.jobs == 1 else "process",
                              jobs=ctx.settings.jobs, progress=False)
    ctx.traces["table3"] = result
    rows = []
    for name, ours in result.ranges.items():
        lo, hi = paper.TABLE3_RANGES_PCT[name]
        rows.append({"parameter": name, "paper": [lo, hi], "ours": None if ours is None else list(ours),
                     "cliff": _cliff(result.factors, result.errors_mm[name], ours)})
    heavier = [{"m2": m2, "pct": pct, **_level2_at(ctx.config, ctx.trajectory, m2)}
               for m2, pct in zip(tip_masses(ctx.config)[1:], paper.TIP_MASS_INCREASES_PCT)]
    return clean({
        "step_pct": step, "level": result.level, "threshold_mm": result.threshold_mm,
        "factors_pct": [round(100.0 * f, 6) for f in result.factors],
        "errors_mm": {k: v.tolist() for k, v in result.errors_mm.items()},
        "rows": rows, "heavier_tips_level2": heavier,
    })
