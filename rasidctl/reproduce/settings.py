"""How much the report runs: the full report or ``--quick``.

``--quick`` keeps every section and every run the issue asks for (all four
laws and both tip masses in the loop) and trims only resolution: a coarser
Table 3 grid, fewer delay points, one realtime run instead of twelve,
2 × 2 instead of 4 × 5 runs of the reaching-rate margin study, and a
bake-off of four laws on two plant errors (16 runs instead of 106), its
commissioned and oracle rows on one of them (2 commissionings and 6 oracle
runs instead of 10 and 30).
"""

from __future__ import annotations

import os
from dataclasses import dataclass

from rasidctl.studies.bakeoff import COMPETITORS, OURS, PLANT_ERRORS, SHAPER_MISSET
from rasidctl.studies.delay import delay_grid

#: The bake-off of ``--quick``: one competitor of each kind (a shaper, ff, lqr) and ours, two plant errors,
#: no mis-set shapers.
QUICK_BAKEOFF_CONTROLLERS = ("shaper-zv", "ff", "lqr", OURS)
QUICK_BAKEOFF_PLANTS = ("nominal", "m2 +15.8 %")
#: ... and its commissioned and oracle rows: the heavier tip only.
QUICK_COMMISSION_PLANTS = ("m2 +15.8 %",)


@dataclass(frozen=True)
class Settings:
    """Run sizes of one report.

    Attributes
    ----------
    mode : str
        ``"full"`` or ``"quick"``.
    robustness_step_pct : float
        Table 3 grid step [% of nominal].
    delay_ms : tuple of float
        Loop delays of the delay-vs-law study [ms].
    fine_delay_ms : tuple of float
        Un-modelled delays of the tolerance study [ms], below one tick (the
        fraction that delays the drive's setpoint path).
    realtime_runs : int
        ``rasidctl run`` realtime runs of the default law.
    margin_rates : tuple of float
        Reaching rates λ of the tip-mass margin study (in the loop).
    margin_factors : tuple of float
        True tip mass ÷ nominal of that study.
    jobs : int
        Parallel simulation processes (and bake-off daemon runs; the other
        daemon runs go one at a time).
    bakeoff_controllers, bakeoff_plants, bakeoff_misset : tuple
        The bake-off's laws, plant errors (column names of
        :data:`rasidctl.studies.bakeoff.PLANT_ERRORS`) and shaper mis-set factors.
    commission_plants : tuple
        The plant errors whose columns get the commissioned and the oracle rows
        (:mod:`rasidctl.studies.commissioned`).
    """

    mode: str
    robustness_step_pct: float
    delay_ms: tuple
    fine_delay_ms: tuple
    realtime_runs: int
    margin_rates: tuple
    margin_factors: tuple
    jobs: int
    bakeoff_controllers: tuple = COMPETITORS + (OURS,)
    bakeoff_plants: tuple = tuple(name for name, _ in PLANT_ERRORS)
    bakeoff_misset: tuple = SHAPER_MISSET
    commission_plants: tuple = tuple(name for name, _ in PLANT_ERRORS)

    @property
    def quick(self) -> bool:
        return self.mode == "quick"


def settings_for(quick: bool, jobs: int | None = None) -> Settings:
    """The settings of ``--quick`` or of the full report."""
    jobs = jobs or os.cpu_count() or 1
    if quick:
        return Settings("quick", 5.0, tuple(delay_grid(3.0, 1.0)), tuple(delay_grid(0.6, 0.2)), 1,
                        (0.3, 1.0), (0.85, 1.35), jobs, QUICK_BAKEOFF_CONTROLLERS, QUICK_BAKEOFF_PLANTS, (),
                        QUICK_COMMISSION_PLANTS)
    return Settings("full", 1.0, tuple(delay_grid(3.0, 0.5)), tuple(delay_grid(0.9, 0.1)), 12,
                    (0.3, 0.5, 0.7, 1.0), (0.85, 1.0, 1.25, 1.35, 1.5), jobs)
