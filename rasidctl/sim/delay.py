"""The drive's PD loop with its setpoints acting a fraction of a tick late.

Level 3 models the loop delay as a transport delay of the encoder and
accelerometer samples in whole ticks (:mod:`rasidctl.sim.sensors`).  A delay
that is not a whole number of ticks — a setpoint that reaches the drive part
way through a tick and is applied from then on, as with the paper's USB link
without scheduled setpoints — is modelled here on the actuation side, at the
resolution of the drive's 10 kHz PD sub-steps.

Without delay the drive interpolates the setpoint of tick ``k`` over the
interval that follows it (:class:`~rasidctl.sim.plants.SetpointInterpolatingPD`)::

    r_j = r(k−1) + (r(k) − r(k−1)) j / N,      j = 1 … N.

With a delay of ``m`` sub-steps (``0 ≤ m < N``) the whole interpolated path
is shifted by ``m`` fine periods: the first ``m`` sub-steps of the interval
still finish the previous ramp, ``r(k−2) → r(k−1)``, and the new ramp starts
``m`` sub-steps late::

    r_j = r(k−2) + (r(k−1) − r(k−2)) (N − m + j) / N,   j ≤ m
    r_j = r(k−1) + (r(k) − r(k−1)) (j − m) / N,          j > m.

The PD law, clamp and quantised encoder are those of the drive (Eq. 13's
counterpart on the drive side): ``F_j = kp (r_j − x1_j) + (kd/T_f)(r_j −
r_{j−1} − x1_j + x1_{j−1})``, clamped at ``±F_max``.
"""

from __future__ import annotations

import math

import numpy as np

from rasidctl.config import PDGains
from rasidctl.method.model import StateSpace
from rasidctl.sim.plants import SetpointInterpolatingPD


class DelayedSetpointPD(SetpointInterpolatingPD):
    """:class:`SetpointInterpolatingPD` with the setpoint path ``delay_substeps`` late.

    Parameters
    ----------
    plant, pd, period, substeps, force_limit, encoder_resolution
        As for :class:`~rasidctl.sim.plants.SetpointInterpolatingPD`.
    delay_substeps : int
        Actuation delay in PD sub-steps, ``0 ≤ delay_substeps < substeps``
        (a delay of a whole tick belongs in the sensor transport delay).
        With 0 the plant is exactly its parent.
    """

    def __init__(
        self, plant: StateSpace, pd: PDGains, period: float, substeps: int, force_limit: float,
        encoder_resolution: float = 0.0, delay_substeps: int = 0,
    ) -> None:
        delay_substeps = int(delay_substeps)
        if not 0 <= delay_substeps < int(substeps):
            raise ValueError(f"delay_substeps must be in [0, {int(substeps)}), got {delay_substeps}")
        self.delay_substeps = delay_substeps
        super().__init__(plant, pd, period, substeps, force_limit, encoder_resolution)

    def reset(self, state) -> None:
        super().reset(state)
        self.r_prev2 = float(state[0])

    def setpoint_path(self, r: float) -> list[float]:
        """The ``N`` fine setpoints the drive applies in the interval after ``r``."""
        n, m = self.substeps, self.delay_substeps
        a, b = self.r_prev2, self.r_prev
        return [a + (b - a) * (n - m + j) / n if j <= m else b + (r - b) * (j - m) / n for j in range(1, n + 1)]

    def advance(self, u: float, r: float) -> tuple:
        if self.delay_substeps == 0:
            self.r_prev2 = self.r_prev
            return super().advance(u, r)
        n, m = self.substeps, self.delay_substeps
        path = self.setpoint_path(r)
        # the fine setpoint of the sub-step before this interval's first one
        r_last = self.r_prev2 + (self.r_prev - self.r_prev2) * (n - m) / n
        x = np.array(self.state)
        x1_prev = self.x1_prev_fine
        kp, kd, limit, quantise = self.kp, self.kd, self.force_limit, self._quantise
        forces = np.empty(n)
        for j, r_j in enumerate(path):
            x1 = quantise(x[0])
            force = kp * (r_j - x1) + kd * (r_j - r_last - x1 + x1_prev)
            if abs(force) > limit:
                force = math.copysign(limit, force)
                self.saturated_substeps += 1
            forces[j] = force
            r_last, x1_prev = r_j, x1
            x = self.phi @ x + self.gamma * force
        self.x1_prev_fine = x1_prev
        self.peak_force = max(self.peak_force, float(np.abs(forces).max()))
        self.last_force = float(forces[-1])
        self.mean_force = float(forces.mean())
        self.r_prev2, self.r_prev = self.r_prev, r
        self.state = tuple(float(v) for v in x)
        return self.state
