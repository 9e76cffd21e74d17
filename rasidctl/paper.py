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
