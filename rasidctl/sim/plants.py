"""Simulated plants, each with the actuator path of one simulation level.

Every plant has ``reset(state)`` and ``advance(u, r) -> state``: given the
controller's force ``u(k)`` [N] and setpoint ``r(k)`` [m] of tick ``k`` it
returns ``X(k+1) = [x1, x2, ẋ1, ẋ2]`` as a tuple of floats, and keeps
``peak_force`` (largest |force| actually applied, N),
``saturated_substeps``, ``last_force`` (the force of the last sub-step,
i.e. the force acting at the sample instant ``k+1`` [N]) and ``mean_force``
(the mean force over the tick [N]).

Level 2 runs ``N = pd_hz / control_hz`` PD sub-steps per tick.  Each such
plant has an explicit sub-step implementation (``advance_substeps``, the
reference, easy to read) and a *lifted* one: the sub-step recursion is linear
while no sub-step force saturates, so ``N`` steps collapse into one exact
affine map computed once by feeding unit vectors through the reference.
``advance`` uses the lifted map and falls back to the reference in any tick
where a sub-step would saturate; tests check the two agree to round-off.
"""

from __future__ import annotations

import math

import numpy as np

from rasidctl.config import PDGains
from rasidctl.method.design import zoh
from rasidctl.method.drive_pd import lifted_tick
from rasidctl.method.model import StateSpace


class DesignModelPlant:
    """Level 1: ``X(k+1) = Ad X(k) + Bd u(k)`` — the discretised design model.

    ``Ad``, ``Bd`` come from :func:`rasidctl.method.design.discretise` of the *true*
    parameters (equal to the design's for the nominal plant).  The setpoint
    is ignored: the force acts directly.
    """

    def __init__(self, Ad: np.ndarray, Bd: np.ndarray, force_limit: float) -> None:
        self._a = tuple(tuple(float(v) for v in row) for row in Ad)
        self._b = tuple(float(v) for v in np.ravel(Bd))
        self.force_limit = float(force_limit)
        self.reset((0.0, 0.0, 0.0, 0.0))

    def reset(self, state) -> None:
        self.state = tuple(float(v) for v in state)
        self.peak_force = 0.0
        self.saturated_substeps = 0
        self.last_force = self.mean_force = 0.0

    def advance(self, u: float, r: float) -> tuple:
        (a00, a01, a02, a03), (a10, a11, a12, a13), (a20, a21, a22, a23), (a30, a31, a32, a33) = self._a
        b0, b1, b2, b3 = self._b
        x1, x2, v1, v2 = self.state
        self.last_force = self.mean_force = u
        if abs(u) > self.peak_force:
            self.peak_force = abs(u)
        self.state = (
            a00 * x1 + a01 * x2 + a02 * v1 + a03 * v2 + b0 * u,
            a10 * x1 + a11 * x2 + a12 * v1 + a13 * v2 + b1 * u,
            a20 * x1 + a21 * x2 + a22 * v1 + a23 * v2 + b2 * u,
            a30 * x1 + a31 * x2 + a32 * v1 + a33 * v2 + b3 * u,
        )
        return self.state


def _discretise_pd(model, plant: StateSpace, pd: PDGains, period: float, substeps: int, force_limit: float) -> None:
    """The attributes both level-2 PD models share: ``substeps`` ``N``, the fine
    period ``T_f = T / N`` [s], the plant's ZOH ``phi, gamma`` at ``T_f``, the
    PD gains as the drive applies them per fine step (``kp`` [N/m],
    ``kd / T_f`` [N/m]) and the force limit [N]."""
    model.substeps = int(substeps)
    model.fine_period = period / model.substeps
    model.phi, model.gamma = zoh(plant, model.fine_period)
    model.kp = pd.kp
    model.kd = pd.kd / model.fine_period
    model.force_limit = float(force_limit)


