r"""References for the laws that act through the drive's PD alone: ``pd``, ``ff``, the shapers.

These laws send no feedback of their own: each tick's setpoint is planned
from the reference, so that the drive's PD, with the base on its reference,
produces a chosen force. This module says which setpoint that is, and
builds the per-tick rows the law (:class:`rasidctl.method.control.FeedForwardPD`)
turns into it.

The drive's PD law
------------------
At PD sub-step ``i = 1 … N`` of the interval that starts at tick ``j``
(``sim_device/pd.py``, binding; ``T_f = T / N``)::

    r_i = r(j−1) + (r(j) − r(j−1)) i / N
    F_i = kp (r_i − x1(t_j + (i−1) T_f)) + (kd / T_f) (r_i − r_{i−1} − Δx1_i)

— the continuous ``F = kp (r − x1) + kd d/dt (r − x1)`` on the interpolated
target, with the encoder read at the *start* of each sub-step and compared
with the target of its *end*. So the setpoint ``r(j)``, reached at the end of
the interval (``t_{j+1}``), meets the base position of ``t_{j+1} − T_f``.

Setpoint on time, force through the setpoint
--------------------------------------------
With the base on its reference ``x_ref(t)`` the PD force is
``F = kp e + kd ė`` of the setpoint offset ``e = r − x_ref``; to make it a
chosen ``F_ff(t)`` the target at ``t_{j+1}`` must be
``r(j) = b_j + e_j`` with ``b_j = x_ref(t_j + L)``, ``L = T − T_f =
(N − 1) T / N`` (:func:`on_time_lead`; 0.9 ms at 1 kHz / 10 kHz), and ``e``
solving ``kp e + kd ė = F_ff`` at the control period (backward difference,
exact for the mean of the interpolated derivative term over an interval)::

    kp e_j + (kd / T) (e_j − e_{j−1}) = F_j,    F_j = F_ff(t_j + L)

which is Eq. 13 with ``u = F_j`` and ``x1 = b_j``::

    r(j) = (F_j + Kd r(j−1) + (kp + Kd) b_j − Kd b_{j−1}) / (kp + Kd),   Kd = kd / T

(the recursion's pole ``Kd / (kp + Kd)`` = 0.89 is stable for any gains).
The force at the last sub-step of each interval is then ``F_j`` and in
between it is interpolated (to ``O(T²)``). Without the lead — the setpoint
``x_ref(t_j)`` for the interval of tick ``j``, as ``pd-paper`` sends it — the
PD reaches each target one tick late: a built-in lag of ``ẋ T`` (0.41 mm at
0.41 m/s), or ``kp ẋ T`` = 62 N of force against the motion.

The rows
--------
Row ``j`` is ``((b_j, x_d(t_j), ḃ_j, ẋ_d(t_j)), F_j)``: base reference and
force of ``t_j + L``, tip reference of ``t_j`` (what the tip is scored
against; :attr:`rasidctl.method.reference.Reference.lead`). Two kinds:

* ``rigid`` (``pd`` and the shapers): the reference of a rigid-axis servo —
  the base on the commanded tip trajectory ``x_c`` (``x_d`` itself, or the
  shaped command of :mod:`rasidctl.method.shaping`), ``b = x_c``, and
  ``F_ff = m_ff ẍ_c + b_ff ẋ_c``: acceleration feed-forward through the
  moving mass ``m_ff`` [kg] (``control.pd_accel_ff``, default the rigid
  ``m1 + m2``) and velocity feed-forward ``b_ff`` [N s/m]
  (``control.pd_velocity_ff``, for viscous friction; the nominal model has
  none: 0). The velocity feed-forward a cascaded drive adds to its speed
  loop is built into this PD already: its D term acts on ``r − x1``;
* ``model`` (``ff``): the flat model reference of :mod:`rasidctl.method.reference`,
  ``b = x1_d``, ``F_ff = F_d`` — the force and base motion for which the
  model's tip follows ``x_d`` exactly (model inversion), open loop.

The controlled stop continues these rows along the stop's profile
(:class:`OnTimeContinuation`).

The closed-loop laws on time
----------------------------
``vsc`` and ``lqr`` compare the estimate with the reference *state* of its own
time, so their rows (:func:`plan_closed_loop`) keep the flat model reference's
state of ``t_j`` and take only the force of ``t_j + L``,
``((x1_d(t_j), x_d(t_j), ẋ1_d(t_j), ẋ_d(t_j)), F_d(t_j + L))``; the law
itself puts Eq. 13 at the base position of ``t_j + L``
(:class:`rasidctl.method.control.VSCController`, ``lead``). On the reference both
give exactly the setpoints ``ff`` sends, and the feedback acts on top.
"""

