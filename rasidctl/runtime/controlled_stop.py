"""The controlled stop: a jerk-limited tip profile to rest, tracked by the law.

A trip or a signal while the beam swings must not end in a jolt. The stop
is planned once, at the first tick of the stopping phase, for the tick its
first setpoint acts on (``k + D``), from the state of the tip reference the
law was tracking there: position ``x_d``, velocity ``ẋ_d`` and acceleration
``ẍ_d``. The profile is the time-optimal jerk-limited stop of
:func:`rasidctl.method.stopping.plan_stop` under ``|a| ≤ runtime.stop_deceleration``
and ``|j| ≤ runtime.stop_jerk``; it becomes the tip trajectory from then on,
and the law's reference is built from it exactly as the move's was:

* the paper's reference, ``X_d = [x_s, x_s, ẋ_s, ẋ_s]``;
* the model reference (flatness, :class:`rasidctl.method.reference.FlatFilter`),
  continued from the filter's state at that very tick, so base reference,
  tip reference and feed-forward force all continue without a step.

So nothing the law sees jumps (whatever the estimate's noise), the law's tip
feedback keeps damping the beam, and the stop is exactly the one the
pre-ENABLE check bounded (:mod:`rasidctl.method.motion_check`, the same planner
from the same reference states); the base's tracking error at the switch is
within the ``runtime.base_error_limit`` margin that check allowed for. After
the profile the law holds the end for :data:`HOLD` so the beam settles, then
the daemon disables the drive.

The stop is abandoned — a trip (22), nothing more is commanded, the daemon
sends DISABLE and the drive runs its own stop — if the estimated base leaves
the stop's base reference by more than ``runtime.base_error_limit`` (the
margin the pre-ENABLE check reserved); the travel monitor keeps running
during the stop too. Trips whose
cause makes the estimate or the link untrustworthy never use this stop
(estimator, sensor failure, tick gap, drive fault, link loss:
:class:`rasidctl.runtime.loop.ControlLoop`).

Coordinates are the reference's: relative to the start position.
"""

from __future__ import annotations

import math

import numpy as np

from rasidctl.config import Config
from rasidctl.errors import ExitCode
from rasidctl.method.reference import FlatFilter, Reference
from rasidctl.method.stopping import plan_stop
from rasidctl.runtime.errors import RuntimeStop, Trip


#: After the profile the law holds the end position this long [s]: the beam's residual swing
#: decays (0.1 s left the base moving up to 11 µm in the last 10 ms; docs/reliability.md §8).
HOLD = 0.3


class ControlledStop:
    """One planned stop: the law's per-tick reference until rest.

    Parameters
    ----------
    config : Config
    reference : Reference
        The law's reference of the move.
    index : int
        The reference index (tick since the move's start, clamped to it) of
        the tick whose interval the first stop setpoint acts on.
    tick : int
        That tick (the loop's count).
    """

    def __init__(self, config: Config, reference: Reference, index: int, tick: int) -> None:
        rt = config.runtime
        self.rate = config.rates.control_hz
        index = min(max(index, 0), len(reference) - 1)
        x, v = float(reference.state[index][1]), float(reference.state[index][3])
        a = float(reference.tip_accel[index]) if reference.tip_accel is not None and 0 < index < len(reference) - 1 else 0.0
        self.tick = tick
        self.profile = plan_stop(x, v, a, rt.stop_deceleration, rt.stop_jerk)
        self.profile_ticks = int(math.ceil(self.profile.duration * self.rate)) + 1
        self.end_tick = tick + self.profile_ticks + int(round(HOLD * self.rate))
        self.flat: FlatFilter | None = reference.flat.continued(index) if reference.flat is not None else None
        self.rows: list = []  # built one tick at a time (a tick's work, not the whole stop's)
        self.abandon_error = rt.base_error_limit
        self.start_state = (x, v, a)

    def reference(self, tick: int) -> tuple[tuple, float]:
        """``(X_d, F_ff)`` for ``tick`` (relative to the start): the stop, then rest at its end."""
        i = max(tick - self.tick, 0)
        rows = self.rows
        while len(rows) <= i:
            rows.append(self._row(len(rows)))
        return rows[i]

    def _row(self, i: int) -> tuple[tuple, float]:
        t = i / self.rate
        x, v, a, _ = self.profile.sample(t)
        flat = self.flat
        if flat is None:
            return (x, x, v, v), 0.0
        row = flat.row(x, v, a)
        steps = flat.SUBSTEPS
        flat.advance(self.profile.sample(t + np.arange(steps + 1) / (self.rate * steps))[0].tolist())
        return row

    def off_track(self, x1: float, tick: int) -> float | None:
        """How far the base ``x1`` (relative) is off the stop's base reference at ``tick``
        if beyond the abandon limit [m], else ``None`` (``None`` before the stop acts)."""
        if tick < self.tick:
            return None
        (x1_s, _, _, _), _ = self.reference(tick)
        error = x1 - x1_s
        return error if not -self.abandon_error <= error <= self.abandon_error else None

    def describe(self) -> dict:
        """For the run summary: the state it started from, how far and how long it was planned."""
        x, v, a = self.start_state
        return {
            "from_velocity_m_s": round(v, 4), "from_acceleration_m_s2": round(a, 3),
            "planned_distance_mm": round(1e3 * self.profile.distance, 3),
            "planned_duration_s": round(self.profile.duration, 4),
        }


