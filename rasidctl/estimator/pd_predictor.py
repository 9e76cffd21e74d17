"""Prediction over the loop delay through the drive's own PD loop.

A setpoint acts ``D`` ticks after the sample it was computed from; over those
ticks the force is not the host's command but what the drive's 10 kHz PD
loop makes of the setpoints already scheduled::

    r_j = r(i−1) + (r(i) − r(i−1)) j / N                       (interpolation)
    F_j = kp (r_j − x1_j) + (kd / T_f)(r_j − r_{j−1} − x1_j + x1_{j−1})

This is linear in ``w = [x1, x2, ẋ1, ẋ2, x1_prev, r(i−1), r(i)]`` (no
saturation), so one tick of the drive is one exact affine map
``z(i+1) = M w`` with ``z = [x, x1_prev]`` — computed once by feeding unit
vectors through the sub-steps (:func:`rasidctl.method.drive_pd.lifted_tick`, the
lift the simulation's :class:`rasidctl.sim.plants.SetpointInterpolatingPD` uses).  Predicting ``D`` ticks is ``D`` 5×7 products.

Measured in simulation (level 3, the drive's PD loop, a 3 ms transport
delay): predicting with the commanded forces instead leaves a prediction
error that the deadbeat part of the law amplifies (tip MSE 0.023 mm²
instead of 0.002 mm² without delay); see ``docs/results.md``.
"""

from __future__ import annotations

import numpy as np

from rasidctl.config import PDGains, PlantParams
from rasidctl.method.design import zoh
from rasidctl.method.drive_pd import lifted_tick
from rasidctl.method.model import pendulum_state_space


class PDPredictor:
    """Carries a state estimate forward through the drive's PD loop.

    Parameters
    ----------
    plant : PlantParams
        The (nominal) plant.
    pd : PDGains
        The drive's gains (as announced in HELLO_ACK).
    period : float
        Tick period [s].
    substeps : int
        PD sub-steps per tick.
    """

    def __init__(self, plant: PlantParams, pd: PDGains, period: float, substeps: int) -> None:
        ss = pendulum_state_space(plant)
        self.fine_period = period / substeps
        phi, gamma = zoh(ss, self.fine_period)
        kp, kd = pd.kp, pd.kd / self.fine_period
        M, _ = lifted_tick(phi, gamma, kp, kd, substeps)  # 5 x 7
        self._rows = tuple(tuple(float(v) for v in row) for row in M)
        self._horizons: dict = {}
        self._predictors: dict = {}  # horizon [ticks] -> predict written out (:meth:`_written_out`)
        # the response to a unit disturbance force on the base over one tick (all else 0)
        x, x1_prev, r_last = np.zeros(4), 0.0, 0.0
        for j in range(1, substeps + 1):
            force = kp * (0.0 - x[0]) + kd * (0.0 - r_last - x[0] + x1_prev) + 1.0
            x1_prev = x[0]
            x = phi @ x + gamma * force
        self._disturbance_column = np.append(x, x1_prev)  # z(1) for d = 1
        self._disturbance_horizons: dict = {}

    def _horizon(self, ticks: int) -> tuple:
        """The ``ticks``-step map ``x(end) = H [x, x1_prev, r_prev, r_1 … r_ticks]`` (4 rows)."""
        cached = self._horizons.get(ticks)
        if cached is None:
            M = np.array(self._rows)  # 5 x 7
            width = 6 + ticks
            # z = [x (4), x1_prev] as a linear function of the inputs u = [x, x1p, r_prev, r_1..r_n]
            Z = np.zeros((5, width))
            Z[:, :5] = np.eye(5)
            r_prev = np.zeros(width)
            r_prev[5] = 1.0
            for i in range(ticks):
                r = np.zeros(width)
                r[6 + i] = 1.0
                Z = M @ np.vstack([Z, r_prev, r])
                r_prev = r
            cached = tuple(tuple(float(v) for v in row) for row in Z[:4])
            self._horizons[ticks] = cached
        return cached

    def _disturbance_horizon(self, ticks: int) -> tuple:
        """The state after ``ticks`` ticks from rest with every target 0 and a unit
        disturbance force held (the PD resisting it): the 4 coefficients of ``d``."""
        cached = self._disturbance_horizons.get(ticks)
        if cached is None:
            M = np.array(self._rows)
            z = np.zeros(5)
            for _ in range(ticks):
                z = M @ np.concatenate([z, [0.0, 0.0]]) + self._disturbance_column
            cached = tuple(float(v) for v in z[:4])
            self._disturbance_horizons[ticks] = cached
        return cached

    def predict(self, state, targets, r_prev: float, disturbance: float = 0.0) -> tuple:
        """``x̂`` after the ticks whose PD targets are ``targets`` (oldest first).

        ``state`` is the estimate at the start of the first of those ticks and
        ``r_prev`` the target of the tick before it; ``disturbance`` [N] a force
        on the base the drive does not apply, held (the estimator's ``d̂``).
        The whole horizon is one precomputed 4 × (6 + n) map (the recursion is
        linear), plus 4 coefficients of the disturbance, written out for each
        horizon as code with its coefficients (:meth:`_written_out`).
        """
        return self.horizon(len(targets))(state, targets, r_prev, disturbance)

    def horizon(self, ticks: int, estimate: bool = False):
        """:meth:`predict` over ``ticks`` targets as one function (the tick pipeline binds the one of
        its loop delay): ``predict(state, targets, r_prev, disturbance)``; with ``estimate``,
        ``predict(x, targets, r_prev)`` of the 5-state estimate ``x = (x1, x2, ẋ1, ẋ2, d)`` itself."""
        predict = self._predictors.get((ticks, estimate))
        if predict is None:
            predict = self._predictors[ticks, estimate] = self._written_out(ticks, estimate)
        return predict

    def _written_out(self, ticks: int, estimate: bool = False):
        """``predict`` over ``ticks`` targets as one function of plain floats, its map's
        coefficients literals: each row the sum ``0 + h_0 u_0 + h_1 u_1 + …`` of
        ``u = [x1, x2, ẋ1, ẋ2, x1 − ẋ1 T_f, r_prev, r_1 … r_n]`` left to right, as
        ``sum(map(mul, h, u))`` added on CPython 3.11, before it was written out (the same
        to the last bit there; and no longer dependent on how ``sum`` adds: 3.12's compensates)."""
        u = ["x1", "x2", "v1", "v2", "u4", "r_prev"] + [f"t{i}" for i in range(ticks)]
        rows = self._horizon(ticks)
        c = self._disturbance_horizon(ticks)
        sums = ["0.0 + " + " + ".join(f"{h!r} * {name}" for h, name in zip(row, u)) for row in rows]
        targets = "".join(f"t{i}, " for i in range(ticks))
        head = (["def predict(x, targets, r_prev):", "    x1, x2, v1, v2, disturbance = x"] if estimate else
                ["def predict(state, targets, r_prev, disturbance=0.0):", "    x1, x2, v1, v2 = state"])
        source = "\n".join([
            *head,
            f"    {targets} = targets" if ticks else "    pass",
            f"    u4 = x1 - v1 * {self.fine_period!r}",
            *(f"    y{i} = {total}" for i, total in enumerate(sums)),
            "    if disturbance:",
            "        return (" + ", ".join(f"y{i} + {c[i]!r} * disturbance" for i in range(4)) + ")",
            "    return (y0, y1, y2, y3)",
        ]) + "\n"
        namespace: dict = {}
        exec(compile(source, f"<rasidctl.estimator.pd_predictor horizon {ticks}>", "exec"), namespace)  # noqa: S102
        return namespace["predict"]