from __future__ import annotations

import numpy as np

from rasidctl.config import PlantParams, Rates
from rasidctl.errors import DesignError
from rasidctl.method.reference import FlatFilter, Reference, plan_reference
from rasidctl.method.trajectory import Trajectory

#: Kinds of on-time reference (module docstring).
KINDS = ("rigid", "model")


def on_time_lead(rates: Rates) -> float:
    """``L = (N − 1) T / N`` [s], rounded to a whole :attr:`FlatFilter.SUBSTEPS` hold step
    (exact when ``N`` divides 20, e.g. the 10 PD sub-steps of the defaults)."""
    steps = FlatFilter.SUBSTEPS
    n = rates.pd_substeps
    return round(steps * (n - 1) / n) / steps * rates.control_period


def _smoothstep_down(s: float) -> tuple[float, float]:
    """``(w, dw/ds)`` of ``w = 1 − (10 s³ − 15 s⁴ + 6 s⁵)`` on [0, 1] (1 → 0, flat at both ends)."""
    if s >= 1.0:
        return 0.0, 0.0
    return 1.0 - s * s * s * (10.0 - 15.0 * s + 6.0 * s * s), -30.0 * s * s * (1.0 - s) ** 2


class OnTimeContinuation:
    """Continues an on-time reference along another tip trajectory (the controlled stop).

    The stop (:class:`rasidctl.runtime.controlled_stop.ControlledStop`) calls
    :meth:`continued` once, then per tick ``row(x, ẋ, ẍ)`` of its tip profile
    and ``advance`` over the tick. The row of ``t + L`` is needed from the
    state of ``t``: the profile is carried over the lead by its Taylor
    polynomial ``x + ẋ τ + ẍ τ²/2 + j τ³/6``, the jerk ``j`` the backward
    difference of the accelerations of the last two rows (exact on a
    constant-jerk segment, which the stop's profile is but for its few
    switches), the model kind's filter along it.
    At the switch the stop starts from the tip reference, and the move's
    base reference and force may differ from the stop's (by the shaping of
    a shaped command, up to ~0.3 mm): that offset is blended out over
    :attr:`BLEND` with a smoothstep, so the setpoint never jumps.

    Parameters
    ----------
    rate_hz : float
    lead : float
        ``L`` [s].
    base, force : ndarray
        The move's base reference and force per tick (the rows' ``x1_d``, ``F``).
    flat : FlatFilter or None
        The model kind's filter (with its per-tick states); ``None`` for rigid.
    mass, damping : float
        The rigid kind's ``m_ff`` [kg], ``b_ff`` [N s/m].
    state_now : bool
        Rows of the closed-loop laws (:func:`plan_closed_loop`): the model
        reference's state of ``t`` with the force of ``t + L``; ``base`` is
        then the move's ``x1_d(t)``. Needs ``flat``.
    """

    SUBSTEPS = FlatFilter.SUBSTEPS
    #: The time over which the move's offset from the stop's reference is blended out [s].
    BLEND = 0.05

    def __init__(self, rate_hz: float, lead: float, base, force, flat: FlatFilter | None,
                 mass: float = 0.0, damping: float = 0.0, state_now: bool = False) -> None:
        if state_now and flat is None:
            raise ValueError("state_now needs the model reference's filter")
        self.state_now = bool(state_now)
        self.rate_hz = float(rate_hz)
        self.lead = float(lead)
        self.steps = int(round(lead * rate_hz * self.SUBSTEPS))
        self.base = np.asarray(base, dtype=float)
        self.force = np.asarray(force, dtype=float)
        self.flat = flat
        self.mass, self.damping = float(mass), float(damping)
        self.blend_ticks = max(1, int(round(self.BLEND * rate_hz)))
        self._from: tuple | None = None  # the move's (base, force) at the tick it was continued from
        self._offset = (0.0, 0.0)
        self._count = 0
        self._accel = 0.0  # the previous row's tip acceleration (the jerk estimate)

    def continued(self, tick: int) -> "OnTimeContinuation":
        """A copy that continues the reference from tick ``tick`` of the move."""
        copy = object.__new__(OnTimeContinuation)
        copy.__dict__.update(self.__dict__)
        index = min(max(int(tick), 0), len(self.base) - 1)
        copy.flat = self.flat.continued(index) if self.flat is not None else None
        copy._from = (float(self.base[index]), float(self.force[index]))
        copy._count = 0
        return copy

    def row(self, x_d: float, v_d: float, a_d: float) -> tuple[tuple, float]:
        """``(X_d, F)`` of the tick whose tip reference is ``(x_d, ẋ_d, ẍ_d)``: base
        reference and force of ``t + L``, tip reference of ``t``, the switch's offset blended out."""
        lead = self.lead
        jerk = (a_d - self._accel) * self.rate_hz if self._count else 0.0
        self._accel = a_d

        def taylor(tau):
            return x_d + tau * (v_d + tau * (a_d / 2.0 + tau * jerk / 6.0))

        xa, va, aa = taylor(lead), v_d + lead * (a_d + lead * jerk / 2.0), a_d + lead * jerk
        if self.flat is not None:
            h = 1.0 / (self.rate_hz * self.SUBSTEPS)
            (b, _, vb, _), force = self.flat.row_ahead([taylor(i * h) for i in range(self.steps + 1)], xa, va, aa)
            if self.state_now:
                (b, _, vb, _), _ = self.flat.row(x_d, v_d, a_d)
        else:
            b, vb, force = xa, va, self.mass * aa + self.damping * va
        if self._count == 0 and self._from is not None:
            self._offset = (self._from[0] - b, self._from[1] - force)
        w, dw = _smoothstep_down(self._count / self.blend_ticks)
        self._count += 1
        db, df = self._offset
        return (b + db * w, x_d, vb + db * dw * self.rate_hz / self.blend_ticks, v_d), force + df * w

    def advance(self, fine) -> None:
        """Carry the model kind's filter over one tick (``fine``: the tip profile's hold points)."""
        if self.flat is not None:
            self.flat.advance(fine)