class ForceInterpolatingPD:
    """Level 2 as the paper describes it.

    Between ticks the force command is interpolated,
    ``u_j = u(k−1) + (u(k) − u(k−1)) j / N`` for ``j = 1…N``; Eq. 13 at the
    fine period turns each ``u_j`` into an intermediate setpoint ``r_j`` using
    the base position at that sub-step, and the RASID's PD law at the fine
    period turns ``r_j`` back into the force applied (``= u_j`` up to
    round-off, clamped at ``±F_max``), held for one sub-step (ZOH plant at the
    fine period).

    The Eq. 13 → PD round trip returns ``u_j`` whatever the stored history
    ``(r_{j−1}, x1_{j−1})`` is, so the lifted path need not update that
    history; the reference path computes it only to show the round trip.
    """

    def __init__(self, plant: StateSpace, pd: PDGains, period: float, substeps: int, force_limit: float) -> None:
        _discretise_pd(self, plant, pd, period, substeps, force_limit)
        self._lift()
        self.reset((0.0, 0.0, 0.0, 0.0))

    def reset(self, state) -> None:
        self.state = tuple(float(v) for v in state)
        self.u_prev = 0.0
        self.r_fine = float(state[0])
        self.x1_fine = float(state[0])
        self.peak_force = 0.0
        self.saturated_substeps = 0
        self.last_force = self.mean_force = 0.0

    def advance_substeps(self, u: float, r: float) -> tuple:
        """Reference implementation: ``N`` explicit PD sub-steps."""
        x = np.array(self.state)
        kp, kd, limit = self.kp, self.kd, self.force_limit
        total = 0.0
        for j in range(1, self.substeps + 1):
            u_j = self.u_prev + (u - self.u_prev) * j / self.substeps
            x1 = x[0]
            r_j = (u_j + kd * self.r_fine + (kp + kd) * x1 - kd * self.x1_fine) / (kp + kd)  # Eq. 13
            force = kp * (r_j - x1) + kd * (r_j - self.r_fine - x1 + self.x1_fine)  # RASID PD
            self.r_fine, self.x1_fine = r_j, x1
            if abs(force) > limit:
                force = math.copysign(limit, force)
                self.saturated_substeps += 1
            self.peak_force = max(self.peak_force, abs(force))
            x = self.phi @ x + self.gamma * force
            total += force
        self.last_force = float(force)
        self.mean_force = total / self.substeps
        self.u_prev = u
        self.state = tuple(float(v) for v in x)
        return self.state

    def _lift(self) -> None:
        # X(k+1) = A_L X(k) + g_prev u(k-1) + g_cur u(k): superpose unit inputs.
        n = self.substeps
        phi_pow = [np.linalg.matrix_power(self.phi, n - j) for j in range(1, n + 1)]
        a_lift = np.linalg.matrix_power(self.phi, n)
        g_prev = sum(p @ self.gamma * (1 - j / n) for p, j in zip(phi_pow, range(1, n + 1)))
        g_cur = sum(p @ self.gamma * (j / n) for p, j in zip(phi_pow, range(1, n + 1)))
        self._a = tuple(tuple(float(v) for v in row) for row in a_lift)
        self._gp = tuple(float(v) for v in g_prev)
        self._gc = tuple(float(v) for v in g_cur)

    def advance(self, u: float, r: float) -> tuple:
        """Lifted: exact while |u| ≤ F_max (interpolated forces then stay inside)."""
        limit = self.force_limit
        if abs(u) > limit or abs(self.u_prev) > limit:
            return self.advance_substeps(u, r)
        (a00, a01, a02, a03), (a10, a11, a12, a13), (a20, a21, a22, a23), (a30, a31, a32, a33) = self._a
        p0, p1, p2, p3 = self._gp
        c0, c1, c2, c3 = self._gc
        x1, x2, v1, v2 = self.state
        up = self.u_prev
        peak = abs(u) if abs(u) > abs(up) else abs(up)
        if peak > self.peak_force:
            self.peak_force = peak
        self.last_force = u  # the last sub-step applies u_N = u(k)
        n = self.substeps
        self.mean_force = up + (u - up) * (n + 1) / (2 * n)
        self.state = (
            a00 * x1 + a01 * x2 + a02 * v1 + a03 * v2 + p0 * up + c0 * u,
            a10 * x1 + a11 * x2 + a12 * v1 + a13 * v2 + p1 * up + c1 * u,
            a20 * x1 + a21 * x2 + a22 * v1 + a23 * v2 + p2 * up + c2 * u,
            a30 * x1 + a31 * x2 + a32 * v1 + a33 * v2 + p3 * up + c3 * u,
        )
        self.u_prev = u
        return self.state


