"""Published values the report needs beyond :mod:`rasidctl.paper`.

:mod:`rasidctl.paper` holds the paper's numbers that the tests pin; these
are the further facts the report quotes next to ours, each with where the
paper prints it.  Constants by nature: nothing here is computed.
"""

from __future__ import annotations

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
FIGURE8_RANKING = ("pd", "vsc-paper", "lqr")

#: Table 2 "Input covar. matrix (0.01) B Bᵀ (0.01)": the force noise std [N].
TABLE2_INPUT_NOISE_N = 0.01