def plan_on_time(tip: Trajectory, rate_hz: float, plant: PlantParams, lead: float, kind: str = "rigid",
                 command: Trajectory | None = None, mass: float = 0.0, damping: float = 0.0) -> Reference:
    """The on-time reference (module docstring) of the tip trajectory ``tip``.

    Parameters
    ----------
    tip : Trajectory
        ``x_d``: the tip reference the rows' tip slots hold (and the tip is scored against).
    rate_hz : float
        Tick rate [Hz].
    plant : PlantParams
        The model (the ``model`` kind's flatness).
    lead : float
        ``L`` [s] (:func:`on_time_lead`).
    kind : str
        ``rigid`` or ``model``.
    command : Trajectory, optional
        The commanded tip trajectory the base reference is planned from (the
        shaped one); default ``tip``. Same duration as ``tip``.
    mass, damping : float
        The rigid kind's ``m_ff`` [kg] and ``b_ff`` [N s/m].

    Returns
    -------
    Reference
        Mode ``rigid`` or ``model``, :attr:`~rasidctl.method.reference.Reference.lead` ``= L``.

    Raises
    ------
    DesignError
        For the model kind, as :func:`rasidctl.method.reference.plan_reference`.
    """
    if kind not in KINDS:
        raise ValueError(f"unknown on-time reference {kind!r}; expected one of {', '.join(KINDS)}")
    command = tip if command is None else command
    t, x_d, v_d, a_d = tip.sampled(rate_hz)
    xc, vc, ac, _ = command.sample(t + lead)
    if kind == "rigid":
        base, base_v, force = xc, vc, mass * ac + damping * vc
        continuation = OnTimeContinuation(rate_hz, lead, base, force, None, mass, damping)
    else:
        model, base, base_v, force = _model_ahead(command, t, xc, vc, ac, rate_hz, plant, lead)
        continuation = OnTimeContinuation(rate_hz, lead, base, force, model.flat)
    if not (np.all(np.isfinite(base)) and np.all(np.isfinite(force))):
        raise DesignError("the on-time reference overflows for this plant and trajectory")
    state = np.column_stack([base, x_d, base_v, v_d])
    return Reference(t, state, np.asarray(force, dtype=float), kind, tip_accel=a_d, flat=continuation,
                     lead=float(lead))


