"""Tracking against control effort: lower ``r`` until the force limit binds.

The paper reduces the input weight ``r`` (stronger tip-position penalty)
until the 100 N force limit stops further improvement ("the error can only
be reduced to 0.02 mm").  This study runs a log grid of ``r`` and reports,
for each, the max tip error, the peak force and the ticks at the limit; the
best run is the smallest error among runs that never asked for more than the
limit and did not diverge.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from rasidctl.config import Config
from rasidctl.method.design import design_vsc
from rasidctl.errors import DesignError
from rasidctl.sim.loop import simulate_config
from rasidctl.studies.executors import open_executor, run_all
from rasidctl.method.trajectory import Trajectory


def r_grid(r_max: float = 1.0, r_min: float = 1e-8, per_decade: int = 2) -> np.ndarray:
    decades = np.log10(r_max) - np.log10(r_min)
    return np.logspace(np.log10(r_max), np.log10(r_min), int(round(decades * per_decade)) + 1)


def _run_one(config: Config, trajectory: Trajectory, level: int, pd_model: str, r: float) -> dict:
    cfg = dataclasses.replace(config, design=dataclasses.replace(config.design, r=float(r)))
    try:
        design = design_vsc(cfg)
    except DesignError as exc:
        return {"r": float(r), "error": str(exc)}
    m = simulate_config(cfg, level, trajectory, pd_model=pd_model, design=design).metrics
    return {"r": float(r), **{k: m[k] for k in ("max_tip_error_mm", "peak_force_N", "saturated_ticks", "diverged")}}


def effort_sweep(
    config: Config, trajectory: Trajectory, rs, level: int = 1, pd_model: str = "paper",
    executor: str | None = None, jobs: int | None = None, progress: bool | None = None,
) -> dict:
    """Run every ``r``; return ``{"runs": [...], "best": run or None}``."""
    tasks = [(config, trajectory, level, pd_model, float(r)) for r in rs]
    with open_executor(executor, jobs) as pool:
        runs = run_all(pool, _run_one, tasks, label="effort sweep", progress=progress)
    admissible = [
        run for run in runs
        if "error" not in run and run["saturated_ticks"] == 0 and not run["diverged"]
    ]
    best = min(admissible, key=lambda run: run["max_tip_error_mm"]) if admissible else None
    return {"runs": runs, "best": best, "level": level, "q": config.design.q}
