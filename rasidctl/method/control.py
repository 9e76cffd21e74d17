"""The per-tick control laws: switched state feedback (Eq. 9–12) and Eq. 13.

The same controller objects run unchanged in the offline simulations, in
the daemon and in the tests.  ``step(state, ref, f_ff, x1_drive)`` is pure
computation on plain floats (no I/O, no numpy on the 4-element vectors:
scalar arithmetic is several times faster at this size, see
``benchmarks/bench_sim.py``) and returns ``(force [N], setpoint [m])``.

:class:`VSCController`, per tick ``k`` with state (estimate)
``X = [x1, x2, ẋ1, ẋ2]`` and reference ``X_d`` (:mod:`rasidctl.method.reference`;
the paper's is ``[x_d, x_d, ẋ_d, ẋ_d]``):

* error ``E = X − X_d``, surface ``σ = S E``;
* gains ``K_i = α_i`` if ``σ e_i > 0`` else ``β_i`` (Eq. 9, Eq. 12);
* force ``u = F_ff + K E + (1 − λ) σ / (S B)`` [N], clamped to ``±F_max``.
  With ``λ = 1`` and ``F_ff = 0`` this is exactly the paper's law, whose
  ``γ`` part makes ``σ(k+1) = 0`` in one step on the design model; ``λ < 1``
  asks only ``σ(k+1) = (1 − λ) σ(k)`` (a slower, more robust reaching law);
* Eq. 13 turns ``u`` into the RASID position setpoint ``r(k)`` [m].
"""

from __future__ import annotations

