"""The paper's Table 3: robustness of the design to plant parameter errors.

Each parameter of the *true* plant (``m1, m2, k, b, r, L, I``) is scaled
from 10 % to 200 % of nominal on its own while the design stays nominal;
saturation is on and feedback is perfect (level 2 by default, the paper's
Â, B̂).  For each parameter the reported range is the contiguous interval of
tested factors around 100 % in which the maximum tip error stays below the
threshold (1 mm).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rasidctl.config import Config
from rasidctl.method.design import design_vsc
from rasidctl.sim.loop import simulate_config
from rasidctl.studies.executors import open_executor, run_all
from rasidctl.method.trajectory import Trajectory

PARAMETERS = ("m1", "m2", "k", "b", "r", "L", "I")
THRESHOLD_MM = 1.0


def factor_grid(step_pct: float, lo_pct: float = 10.0, hi_pct: float = 200.0) -> np.ndarray:
    """Factors ``lo, lo + step, …`` percent, always including 100 % and ``hi``."""
    count = int(np.floor((hi_pct - lo_pct) / step_pct + 1e-9)) + 1
    grid = lo_pct + step_pct * np.arange(count)
    return np.unique(np.round(np.concatenate([grid, [100.0, hi_pct]]), 6)) / 100.0


def _run_chunk(config: Config, trajectory: Trajectory, level: int, parameter: str, factors: tuple) -> list[float]:
    """Worker: max tip error [mm] for each factor of one parameter."""
    design = design_vsc(config)
    errors = []
    for factor in factors:
        true_params = config.plant.scaled(**{parameter: float(factor)})
        result = simulate_config(config, level, trajectory, true_params=true_params, design=design)
        errors.append(float(result.metrics["max_tip_error_mm"]))
    return errors


@dataclass(frozen=True)
class RobustnessResult:
    """Errors per parameter and factor, and the ranges below the threshold.

    ``ranges[p]`` is ``(lo_pct, hi_pct)`` or ``None`` if even the nominal
    plant exceeds the threshold.
    """

    factors: np.ndarray
    errors_mm: dict
    ranges: dict
    threshold_mm: float
    level: int


def contiguous_range(factors: np.ndarray, errors: np.ndarray, threshold: float):
    """The interval of ``factors`` around 1.0 with ``errors < threshold`` (percent)."""
    ok = np.asarray(errors) < threshold
    nominal = int(np.argmin(np.abs(factors - 1.0)))
    if not ok[nominal]:
        return None
    lo = nominal
    while lo > 0 and ok[lo - 1]:
        lo -= 1
    hi = nominal
    while hi < len(factors) - 1 and ok[hi + 1]:
        hi += 1
    return (round(100.0 * float(factors[lo]), 6), round(100.0 * float(factors[hi]), 6))


def robustness_sweep(
    config: Config,
    trajectory: Trajectory,
    step_pct: float = 5.0,
    level: int = 2,
    executor: str | None = None,
    jobs: int | None = None,
    threshold_mm: float = THRESHOLD_MM,
    progress: bool | None = None,
    chunk: int = 8,
) -> RobustnessResult:
    """Run the Table 3 sweep on the chosen executor (see :mod:`.executors`)."""
    factors = factor_grid(step_pct)
    tasks = []
    for parameter in PARAMETERS:
        for start in range(0, len(factors), chunk):
            tasks.append((config, trajectory, level, parameter, tuple(factors[start : start + chunk])))
    with open_executor(executor, jobs) as pool:
        chunks = run_all(pool, _run_chunk, tasks, label="robustness sweep", progress=progress)
    errors: dict = {p: [] for p in PARAMETERS}
    for task, result in zip(tasks, chunks):
        errors[task[3]].extend(result)
    errors = {p: np.array(v) for p, v in errors.items()}
    ranges = {p: contiguous_range(factors, errors[p], threshold_mm) for p in PARAMETERS}
    return RobustnessResult(factors, errors, ranges, threshold_mm, level)

