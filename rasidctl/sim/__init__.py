"""Offline simulations of the paper's levels of fidelity.

* Level 1 — 1 kHz, perfect state feedback, the discretised design model as
  the plant (paper: "Higher Level Control (VSC) Simulation").
* Level 2 — the RASID PD loop at 10 kHz between the 1 kHz ticks, on a plant
  discretised at the fine rate (paper: "Low Level Control (PD) Simulation").

The same :class:`~rasidctl.method.control.VSCController` the daemon runs closes the
loop; plants (:mod:`.plants`) and the loop (:mod:`.loop`) are separate from
it, and :mod:`rasidctl.scores` scores a run.
"""

from rasidctl.sim.loop import SimResult, simulate, simulate_config

__all__ = ["SimResult", "simulate", "simulate_config"]