class SetpointInterpolatingPD:
    """Level 2 as the real drive (and ``sim_device``) works.

    The host converts ``u(k)`` into ``r(k)`` by Eq. 13 at the *control*
    period; the drive interpolates the setpoint linearly,
    ``r_j = r(k−1) + (r(k) − r(k−1)) j / N``, and runs its PD law at the fine
    period on the base position, ``F_j = kp (r_j − x1_j) + (kd/T_f)(r_j −
    r_{j−1} − x1_j + x1_{j−1})``, clamped at ``±F_max``.  The applied force then
    differs from ``u`` by the PD's own dynamics within the tick.
    """

    def __init__(
        self, plant: StateSpace, pd: PDGains, period: float, substeps: int, force_limit: float,
        encoder_resolution: float = 0.0,
    ) -> None:
        _discretise_pd(self, plant, pd, period, substeps, force_limit)
        self.encoder_resolution = float(encoder_resolution)
        self.reset((0.0, 0.0, 0.0, 0.0))
        self._lift()

    def reset(self, state) -> None:
        self.state = tuple(float(v) for v in state)
        self.r_prev = float(state[0])
        self.x1_prev_fine = self._quantise(float(state[0]))
        self.peak_force = 0.0
        self.saturated_substeps = 0
        self.last_force = self.mean_force = 0.0

    def _quantise(self, x1: float) -> float:
        res = getattr(self, "encoder_resolution", 0.0)
        return round(x1 / res) * res if res else x1

    def _substeps(self, x: np.ndarray, x1_prev: float, r_prev: float, r: float, clamp: bool):
        forces = np.empty(self.substeps)
        r_last = r_prev
        quantise = self._quantise
        for j in range(1, self.substeps + 1):
            r_j = r_prev + (r - r_prev) * j / self.substeps
            x1 = quantise(x[0]) if clamp else x[0]
            force = self.kp * (r_j - x1) + self.kd * (r_j - r_last - x1 + x1_prev)
            if clamp and abs(force) > self.force_limit:
                force = math.copysign(self.force_limit, force)
                self.saturated_substeps += 1
            forces[j - 1] = force
            r_last, x1_prev = r_j, x1
            x = self.phi @ x + self.gamma * force
        return x, x1_prev, forces

    def advance_substeps(self, u: float, r: float) -> tuple:
        """Reference implementation: ``N`` explicit PD sub-steps."""
        x, self.x1_prev_fine, forces = self._substeps(
            np.array(self.state), self.x1_prev_fine, self.r_prev, r, clamp=True
        )
        self.peak_force = max(self.peak_force, float(np.abs(forces).max()))
        self.last_force = float(forces[-1])
        self.mean_force = float(forces.mean())
        self.r_prev = r
        self.state = tuple(float(v) for v in x)
        return self.state

    def _lift(self) -> None:
        # w = [x1, x2, v1, v2, x1_prev_fine, r_prev, r]: next z = M w, forces = F w
        self._m, self._f = lifted_tick(self.phi, self.gamma, self.kp, self.kd, self.substeps)

    def advance(self, u: float, r: float) -> tuple:
        """Lifted map; falls back to the sub-steps in a tick that saturates.

        With a quantised encoder the PD law is not linear: always sub-steps.
        """
        if self.encoder_resolution:
            return self.advance_substeps(u, r)
        w = np.array((*self.state, self.x1_prev_fine, self.r_prev, r))
        forces = self._f @ w
        peak = float(np.abs(forces).max())
        if peak > self.force_limit:
            return self.advance_substeps(u, r)
        if peak > self.peak_force:
            self.peak_force = peak
        self.last_force = float(forces[-1])
        self.mean_force = float(forces.mean())
        z = self._m @ w
        self.x1_prev_fine = float(z[4])
        self.r_prev = r
        self.state = (float(z[0]), float(z[1]), float(z[2]), float(z[3]))
        return self.state
