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

# ---- further published facts the report quotes next to ours (rasidctl reproduce)

#: Table 1 "Pendulum Model Parameters": (value, unit as SI) per parameter.
TABLE1 = {
    "m1": (8.0, "kg", "base mass"),
    "m2": (2.55, "kg", "tip mass"),
    "L": (0.526, "m", "beam length"),
    "r": (0.377, "m", "distance to centre of mass"),
    "I": (0.4367, "kg m²", "moment of inertia"),
    "k": (32_199.0, "N m/rad", "spring constant"),
    "b": (9.8863, "N m s/rad", "damping coefficient"),
}

#: "Experiments": the two tip-mass trials, "a 10.5 % increase in mass and
#: the other with a 15.8 % increase" [%].
TIP_MASS_INCREASES_PCT = (10.5, 15.8)

#: "Experiments": "time delays of about 2 ms on the encoder and
#: accelerometer measurements ... not accounted for" [s].
EXPERIMENT_SENSOR_DELAY_S = 0.002

#: "Higher Level Control (VSC) Simulation": the motor's force limit [N].
FORCE_LIMIT_N = 100.0

#: "System Model": what the paper states about the model (no numbers).
MODEL_CLAIMS = {
    "poles": '"stable"',
    "zeros": "left half plane",
    "minimum_phase": "yes",
}

#: "Experiments", Figure 8: the ranking by tip mean squared error, best first
#: ("Neither state feedback method tracks ... better than the current RASID
#: PD controller"; "VSC has a smaller mean squared error than the LQR").
FIGURE8_RANKING = ("pd-paper", "vsc-paper", "lqr")

#: Table 2 "Input covar. matrix (0.01) B Bᵀ (0.01)": the force noise std [N].
TABLE2_INPUT_NOISE_N = 0.01
