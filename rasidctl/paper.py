"""Reference numbers published in the paper, each with where it is printed.

These are the targets of the reproduction tests and of ``docs/results.md``;
nothing in the controller reads them.
"""

from __future__ import annotations

import numpy as np

#: "Experiments": the surface obtained "using r = 0.001 and Q = diag[0 100 0.001]".
EXPERIMENT_S = np.array([138.55, -59.665, -0.5562, 2.1303])
#: "Experiments": the switched gains printed with that surface.
EXPERIMENT_ALPHA = np.array([-5_325_907.0, 3_414_075.0, 8_517.5, -48_587.0])
EXPERIMENT_BETA = np.array([-5_325_897.0, 3_414_085.0, 8_527.5, -48_577.0])
#: The weights the paper states for those gains.
EXPERIMENT_Q_STATED = (0.0, 100.0, 0.001)
EXPERIMENT_R_STATED = 0.001
#: "Higher Level Control (VSC) Simulation": the initial epsilon.
EPS = 5.0
#: "System Model": measured natural frequency with the beam clamped at the joint [Hz].
CLAMPED_FREQUENCY_HZ = 23.0

#: "Higher Level Control (VSC) Simulation": max tip error of the first runs
#: (Q = diag[0 1 0], r = 1, ε = 5), and the best at the 100 N limit [mm].
LEVEL1_INITIAL_MAX_ERROR_MM = 0.4
LEVEL1_BEST_MAX_ERROR_MM = 0.02
#: "Low Level Control (PD) Simulation": with r adjusted to stay under 100 N [mm].
LEVEL2_MAX_ERROR_MM = 0.023
#: "Simulation Using Estimated States", Figure 5 [mm] and Figure 6 overshoot [%].
LEVEL3_MAX_ERROR_MM = 0.15
FIGURE6_OVERSHOOT_PCT = 0.36
#: Table 3: ranges [% of nominal] with max tip error < 1 mm, perfect feedback.
TABLE3_RANGES_PCT = {
    "m1": (40, 140),
    "m2": (25, 105),
    "k": (30, 135),
    "b": (10, 200),
    "r": (45, 200),
    "L": (75, 102),
    "I": (96, 175),
}
