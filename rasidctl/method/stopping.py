"""The host's controlled stop: time-optimal, jerk-limited, from any state.

One axis, state ``(x0, v0, a0)`` [m, m/s, m/s²].  The stop brings velocity
and acceleration to exactly zero in minimum time under

.. math::  |a(t)| \\le a_{max}, \\qquad |j(t)| \\le j_{max},

with the position free (it ends wherever it ends: ruckig's *velocity control
interface* with target velocity and acceleration 0).  Pontryagin's principle
makes the optimal jerk bang-zero-bang; the profile has at most four
constant-jerk phases, each closed-form:

0. **brake** (only if ``|a0| > amax``): jerk ``-σ j_max``, ``σ = sign(a0)``,
   for ``t_b = (|a0| - a_max) / j_max``, leaving ``a = σ a_max``.  This is what
   ruckig does (``BrakeProfile::get_velocity_brake_trajectory``, which adds
   2.2e-14 s); the rest is then planned from the state after the brake,
   ``(v_b, a_b)``.
1. **ramp** with jerk ``s j_max`` to the peak acceleration ``s p``,
2. **plateau** at ``a = s a_max`` (only if the peak would exceed ``a_max``),
3. **ramp** with jerk ``-s j_max`` back to ``a = 0``.

The direction ``s`` opposes the velocity left if the acceleration were ramped
straight to zero, ``v_z = v_b + a_b |a_b| / (2 j_max)``: ``s = -1`` if
``v_z > 0``, ``+1`` if ``v_z < 0`` and ``-sign(a_b)`` if ``v_z = 0`` (a single
ramp to zero; this keeps the planner exactly odd under ``(x, v, a) → -(x, v, a)``).  Requiring the velocity change of phases 1 and 3,
``s (2 p² - a_b²) / (2 j_max)``, to equal ``-v_b`` gives

.. math::  h = \\frac{a_b^2 - 2 s j_{max} v_b}{2}, \\qquad p = \\sqrt{h},

    t_1 = \\frac{p - s a_b}{j_{max}}, \\quad t_2 = 0, \\quad
    t_3 = \\frac{p}{j_{max}}                                  \\qquad (h \\le a_{max}^2),

    t_1 = \\frac{a_{max} - s a_b}{j_{max}}, \\quad
    t_2 = \\frac{h - a_{max}^2}{j_{max} a_{max}}, \\quad
    t_3 = \\frac{a_{max}}{j_{max}}                            \\qquad (h > a_{max}^2).

These are ruckig's ``VelocityThirdOrderStep1`` profiles (``time_none``,
``time_acc0``) with ``af = 0``; tests compare against ruckig itself.  With
``v0 = 0, a0 ≠ 0`` the velocity necessarily overshoots (peak
``a0² / (2 j_max)``) before it returns to zero.  The rest state gives an
empty profile of duration 0.

Positions, velocities and accelerations are chained through the exact cubic
of each phase,

.. math::  x(τ) = x_i + v_i τ + a_i τ²/2 + j_i τ³/6, \\quad
           v(τ) = v_i + a_i τ + j_i τ²/2, \\quad a(τ) = a_i + j_i τ,

by one function used both by :func:`plan_stop` (plain floats, for the 1 kHz
loop at trip time) and by :func:`stop_distance` (numpy arrays, for checking
every tick of a trajectory at once), in the same order of operations, so the
two give the same distance to the last bit.  SI units throughout.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from dataclasses import dataclass
from functools import cached_property
from numbers import Real

import numpy as np

from rasidctl.errors import RasidctlError

#: The most ticks :meth:`StopProfile.ticks` samples in one call (bounded work).
MAX_TICKS = 1_000_000


class StopPlanError(RasidctlError, ValueError):
    """A stop cannot be planned: a limit, a state or a sample time is invalid."""


def _quote(value) -> str:
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def _number(name: str, value, positive: bool) -> float:
    """``value`` as a finite float (``> 0`` if ``positive``), else :class:`StopPlanError`."""
    if isinstance(value, bool) or not isinstance(value, Real):
        raise StopPlanError(f"{name} must be a real number, got {_quote(value)}")
    number = float(value)
    if not math.isfinite(number) or (positive and not number > 0.0):
        expected = "a finite number > 0" if positive else "a finite number"
        raise StopPlanError(f"{name} must be {expected}, got {_quote(value)}")
    return number


def _advance(d, v, a, j, dt):
    """Displacement and velocity after ``dt`` [s] of constant jerk ``j`` [m/s³].

    ``d + v dt + a dt²/2 + j dt³/6`` and ``v + a dt + j dt²/2``; plain floats
    or numpy arrays alike (the shared arithmetic of both planners).
    """
    dt2 = dt * dt
    return d + (v * dt + a * dt2 / 2.0 + j * (dt2 * dt) / 6.0), v + (a * dt + j * dt2 / 2.0)


def _phases(v0: float, a0: float, amax: float, jmax: float):
    """The four phases from ``(v0, a0)``: ``[(dt, jerk, d, v, a) at each start]`` and the end.

    Returns the list of the phase starts (brake, ramp, plateau, ramp) and
    ``(duration, distance)``; zero-length phases are included.
    """
    if a0 > amax:
        tb, jb, ab = (a0 - amax) / jmax, -jmax, amax
    elif a0 < -amax:
        tb, jb, ab = (-amax - a0) / jmax, jmax, -amax
    else:
        tb, jb, ab = 0.0, 0.0, a0
    db, vb = _advance(0.0, v0, a0, jb, tb)
    vz = vb + ab * abs(ab) / (2.0 * jmax)
    s = -1.0 if vz > 0.0 or (vz == 0.0 and ab >= 0.0) else 1.0
    h = (ab * ab - 2.0 * s * jmax * vb) / 2.0
    if h > amax * amax:
        t1, t2, t3, peak = (amax - s * ab) / jmax, (h - amax * amax) / jmax / amax, amax / jmax, s * amax
    else:
        p = math.sqrt(h) if h > 0.0 else 0.0
        t1 = (p - s * ab) / jmax
        t1, t2, t3, peak = (t1 if t1 > 0.0 else 0.0), 0.0, p / jmax, s * p
    d1, v1 = _advance(db, vb, ab, s * jmax, t1)
    d2, v2 = _advance(d1, v1, peak, 0.0, t2)
    d3, _ = _advance(d2, v2, peak, -s * jmax, t3)
    starts = [(tb, jb, 0.0, v0, a0), (t1, s * jmax, db, vb, ab),
              (t2, 0.0, d1, v1, peak), (t3, -s * jmax, d2, v2, peak)]
    return starts, (((tb + t1) + t2) + t3, d3)


@dataclass(frozen=True)
class StopProfile:
    """A planned stop: piecewise-constant jerk, then rest.

    Segment ``i`` (``0 ≤ i < n``, ``n ≤ 4``, zero-length phases left out)
    starts at ``times[i]`` [s] in the state ``positions[i]`` [m],
    ``velocities[i]`` [m/s], ``accelerations[i]`` [m/s²] and has the constant
    jerk ``jerks[i]`` [m/s³].  The last entry of ``times`` is the duration and
    the last state is the end, exactly ``(end, 0, 0)``.  ``brake_duration``
    [s] is how long the acceleration is brought back within ``amax`` first
    (0 if ``|a0| ≤ amax``); from then on ``|a| ≤ amax``.
    """

    times: tuple[float, ...]
    jerks: tuple[float, ...]
    positions: tuple[float, ...]
    velocities: tuple[float, ...]
    accelerations: tuple[float, ...]
    distance: float
    brake_duration: float
    amax: float
    jmax: float

    @property
    def duration(self) -> float:
        """Time from the start to rest [s]."""
        return self.times[-1]

    @property
    def start(self) -> float:
        """Start position ``x0`` [m]."""
        return self.positions[0]

    @property
    def end(self) -> float:
        """End position ``x0 + distance`` [m]."""
        return self.positions[-1]

    @cached_property
    def _arrays(self):
        return (np.array(self.times), np.array(self.jerks + (0.0,)), np.array(self.positions),
                np.array(self.velocities), np.array(self.accelerations))

    def sample(self, t):
        """The state at time ``t`` [s] after the start; at rest from the end on.

        Parameters
        ----------
        t : float or array_like
            Times ≥ 0 [s].

        Returns
        -------
        x, v, a, j
            Position [m], velocity [m/s], acceleration [m/s²] and jerk [m/s³]:
            plain floats for a scalar ``t``, arrays of ``t``'s shape otherwise.
            Inside segment ``i``, with ``τ = t - times[i]``,
            ``x = x_i + v_i τ + a_i τ²/2 + j_i τ³/6`` and its derivatives.
        """
        if isinstance(t, Real) and not isinstance(t, bool):
            t = float(t)
            if not t >= 0.0 or t == math.inf:
                raise StopPlanError(f"sample time must be a finite number >= 0 s, got {_quote(t)}")
            if t >= self.times[-1]:
                return self.positions[-1], 0.0, 0.0, 0.0
            i = bisect_right(self.times, t) - 1
            tau, j = t - self.times[i], self.jerks[i]
            x, v, a = self.positions[i], self.velocities[i], self.accelerations[i]
            tau2 = tau * tau
            return (x + (v * tau + a * tau2 / 2.0 + j * (tau2 * tau) / 6.0),
                    v + (a * tau + j * tau2 / 2.0), a + j * tau, j)
        return self._sample_array(t)

    def _sample_array(self, t):
        try:
            t = np.asarray(t, dtype=float)
        except (TypeError, ValueError):
            raise StopPlanError(f"sample times must be numbers, got {_quote(t)}") from None
        if t.size and not (np.all(np.isfinite(t)) and t.min() >= 0.0):
            raise StopPlanError("sample times must be finite numbers >= 0 s")
        return self._evaluate(t)

    def _evaluate(self, t: np.ndarray):
        """The exact cubics at checked times ``t`` (finite, ≥ 0)."""
        times, jerks, xs, vs, accs = self._arrays
        i = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 1)
        rest = t >= times[-1]
        tau = np.where(rest, 0.0, t - times[i])
        j = np.where(rest, 0.0, jerks[i])
        x, v = _advance(xs[i], vs[i], accs[i], j, tau)
        return x, v, accs[i] + j * tau, j

    def ticks(self, rate_hz: float, count: int, offset: float = 0.0) -> list[tuple[float, float, float, float]]:
        """The state at ``count`` ticks ``t_k = offset + k / rate_hz``, ``k = 0 … count-1``.

        Returns
        -------
        list of (x, v, a, j)
            Plain floats [m, m/s, m/s², m/s³], one tuple per tick (what the
            1 kHz loop consumes).
        """
        rate_hz = _number("rate_hz", rate_hz, positive=True)
        offset = _number("offset", offset, positive=False)
        if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or not 0 <= count <= MAX_TICKS:
            raise StopPlanError(f"count must be a whole number in [0, {MAX_TICKS}], got {_quote(count)}")
        if offset < 0.0:
            raise StopPlanError(f"offset must be >= 0 s, got {_quote(offset)}")
        x, v, a, j = self._evaluate(offset + np.arange(count) / rate_hz)
        return list(zip(x.tolist(), v.tolist(), a.tolist(), j.tolist()))

    def extent(self) -> tuple[float, float]:
        """The lowest and highest position reached during the stop [m].

        Not always the start and the end: when the velocity changes sign
        (e.g. ``v0 > 0`` while braking hard, ``a0 < 0``) the position turns
        back at the crossing; see :func:`stop_extent`.
        """
        low, high = stop_extent(self.velocities[0], self.accelerations[0], self.amax, self.jmax)
        return self.start + float(low), self.start + float(high)


def plan_stop(x0: float, v0: float, a0: float, amax: float, jmax: float) -> StopProfile:
    """Plan the time-optimal jerk-limited stop from ``(x0, v0, a0)``.

    Parameters
    ----------
    x0, v0, a0 : float
        Start position [m], velocity [m/s] and acceleration [m/s²]; finite.
        ``|a0|`` may exceed ``amax``: it is brought back at full jerk first.
    amax, jmax : float
        Acceleration [m/s²] and jerk [m/s³] limits; finite, > 0.

    Returns
    -------
    StopProfile
        Its ``distance = x_end - x0`` [m] equals :func:`stop_distance` of
        ``(v0, a0)`` to the last bit.

    Raises
    ------
    StopPlanError
        An argument is not a finite number (limits: not > 0), or the stop
        overflows (a duration or distance beyond the float range).
    """
    x0 = _number("x0", x0, positive=False)
    v0 = _number("v0", v0, positive=False)
    a0 = _number("a0", a0, positive=False)
    amax = _number("amax", amax, positive=True)
    jmax = _number("jmax", jmax, positive=True)
    starts, (duration, distance) = _phases(v0, a0, amax, jmax)
    end = x0 + distance
    if not (math.isfinite(duration) and math.isfinite(end)):
        raise StopPlanError(f"stop from v0={v0:.6g} m/s, a0={a0:.6g} m/s^2 is beyond the float range "
                            f"with amax={amax:.6g}, jmax={jmax:.6g}")
    times, jerks, xs, vs, accs, now = [], [], [], [], [], 0.0
    for dt, j, d, v, a in starts:
        if dt > 0.0:
            times.append(now)
            jerks.append(j)
            xs.append(x0 + d)
            vs.append(v)
            accs.append(a)
            now += dt
    times.append(duration)
    xs.append(end)
    vs.append(0.0)
    accs.append(0.0)
    return StopProfile(tuple(times), tuple(jerks), tuple(xs), tuple(vs), tuple(accs),
                       distance, starts[0][0], amax, jmax)


def _states(v, a, amax, jmax):
    amax = _number("amax", amax, positive=True)
    jmax = _number("jmax", jmax, positive=True)
    try:
        v = np.asarray(v, dtype=float)
        a = np.asarray(a, dtype=float)
    except (TypeError, ValueError):
        raise StopPlanError("velocities and accelerations must be numeric arrays") from None
    if v.shape != a.shape:
        raise StopPlanError(f"velocity and acceleration arrays differ in shape: {v.shape} vs {a.shape}")
    if not (np.all(np.isfinite(v)) and np.all(np.isfinite(a))):
        raise StopPlanError("velocities and accelerations must be finite")
    return v, a, amax, jmax


def _phases_array(v0, a0, amax: float, jmax: float):
    """:func:`_phases` elementwise over arrays: the same formulas, the same operation order."""
    over, under = a0 > amax, a0 < -amax
    tb = np.where(over, (a0 - amax) / jmax, np.where(under, (-amax - a0) / jmax, 0.0))
    jb = np.where(over, -jmax, np.where(under, jmax, 0.0))
    ab = np.where(over, amax, np.where(under, -amax, a0))
    db, vb = _advance(0.0, v0, a0, jb, tb)
    vz = vb + ab * np.abs(ab) / (2.0 * jmax)
    s = np.where((vz > 0.0) | ((vz == 0.0) & (ab >= 0.0)), -1.0, 1.0)
    h = (ab * ab - 2.0 * s * jmax * vb) / 2.0
    plateau = h > amax * amax
    p = np.sqrt(np.maximum(h, 0.0))
    t1 = np.where(plateau, (amax - s * ab) / jmax, np.maximum((p - s * ab) / jmax, 0.0))
    t2 = np.where(plateau, (h - amax * amax) / jmax / amax, 0.0)
    t3 = np.where(plateau, amax / jmax, p / jmax)
    peak = np.where(plateau, s * amax, s * p)
    d1, v1 = _advance(db, vb, ab, s * jmax, t1)
    d2, v2 = _advance(d1, v1, peak, 0.0, t2)
    d3, _ = _advance(d2, v2, peak, -s * jmax, t3)
    starts = [(tb, jb, 0.0, v0, a0), (t1, s * jmax, db, vb, ab), (t2, 0.0, d1, v1, peak)]
    return starts, s, ((tb + t1) + t2) + t3, d3


def stop_distance(v, a, amax: float, jmax: float, *, with_duration: bool = False):
    """Signed distance [m] (and duration [s]) of the stop from each state ``(v, a)``.

    Vectorised :func:`plan_stop`: the same closed form (module docstring),
    elementwise, so the result equals ``plan_stop(0, v, a, amax, jmax).distance``
    bit for bit.  Work is linear in the array size, no Python loop.

    Parameters
    ----------
    v, a : array_like
        Velocities [m/s] and accelerations [m/s²], same shape, finite.
    amax, jmax : float
        Acceleration [m/s²] and jerk [m/s³] limits, finite, > 0.
    with_duration : bool
        Also return the durations.

    Returns
    -------
    distance : ndarray
        ``x_end - x0`` [m], of the shape of ``v``.
    duration : ndarray
        Only with ``with_duration``: time to rest [s].

    Raises
    ------
    StopPlanError
        Bad limits, shapes differ, a state is not finite, or a stop overflows.
    """
    v, a, amax, jmax = _states(v, a, amax, jmax)
    with np.errstate(over="ignore", invalid="ignore"):
        _, _, duration, distance = _phases_array(v, a, amax, jmax)
    if not (np.all(np.isfinite(distance)) and np.all(np.isfinite(duration))):
        raise StopPlanError("a stop is beyond the float range for these states and limits")
    return (distance, duration) if with_duration else distance


def stop_extent(v, a, amax: float, jmax: float):
    """The lowest and highest displacement [m] reached during each stop.

    The velocity changes sign at most once during a stop: only while the
    acceleration still has the sign ``-s`` (brake, start of the first ramp),
    from the sign ``s`` to ``-s``; after that it returns monotonically to 0.
    So the range of ``x - x0`` is spanned by 0, the end and, if there is a
    crossing in a segment starting at ``(v_i, a_i)`` (jerk ``s j_max``), the
    position at

    .. math::  τ_c = \\frac{2 s v_i}{\\sqrt{a_i^2 - 2 s j_{max} v_i} + |a_i|},

    the root of ``v_i + a_i τ + s j_max τ²/2 = 0`` written without
    cancellation.

    Parameters
    ----------
    v, a : array_like
        Velocities [m/s] and accelerations [m/s²], same shape, finite.
    amax, jmax : float
        Acceleration [m/s²] and jerk [m/s³] limits, finite, > 0.

    Returns
    -------
    low, high : ndarray
        ``min`` and ``max`` of ``x(t) - x0`` over the stop [m]; ``low ≤ 0 ≤ high``.
    """
    v, a, amax, jmax = _states(v, a, amax, jmax)
    with np.errstate(over="ignore", invalid="ignore"):
        starts, s, duration, distance = _phases_array(v, a, amax, jmax)
    if not (np.all(np.isfinite(distance)) and np.all(np.isfinite(duration))):
        raise StopPlanError("a stop is beyond the float range for these states and limits")
    low, high = np.minimum(distance, 0.0), np.maximum(distance, 0.0)
    for (dt, j, d, vi, ai), (_, _, _, v_next, _) in zip(starts[:2], starts[1:]):
        crossing = (s * vi > 0.0) & (s * v_next <= 0.0) & (dt > 0.0) & (j * s > 0.0)
        root = np.sqrt(np.maximum(ai * ai - 2.0 * s * jmax * vi, 0.0)) + np.abs(ai)
        tau = np.clip(np.divide(2.0 * s * vi, root, out=np.zeros_like(root), where=root > 0.0), 0.0, dt)
        dc, _ = _advance(d, vi, ai, j, tau)
        low = np.where(crossing, np.minimum(low, dc), low)
        high = np.where(crossing, np.maximum(high, dc), high)
    return low, high