def _model_ahead(command: Trajectory, t, xc, vc, ac, rate_hz: float, plant: PlantParams, lead: float):
    """The flat model reference of ``command`` and its base, base velocity and force of
    ``t + L`` per tick (``xc, vc, ac``: the command sampled at ``t + L``)."""
    model = plan_reference(command, rate_hz, plant, "model")
    flat = model.flat
    substeps = flat.SUBSTEPS
    steps = int(round(lead * rate_hz * substeps))
    fine = command.sample(np.arange(t.size * substeps + steps + 1) / (rate_hz * substeps))[0].tolist()
    base, base_v, force = np.empty(t.size), np.empty(t.size), np.empty(t.size)
    end = (flat.y0, flat.y1)
    xs, vs, acs = xc.tolist(), vc.tolist(), ac.tolist()
    for k, (y0, y1) in enumerate(flat.states):
        flat.y0, flat.y1 = y0, y1
        (base[k], _, base_v[k], _), force[k] = flat.row_ahead(
            fine[k * substeps: k * substeps + steps + 1], xs[k], vs[k], acs[k])
    flat.y0, flat.y1 = end
    return model, base, base_v, force


def plan_closed_loop(tip: Trajectory, rate_hz: float, plant: PlantParams, lead: float) -> Reference:
    """The on-time rows of ``vsc`` and ``lqr`` (module docstring): the flat model
    reference's state of ``t_j`` and its force of ``t_j + L``.

    Parameters
    ----------
    tip : Trajectory
        ``x_d``.
    rate_hz : float
        Tick rate [Hz].
    plant : PlantParams
        The model.
    lead : float
        ``L`` [s] (:func:`on_time_lead`); 0 gives the model reference itself.

    Returns
    -------
    Reference
        Mode ``model``; :attr:`~rasidctl.method.reference.Reference.lead` 0 (its base
        reference is of ``t_j``), its continuation an :class:`OnTimeContinuation`
        with ``state_now``.

    Raises
    ------
    DesignError
        As :func:`rasidctl.method.reference.plan_reference`.
    """
    t = tip.sampled(rate_hz)[0]
    xc, vc, ac, _ = tip.sample(t + lead)
    model, _, _, force = _model_ahead(tip, t, xc, vc, ac, rate_hz, plant, lead)
    if not np.all(np.isfinite(force)):
        raise DesignError("the on-time reference overflows for this plant and trajectory")
    continuation = OnTimeContinuation(rate_hz, lead, model.state[:, 0], force, model.flat, state_now=True)
    return Reference(model.t, model.state, np.asarray(force, dtype=float), "model", tip_accel=model.tip_accel,
                     flat=continuation)
