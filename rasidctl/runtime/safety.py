"""The daemon's safety: the monitors, the outlier window and the controlled stop.

**Monitors** (:class:`SafetyMonitors`, a mixin of
:class:`rasidctl.runtime.loop.ControlLoop`, so the 1 kHz path stays plain
attribute access): after each tick's setpoint is written, the estimate is
checked against the following error, travel and speed limits, the force
against the saturation time, the camera's silence and the estimator's
health (its outlier rate over :data:`OUTLIER_WINDOW` ticks); every trip names
its cause and its exit code. The link-loss check runs from a 5 ms timer in
wall time.

**The controlled stop** (:class:`ControlledStop`).
The host's controlled stop: a jerk-limited tip profile to rest, tracked by the law.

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
import time

import numpy as np

from rasidctl.config import Config
from rasidctl.errors import ExitCode
from rasidctl.method.reference import FlatFilter, Reference
from rasidctl.runtime.errors import RuntimeStop
from rasidctl.runtime.phases import RUN, Phase
from rasidctl.runtime.records import EndedFromOutside
from rasidctl.method.stopping import plan_stop

#: Window of ticks over which the estimator's outlier rate is judged.
OUTLIER_WINDOW = 100
#: After a freeze of this process, how long since the last SENSOR frame the
#: link-loss check pretends it has been [s].
TIMER_GRACE = 0.005
_RUN = RUN


class SafetyMonitors:
    """Trips on following error, travel, speed, saturation, camera and estimator (mixin of ControlLoop)."""

    def _monitor(self, k: int, u: float) -> None:
        """Trip on following error, travel, speed, saturation, estimator health."""
        x = self.estimator.state
        # compare the estimate at tick k with the reference of tick k
        (x1d, x2d, _, _), _ = self._reference_at(k)
        tip_error = x[1] - (x2d + self.x0)
        base_error = x[0] - (x1d + self.x0)
        if not (-self._tip_error_limit <= tip_error <= self._tip_error_limit
                and -self._base_error_limit <= base_error <= self._base_error_limit
                and self.travel[0] <= x[0] <= self.travel[1]
                and -self._speed_limit <= x[2] <= self._speed_limit):
            self._trip_on_state(x, tip_error, base_error)
            if self.trip is not None:
                return
        # the camera's silence in device time (the device is the clock)
        if self.phase is _RUN and k - self.last_camera_tick > self._camera_stale_ticks \
                and not self.camera_stale_warned:
            self.camera_stale_warned = True
            camera_silent = (k - self.last_camera_tick) / self.rate
            if self.config.runtime.camera_stale_policy == "trip":
                self.trip_now(RuntimeStop("camera stale", ExitCode.CAMERA_STALE,
                                          f"no camera frame for {camera_silent:.3f} s"))
                return
            self.warnings.append(f"no camera frame for {camera_silent:.3f} s; continuing on encoder and accelerometer")
        if u >= self._force_limit or -u >= self._force_limit:
            self._saturated_run += 1
            if self._saturated_run > self._saturation_ticks:
                self.trip_now(RuntimeStop("force saturation", ExitCode.SATURATION,
                                          f"force at the {self._force_limit:g} N limit for "
                                          f"{self._saturated_run / self.rate:.3f} s"))
                return
        else:
            self._saturated_run = 0
        estimator = self.estimator
        stats = estimator.stats
        outliers = stats["encoder_outliers"] + stats["accel_outliers"]
        flag = 1 if outliers != self._last_outliers else 0
        self._last_outliers = outliers
        i = self._outlier_index
        self._outlier_sum += flag - self._outlier_flags[i]
        self._outlier_flags[i] = flag
        self._outlier_index = i + 1 if i + 1 < OUTLIER_WINDOW else 0
        # an estimate that cannot be trusted cannot steer a stop either: the
        # drive stops itself (DISABLE)
        if not estimator.healthy:
            self.trip_now(RuntimeStop("estimator", ExitCode.ESTIMATOR, "the estimate or its covariance is not finite"),
                          can_command=False)
        elif self._outlier_sum > self._outlier_limit:
            self.trip_now(RuntimeStop("estimator", ExitCode.ESTIMATOR,
                                      f"encoder/accelerometer outliers on {self._outlier_sum} of the last "
                                      f"{OUTLIER_WINDOW} ticks (model and sensors disagree)"), can_command=False)

    def _trip_on_state(self, x, tip_error: float, base_error: float) -> None:
        """The state left its bounds (following error, travel, speed): trip,
        naming the first bound broken.  (NaN breaks none: the estimator's
        health check names it.)"""
        rt = self.config.runtime
        if abs(tip_error) > rt.tip_error_limit:
            self.trip_now(RuntimeStop("following error", ExitCode.FOLLOWING_ERROR,
                                      f"tip error {1e3 * tip_error:+.3f} mm beyond ±{1e3 * rt.tip_error_limit:g} mm"))
        elif abs(base_error) > rt.base_error_limit:
            self.trip_now(RuntimeStop("following error", ExitCode.FOLLOWING_ERROR,
                                      f"base error {1e3 * base_error:+.3f} mm beyond ±{1e3 * rt.base_error_limit:g} mm"))
        elif not self.travel[0] <= x[0] <= self.travel[1]:
            self.trip_now(RuntimeStop("travel limit", ExitCode.TRAVEL_LIMIT,
                                      f"base at {1e3 * (x[0] - self.x0):+.2f} mm from the start, outside "
                                      f"[{1e3 * rt.travel[0]:g}, {1e3 * rt.travel[1]:g}] mm"))
        elif abs(x[2]) > rt.speed_limit:
            self.trip_now(RuntimeStop("speed limit", ExitCode.SPEED_LIMIT,
                                      f"base speed {x[2]:+.3f} m/s beyond ±{rt.speed_limit:g} m/s"))

    def check_timers(self) -> None:
        """Called every few ms from the event loop: link loss (in wall time)."""
        if not self.started or self.phase == Phase.DONE:
            return
        now = time.monotonic()
        rt = self.config.runtime
        late = now - self._last_check
        self._last_check = now
        if late > 0.5 * rt.link_timeout:
            # this process (or the whole VM) was frozen: the silence is ours,
            # not the link's; frames queued meanwhile arrive in a burst
            self.host_freezes += 1
            self.last_sensor_time = max(self.last_sensor_time, now - TIMER_GRACE)
            return
        silent = now - self.last_sensor_time
        if silent > rt.link_timeout:
            self.end_from_outside(RuntimeStop("link lost", ExitCode.LINK_LOST,
                                              f"no SENSOR frame for {1e3 * silent:.0f} ms "
                                              f"(limit {1e3 * rt.link_timeout:g} ms)"))
            return

    def link_lost(self, reason: str) -> None:
        self.end_from_outside(RuntimeStop("link lost", ExitCode.LINK_LOST, reason))

    def end_from_outside(self, stop: RuntimeStop) -> None:
        """A trip that comes from no frame (a silent or vanished link): it ends the
        loop at once, and the frame log records it (a replay ends there too)."""
        if self.log_frames is not None and self.started and self.phase is not Phase.DONE:
            self.log_frames(EndedFromOutside(stop.cause, stop.code, stop.detail))
        self.trip_now(stop, can_command=False)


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