class StopSteering:
    """The part of the loop that plans the controlled stop at its first tick and steers it to rest.

    Parameters
    ----------
    config : Config
    reference : Reference
        The law's reference of the move (the stop continues it).
    pipeline : rasidctl.tick.pipeline.TickPipeline
        The law that tracks the stop (:meth:`~rasidctl.tick.pipeline.TickPipeline.command`)
        and the estimate checked against it.
    delay : int
        The loop's lead ``D`` [ticks].
    """

    __slots__ = ("stop", "abandoned", "trip", "_config", "_reference", "_command", "_estimator", "_delay")

    def __init__(self, config: Config, reference: Reference, pipeline, delay: int) -> None:
        self._config, self._reference, self._delay = config, reference, delay
        self._command, self._estimator = pipeline.command, pipeline.estimator
        self.stop: ControlledStop | None = None  # the controlled stop, once planned
        self.abandoned: str | None = None  # why it was abandoned, if it was
        self.trip: Trip | None = None

    def begin(self) -> None:
        """A stop begins: it is planned at the next tick, from the state its setpoint acts on."""
        self.stop = None

    def command(self, tick: int, state: tuple, x0: float, run_start: int, travel: tuple) -> tuple | None:
        """The law on the stop profile: ``(u, r, X_d)`` for ``tick`` (absolute ``X_d``), or ``None``
        when nothing more is to be sent: the stop is at rest and settled, or it was abandoned
        (:attr:`trip` says why; the daemon disables the drive either way)."""
        stop = self.stop
        if stop is None:
            stop = self.stop = ControlledStop(self._config, self._reference, tick - run_start, tick)
        if tick >= stop.end_tick:
            return None
        x1 = self._estimator.state[0]
        off = stop.off_track(x1 - x0, tick - self._delay)
        if off is not None or not travel[0] <= x1 <= travel[1]:
            if off is not None:
                self.abandoned = (f"the base left the controlled stop by {1e3 * off:+.2f} mm (limit "
                                  f"±{1e3 * stop.abandon_error:g} mm); nothing more was commanded, the "
                                  "drive stopped itself (DISABLE)")
                stop_cause = RuntimeStop("following error", ExitCode.FOLLOWING_ERROR, self.abandoned)
            else:
                self.abandoned = f"the base left the travel during the controlled stop ({1e3 * (x1 - x0):+.2f} mm)"
                stop_cause = RuntimeStop("travel limit", ExitCode.TRAVEL_LIMIT, self.abandoned)
            self.trip = Trip(stop_cause, False)  # recorded even after a signal: exit 0 would hide it
            return None
        (x1d, x2d, v1d, v2d), f_ff = stop.reference(tick)
        ref = (x1d + x0, x2d + x0, v1d, v2d)
        u, r = self._command(state, ref, f_ff)
        return u, r, ref

    def take_trip(self) -> Trip | None:
        """Why the stop was abandoned (once), or ``None`` (it came to rest)."""
        trip, self.trip = self.trip, None
        return trip

    def describe(self) -> dict | None:
        """For the run summary (``stop``), or ``None`` if no stop was planned."""
        if self.stop is None:
            return None
        return {**self.stop.describe(), "abandoned": self.abandoned}