import copy
import math
from typing import Sequence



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
    resolution : float
        Setpoint quantum [m]; 0 for none.
    """

    __slots__ = ("kp", "kd_discrete", "period", "_inverse_sum", "r_prev", "x1_prev", "resolution")

    def __init__(self, kp: float, kd: float, period: float, resolution: float = 0.0) -> None:
        self.kp = float(kp)
        self.kd_discrete = float(kd) / float(period)
        self.period = float(period)
        self._inverse_sum = 1.0 / (self.kp + self.kd_discrete)
        self.resolution = float(resolution)
        self.r_prev = 0.0
        self.x1_prev = 0.0

    def reset(self, x1: float, r: float | None = None) -> None:
        """Start from rest at base position ``x1`` with previous setpoint ``r``."""
        self.x1_prev = float(x1)
        self.r_prev = float(x1 if r is None else r)

    def __call__(self, u: float, x1: float) -> float:
        """The setpoint for force ``u`` [N] at base position ``x1`` [m].

        With a ``resolution`` (the wire's setpoint quantum, 1 µm) the result
        is rounded, and the rounded value is what the next tick's ``r(k−1)``
        uses — as the drive sees it — so rounding errors never accumulate.
        """
        kd = self.kd_discrete
        r = (u + kd * self.r_prev + (self.kp + kd) * x1 - kd * self.x1_prev) * self._inverse_sum
        if self.resolution:
            r = round(r / self.resolution) * self.resolution
        self.r_prev = r
        self.x1_prev = x1
        return r

    def force(self, r: float, r_prev: float, x1: float, x1_prev: float) -> float:
        """The forward PD law (the force a setpoint produces), for checks."""
        return self.kp * (r - x1) + self.kd_discrete * (r - r_prev - x1 + x1_prev)


class VSCController:
    """The variable-structure tip controller (Eq. 9–12, plus options).

    Parameters
    ----------
    design : VSCDesign
        Surface ``S`` and switched gains ``α``, ``β`` (Eq. 12).
    force_limit : float
        Amplifier saturation ``F_max`` [N].
    converter : SetpointConverter
        Eq. 13 at the control period.
    reaching_rate : float
        ``λ`` in (0, 1]; 1 is the paper's law.
    lead : float
        ``L`` [s]: Eq. 13 is applied at the base position where the drive's PD
        meets the target, ``L`` after the state's time
        (:mod:`rasidctl.method.pd_reference`, 0.9 ms for the RASID drive), extrapolated
        along the reference::

            x1(t + L) ≈ x1 + L ẋ1_d + (L² / 2) ẍ1_d,   ẍ1_d ≈ (ẋ1_d(k) − ẋ1_d(k−1)) / T

        With the reference's force of ``t + L`` (:func:`rasidctl.method.pd_reference.plan_closed_loop`)
        the force is then on time; 0 (the paper's timing) puts Eq. 13 at the
        state's own base position, and the drive reaches each force one tick
        late: ``kp ẋ1 L`` ≈ 55 N against the motion at the 55 mm move's speed.
    period : float
        ``T`` [s] (for ``ẍ1_d``; needed with a ``lead``).

    Attributes
    ----------
    ticks, saturated_ticks, switches : int
        Counters since :meth:`reset`: ticks run, ticks where ``|u|`` exceeded
        the limit, ticks where the selected gain pattern changed.
    sigma, force_unclamped : float
        Values of the last tick (diagnostics).
    """

    def __init__(
        self, design, force_limit: float, converter: SetpointConverter, reaching_rate: float = 1.0,
        lead: float = 0.0, period: float | None = None,
    ) -> None:
        self._set_lead(lead, period)
        self.S = tuple(float(v) for v in design.S)
        self.alpha = tuple(float(v) for v in design.alpha)
        self.beta = tuple(float(v) for v in design.beta)
        SB = float(getattr(design, "SB", 0.0))
        if not 0.0 < reaching_rate <= 1.0:
            raise ValueError(f"reaching_rate must be in (0, 1], got {reaching_rate!r}")
        self.reaching_rate = float(reaching_rate)
        self._sigma_gain = (1.0 - reaching_rate) / SB if reaching_rate < 1.0 else 0.0
        self.force_limit = float(force_limit)
        self.converter = converter
        self.reset(0.0)

    def _set_lead(self, lead: float, period: float | None) -> None:
        lead = float(lead)
        if not 0.0 <= lead < 1.0:
            raise ValueError(f"lead must be in [0, 1) s, got {lead!r}")
        if lead and not (period is not None and period > 0.0):
            raise ValueError("a lead needs the control period")
        self.lead = lead
        self._half_lead_sq_rate = 0.5 * lead * lead / period if lead else 0.0
        self._v1_prev: float | None = None

    def reset(self, x1: float) -> None:
        """Forget the past: counters to 0, Eq. 13 history at rest at ``x1``."""
        self.converter.reset(x1)
        self._v1_prev = None
        self.ticks = 0
        self.saturated_ticks = 0
        self.switches = 0
        self._pattern = -1
        self.sigma = 0.0
        self.force_unclamped = 0.0

    def force(self, state: Sequence[float], ref: Sequence[float], f_ff: float = 0.0) -> float:
        """Switched-gain force ``u`` [N], clamped; updates the counters."""
        e1 = state[0] - ref[0]
        e2 = state[1] - ref[1]
        e3 = state[2] - ref[2]
        e4 = state[3] - ref[3]
        S, alpha, beta = self.S, self.alpha, self.beta
        sigma = S[0] * e1 + S[1] * e2 + S[2] * e3 + S[3] * e4
        pattern = 0
        u = f_ff + self._sigma_gain * sigma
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
        self.force_unclamped = u  # (_clamp, inlined: every tick)
        self.ticks += 1
        limit = self.force_limit
        if u > limit or u < -limit:
            self.saturated_ticks += 1
            u = math.copysign(limit, u)
        return u

    def _clamp(self, u: float) -> float:
        self.force_unclamped = u
        self.ticks += 1
        limit = self.force_limit
        if u > limit or u < -limit:
            self.saturated_ticks += 1
            u = math.copysign(limit, u)
        return u

    def step(
        self, state: Sequence[float], ref: Sequence[float], f_ff: float = 0.0, x1_drive: float | None = None
    ) -> tuple[float, float]:
        """One 1 kHz tick: ``(force [N], RASID setpoint r [m])``.

        ``x1_drive`` is the base position the drive's PD loop sees (its
        encoder) for Eq. 13; by default the state's ``x1``.
        """
        u = self.force(state, ref, f_ff)
        x1 = state[0] if x1_drive is None else x1_drive
        lead = self.lead
        if lead:
            v1 = ref[2]
            v1_prev = self._v1_prev
            self._v1_prev = v1
            x1 += lead * v1 if v1_prev is None else lead * v1 + self._half_lead_sq_rate * (v1 - v1_prev)
        return u, self.converter(u, x1)

    def reanchor(self, r_prev: float, x1_prev: float, ref: Sequence[float]) -> None:
        """After a gap in the commands, Eq. 13's history as the drive will have it:
        ``r(k−1) = r_prev`` (the target scheduled there) and ``x1(k−1) = x1_prev``
        (the base predicted there), with this law's lead on the reference speed
        ``ref[2]`` (the reference's speed one tick earlier differs by a·T)."""
        converter = self.converter
        converter.r_prev = r_prev
        converter.x1_prev = x1_prev + self.lead * ref[2] if self.lead else x1_prev
        self._v1_prev = ref[2] if self.lead else None

    def planned_setpoints(self, rows, x0: float = 0.0) -> list:
        """The setpoints of a perfect run along ``rows`` ``((x1_d, x2_d, ẋ1_d, ẋ2_d), F)``
        offset by ``x0``, from rest at ``x0``: the state on its reference, so
        ``u = F`` and Eq. 13 at the base this law would use (its ``lead``).
        The daemon's stall bridge."""
        converter = copy.copy(self.converter)
        converter.reset(x0)
        lead, half = self.lead, self._half_lead_sq_rate
        setpoints = []
        v1_prev = None
        for row, force in rows:
            x1, v1 = row[0] + x0, row[2]
            if lead:
                x1 += lead * v1 if v1_prev is None else lead * v1 + half * (v1 - v1_prev)
            v1_prev = v1
            u = force if -self.force_limit <= force <= self.force_limit else math.copysign(self.force_limit, force)
            setpoints.append(converter(u, x1))
        return setpoints


class LQRController(VSCController):
    """Full state feedback ``u = F_ff − K E`` with the same estimator: the
    paper's comparison ("data was collected using an LQR control approach").

    ``K`` is the discrete LQR gain of the 4-state design model.
    """

    def __init__(self, gain: Sequence[float], force_limit: float, converter: SetpointConverter,
                 lead: float = 0.0, period: float | None = None) -> None:
        self._set_lead(lead, period)
        self.K = tuple(float(v) for v in gain)
        self.force_limit = float(force_limit)
        self.converter = converter
        self.reaching_rate = 1.0
        self.reset(0.0)

    def force(self, state: Sequence[float], ref: Sequence[float], f_ff: float = 0.0) -> float:
        K = self.K
        u = f_ff - (
            K[0] * (state[0] - ref[0]) + K[1] * (state[1] - ref[1])
            + K[2] * (state[2] - ref[2]) + K[3] * (state[3] - ref[3])
        )
        return self._clamp(u)


class PDPassThrough:
    """The paper's baseline (``pd-paper``): the tip trajectory goes straight to the drive's PD.

    The setpoint for the interval of tick ``k`` is the reference tip position
    ``x_d(k)`` of that tick, which the drive's interpolating PD reaches at the
    end of the interval: one tick late (:mod:`rasidctl.method.pd_reference`). The
    returned force is what the PD law will roughly produce (for logs and the
    estimator's prediction), ``kp (r − x1)``.
    """

    def __init__(self, kp: float, force_limit: float) -> None:
        self.kp = float(kp)
        self.force_limit = float(force_limit)
        self.reset(0.0)

    def reset(self, x1: float) -> None:
        self.ticks = 0
        self.saturated_ticks = 0
        self.switches = 0
        self.sigma = 0.0
        self.force_unclamped = 0.0

    def step(
        self, state: Sequence[float], ref: Sequence[float], f_ff: float = 0.0, x1_drive: float | None = None
    ) -> tuple[float, float]:
        r = ref[1]
        x1 = state[0] if x1_drive is None else x1_drive
        u = self.kp * (r - x1)
        self.ticks += 1
        limit = self.force_limit
        if u > limit or u < -limit:
            self.saturated_ticks += 1
            u = math.copysign(limit, u)
        return u, r

    def reanchor(self, r_prev: float, x1_prev: float, ref: Sequence[float]) -> None:
        """No history: the setpoint is the reference itself."""

    def planned_setpoints(self, rows, x0: float = 0.0) -> list:
        """The setpoints this law sends along ``rows`` offset by ``x0``: the tip reference itself."""
        return [row[1] + x0 for row, _ in rows]


class FeedForwardPD:
    """The drive's PD alone on planned setpoints: Eq. 13 applied open loop along the reference.

    ``pd``, ``ff`` and the shapers (:mod:`rasidctl.method.laws`). Their references
    (:mod:`rasidctl.method.pd_reference`) hold in row ``k`` the base reference
    ``b_k`` and the force ``F_k`` of the end of the interval the setpoint acts
    on; the setpoint is Eq. 13 of that force at that base position::

        r(k) = (F_k + Kd r(k−1) + (kp + Kd) b_k − Kd b_{k−1}) / (kp + Kd),   Kd = kd / T

    — no state feedback: the drive's PD is the only loop. It is the same
    :class:`SetpointConverter` arithmetic the daemon's stall bridge applies to
    the reference (:meth:`planned_setpoints`), so the bridge plans exactly
    this law's setpoints.

    The returned force is what the drive's PD will make of the setpoint:
    the planned ``F_k`` less the PD's response to the base's offset from its
    reference, ``δ_k = x1 − b_{k−1}`` (``x1`` the base position the drive
    sees at the start of the interval, where the previous row's target
    meets it)::

        u = F_k − kp δ_k − Kd (δ_k − δ_{k−1})

    (Eq. 13's forward law on the offset; ``u = F_k`` with the base on its
    reference), clamped to ``±F_max`` and counted: for logs, the diagnostic
    ``force_ff`` on the wire, the saturation monitor, and the simulation
    plants that apply a force rather than a setpoint (level 1, the paper's
    level-2 PD model).

    Parameters
    ----------
    converter : SetpointConverter
        Eq. 13 at the control period with the drive's gains.
    force_limit : float
        ``F_max`` [N].
    """

    def __init__(self, converter: SetpointConverter, force_limit: float) -> None:
        self.converter = converter
        self.force_limit = float(force_limit)
        self.reset(0.0)

    def reset(self, x1: float) -> None:
        """At rest at ``x1``: Eq. 13's history and the forward law's; counters to 0."""
        self.converter.reset(x1)
        self._base_prev = float(x1)
        self._offset_prev = 0.0
        self.ticks = 0
        self.saturated_ticks = 0
        self.switches = 0
        self.sigma = 0.0
        self.force_unclamped = 0.0

    def step(
        self, state: Sequence[float], ref: Sequence[float], f_ff: float = 0.0, x1_drive: float | None = None
    ) -> tuple[float, float]:
        """One tick: ``(force [N], setpoint r [m])``; the setpoint depends on the reference alone."""
        converter = self.converter
        base = ref[0]
        r = converter(f_ff, base)
        offset = (state[0] if x1_drive is None else x1_drive) - self._base_prev
        u = f_ff - converter.kp * offset - converter.kd_discrete * (offset - self._offset_prev)
        self._base_prev, self._offset_prev = base, offset
        self.force_unclamped = u
        self.ticks += 1
        limit = self.force_limit
        if u > limit or u < -limit:
            self.saturated_ticks += 1
            u = math.copysign(limit, u)
        return u, r

    def reanchor(self, r_prev: float, x1_prev: float, ref: Sequence[float]) -> None:
        """After a gap: Eq. 13's history is the target scheduled at the tick before and
        the base *reference* there (this law's setpoints depend on the reference
        alone), approximated by ``ref[0] − ref[2]·T``; the forward law's offset too."""
        converter = self.converter
        base_prev = ref[0] - ref[2] * converter.period
        converter.r_prev = r_prev
        converter.x1_prev = base_prev
        self._base_prev = base_prev
        self._offset_prev = x1_prev - base_prev

    def planned_setpoints(self, rows, x0: float = 0.0) -> list:
        """The setpoints this law sends along ``rows`` offset by ``x0`` (:func:`planned_setpoints`),
        computed on a copy of its converter."""
        return planned_setpoints(copy.copy(self.converter), rows, x0)


def planned_setpoints(converter: SetpointConverter, rows, x0: float = 0.0) -> list:
    """Eq. 13 along reference ``rows`` ``((x1_d, …), F)`` offset by ``x0``, from rest at ``x0``.

    The setpoints of a perfect run of any law on these rows — the daemon's
    stall bridge — and exactly the setpoints :class:`FeedForwardPD` sends.
    """
    converter.reset(x0)
    return [converter(force, row[0] + x0) for row, force in rows]
