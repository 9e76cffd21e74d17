"""The per-tick control law: switched state feedback (Eq. 9–12) and Eq. 13.

One :class:`VSCController` runs unchanged in the offline simulations, in the
daemon and in the tests.  ``step`` is pure computation on plain floats (no
I/O, no numpy on the 4-element vectors: scalar arithmetic is several times
faster at this size, see ``benchmarks/bench_sim.py``).

Per tick ``k`` with state (estimate) ``X = [x1, x2, ẋ1, ẋ2]`` and tip
reference ``(x_d, ẋ_d)``:

* error ``E = X − [x_d, x_d, ẋ_d, ẋ_d]`` (the paper penalises only the tip
  error, so the base is referenced to the tip's trajectory);
* surface ``σ = S E``;
* gains ``K_i = α_i`` if ``σ e_i > 0`` else ``β_i`` (Eq. 9);
* force ``u = K E`` [N], clamped to ``±F_max``;
* Eq. 13 turns ``u`` into the RASID position setpoint ``r(k)`` [m].
"""

from __future__ import annotations

import math
from typing import Sequence

from rasidctl.design import VSCDesign


class SetpointConverter:
    """Eq. 13: the PD setpoint that makes the drive produce the force ``u``.

    The drive's PD law at sample period ``T`` is
    ``u(k) = Kp [r(k) − x1(k)] + Kd [r(k) − r(k−1) − x1(k) + x1(k−1)]``,
    so ``r(k) = (u(k) + Kd r(k−1) + (Kp + Kd) x1(k) − Kd x1(k−1)) / (Kp + Kd)``.

    Parameters
    ----------
    kp : float
        Proportional gain [N/m].
    kd : float
        Continuous derivative gain [N s/m]; the discrete ``Kd = kd / period``.
    period : float
        The sample period at which the conversion is applied [s].
    """

    __slots__ = ("kp", "kd_discrete", "_inverse_sum", "r_prev", "x1_prev")

    def __init__(self, kp: float, kd: float, period: float) -> None:
        self.kp = float(kp)
        self.kd_discrete = float(kd) / float(period)
        self._inverse_sum = 1.0 / (self.kp + self.kd_discrete)
        self.r_prev = 0.0
        self.x1_prev = 0.0

    def reset(self, x1: float, r: float | None = None) -> None:
        """Start from rest at base position ``x1`` with previous setpoint ``r``."""
        self.x1_prev = float(x1)
        self.r_prev = float(x1 if r is None else r)

    def __call__(self, u: float, x1: float) -> float:
        kd = self.kd_discrete
        r = (u + kd * self.r_prev + (self.kp + kd) * x1 - kd * self.x1_prev) * self._inverse_sum
        self.r_prev = r
        self.x1_prev = x1
        return r

    def force(self, r: float, r_prev: float, x1: float, x1_prev: float) -> float:
        """The forward PD law (the force a setpoint produces), for checks."""
        return self.kp * (r - x1) + self.kd_discrete * (r - r_prev - x1 + x1_prev)


class VSCController:
    """The paper's variable-structure tip controller.

    Parameters
    ----------
    design : VSCDesign
        Surface ``S`` and switched gains ``α``, ``β`` (Eq. 12).
    force_limit : float
        Amplifier saturation ``F_max`` [N].
    converter : SetpointConverter
        Eq. 13 at the control period.

    Attributes
    ----------
    ticks, saturated_ticks, switches : int
        Counters since :meth:`reset`: ticks run, ticks where ``|u|`` exceeded
        the limit, ticks where the selected gain pattern changed.
    sigma, force_unclamped : float
        Values of the last tick (diagnostics).
    """

    def __init__(self, design: VSCDesign, force_limit: float, converter: SetpointConverter) -> None:
        self.S = tuple(float(v) for v in design.S)
        self.alpha = tuple(float(v) for v in design.alpha)
        self.beta = tuple(float(v) for v in design.beta)
        self.force_limit = float(force_limit)
        self.converter = converter
        self.reset(0.0)

    def reset(self, x1: float) -> None:
        """Forget the past: counters to 0, Eq. 13 history at rest at ``x1``."""
        self.converter.reset(x1)
        self.ticks = 0
        self.saturated_ticks = 0
        self.switches = 0
        self._pattern = -1
        self.sigma = 0.0
        self.force_unclamped = 0.0

    def force(self, state: Sequence[float], x_d: float, v_d: float) -> float:
        """Switched-gain force ``u = K E`` [N], clamped; updates the counters."""
        e1 = state[0] - x_d
        e2 = state[1] - x_d
        e3 = state[2] - v_d
        e4 = state[3] - v_d
        S, alpha, beta = self.S, self.alpha, self.beta
        sigma = S[0] * e1 + S[1] * e2 + S[2] * e3 + S[3] * e4
        pattern = 0
        u = 0.0
        if sigma * e1 > 0.0:
            u += alpha[0] * e1
            pattern |= 1
        else:
            u += beta[0] * e1
        if sigma * e2 > 0.0:
            u += alpha[1] * e2
            pattern |= 2
        else:
            u += beta[1] * e2
        if sigma * e3 > 0.0:
            u += alpha[2] * e3
            pattern |= 4
        else:
            u += beta[2] * e3
        if sigma * e4 > 0.0:
            u += alpha[3] * e4
            pattern |= 8
        else:
            u += beta[3] * e4
        if pattern != self._pattern:
            if self._pattern >= 0:
                self.switches += 1
            self._pattern = pattern
        self.sigma = sigma
        self.force_unclamped = u
        self.ticks += 1
        limit = self.force_limit
        if u > limit or u < -limit:
            self.saturated_ticks += 1
            u = math.copysign(limit, u)
        return u

    def step(
        self, state: Sequence[float], x_d: float, v_d: float, x1_drive: float | None = None
    ) -> tuple[float, float]:
        """One 1 kHz tick: ``(force [N], RASID setpoint r [m])``.

        ``x1_drive`` is the base position the drive's PD loop sees (its
        encoder) for Eq. 13; by default the state's ``x1``.
        """
        u = self.force(state, x_d, v_d)
        return u, self.converter(u, state[0] if x1_drive is None else x1_drive)
