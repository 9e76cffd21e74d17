"""The daemon's safety monitors: each tick's estimate and command checked against the limits.

:class:`Monitors` is one part of :class:`rasidctl.runtime.loop.ControlLoop`
with its own state: after each tick's setpoint is written, :meth:`Monitors.check`
compares the estimate with the following error, travel and speed limits,
the force with the saturation time (and its share of that window: a limit
cycle that leaves the limit every few ticks), the camera's silence with
``runtime.camera_stale`` and the estimator's health with its outlier rate
over :data:`OUTLIER_WINDOW` ticks, and returns the first
:class:`rasidctl.runtime.errors.Trip` found (or ``None``); every trip names
its cause and its exit code. :class:`LinkWatch` is the link-loss check,
in wall time, from the daemon's 5 ms timer.
"""

from __future__ import annotations

import time
from collections import deque

from rasidctl.errors import ExitCode
from rasidctl.runtime.errors import RuntimeStop, Trip
from rasidctl.runtime.phases import RUN

#: Window of ticks over which the estimator's outlier rate is judged.
OUTLIER_WINDOW = 100
#: A force at the limit on more than this share of the ticks of any ``runtime.saturation_limit``
#: window, reaching it anew at least :data:`CHATTER_ENTRIES` times there, trips 25 (a limit cycle:
#: the continuous-time check never sees it, the force leaving the limit every few ticks).
CHATTER_SHARE = 0.5
CHATTER_ENTRIES = 10
#: After a freeze of this process, how long since the last SENSOR frame the
#: link-loss check pretends it has been [s].
TIMER_GRACE = 0.005
_RUN = RUN


class Monitors:
    """Trips on following error, travel, speed, saturation, camera and estimator.

    Parameters
    ----------
    config : Config
    estimator : MultirateEstimator
        Its estimate, statistics and health are checked.
    reference_at : callable
        The run's reference row of a tick (:meth:`rasidctl.tick.pipeline.TickPipeline.reference_at`).
    rows : list, optional
        The same rows by tick, as far as the run's ticks go
        (:meth:`rasidctl.tick.pipeline.TickPipeline.rows_by_tick`; ``reference_at`` beyond).
    """

    __slots__ = ("warnings", "_limits", "_estimator", "_reference_at", "_rows", "_x0", "_travel", "_saturated_run",
                 "_at_limit", "_entries", "_checks", "_outlier_checks", "_last_outliers", "_camera_warned_at", "_runtime", "_rate")

    def __init__(self, config, estimator, reference_at, rows: list | None = None) -> None:
        rt = config.runtime
        rate = config.rates.control_hz
        self._runtime, self._rate = rt, rate
        # the tick's constants, unpacked at once
        # (and the start position and the travel: :meth:`start`)
        self._limits = (rt.tip_error_limit, rt.base_error_limit, rt.speed_limit, config.actuator.force_limit,
                        rt.saturation_limit * rate, rt.camera_stale * rate, rt.outlier_limit * OUTLIER_WINDOW,
                        0.0, 0.0, 0.0)
        self._estimator, self._reference_at, self._rows = estimator, reference_at, rows or []
        self._x0 = 0.0
        self._travel = (0.0, 0.0)
        self._saturated_run = 0
        self._at_limit: deque = deque()  # the ticks at the force limit within the last saturation_limit
        self._entries: deque = deque()  # the ticks of those where the force reached the limit anew
        self._checks = 0  # checks so far (the outlier window counts checks, not the drive's ticks)
        self._outlier_checks: deque = deque()  # the checks of the window that saw a new outlier
        self._last_outliers = 0
        self._camera_warned_at: int | None = None  # the camera tick the last silence was warned of
        self.warnings: list = []  # for the once-a-second log (the daemon takes them)

    def _chattering(self, k: int, window: float, force_limit: float) -> Trip | None:
        """A force that keeps returning to the limit (a limit cycle, its sign alternating, which
        the continuous-time check never sees): more than :data:`CHATTER_SHARE` of the ticks of
        the last ``runtime.saturation_limit`` at the limit, reached anew at least
        :data:`CHATTER_ENTRIES` times in it, trips 25 too (a force held at the limit, or one that
        dips off it once or twice, is the continuous check's). Only ticks at the limit come here:
        nothing is done on the others."""
        ticks, entries = self._at_limit, self._entries
        ticks.append(k)
        if self._saturated_run == 1:
            entries.append(k)
        while k - ticks[0] >= window:
            ticks.popleft()
        while entries and k - entries[0] >= window:
            entries.popleft()
        if len(ticks) > CHATTER_SHARE * window and len(entries) >= CHATTER_ENTRIES:
            return Trip(RuntimeStop("force saturation", ExitCode.SATURATION,
                                    f"force at the {force_limit:g} N limit on {len(ticks)} of the last "
                                    f"{window:.0f} ticks, reached {len(entries)} times (a limit cycle)"), True)
        return None

    def start(self, x0: float, travel: tuple) -> None:
        """The run starts at the base position ``x0`` [m], within ``travel`` (absolute) [m]."""
        self._x0, self._travel = x0, travel
        self._limits = self._limits[:7] + (x0, *travel)  # (unpacked with the rest in the tick)

    def check(self, k: int, u: float, phase, camera_tick: int) -> Trip | None:
        """Tick ``k``'s estimate against its reference and the limits, the force ``u`` [N] the law
        commanded, the camera's last fused tick: the first trip, or ``None``."""
        tip_limit, base_limit, speed_limit, force_limit, saturation_ticks, stale_ticks, outlier_limit, x0, lo, hi = \
            self._limits
        estimator = self._estimator
        x = estimator.x  # (the state, and the disturbance after it: only x1, x2, v1 are read)
        # compare the estimate at tick k with the reference of tick k
        try:
            (x1d, x2d, _, _), _ = self._rows[k]
        except IndexError:
            (x1d, x2d, _, _), _ = self._reference_at(k)
        tip_error = x[1] - (x2d + x0)
        base_error = x[0] - (x1d + x0)
        if not (-tip_limit <= tip_error <= tip_limit and -base_limit <= base_error <= base_limit
                and lo <= x[0] <= hi and -speed_limit <= x[2] <= speed_limit):
            trip = self._state_trip(x, tip_error, base_error)
            if trip is not None:
                return trip
        # the camera's silence in device time (the device is the clock)
        if phase is _RUN and k - camera_tick > stale_ticks and self._camera_warned_at != camera_tick:
            self._camera_warned_at = camera_tick
            silent = (k - camera_tick) / self._rate
            if self._runtime.camera_stale_policy == "trip":
                return Trip(RuntimeStop("camera stale", ExitCode.CAMERA_STALE, f"no camera frame for {silent:.3f} s"),
                            True)
            self.warnings.append(f"no camera frame for {silent:.3f} s; continuing on encoder and accelerometer")
        if u >= force_limit or -u >= force_limit:
            self._saturated_run += 1
            if self._saturated_run > saturation_ticks:
                return Trip(RuntimeStop("force saturation", ExitCode.SATURATION,
                                        f"force at the {force_limit:g} N limit for "
                                        f"{self._saturated_run / self._rate:.3f} s"), True)
            trip = self._chattering(k, saturation_ticks, force_limit)
            if trip is not None:
                return trip
        else:
            self._saturated_run = 0
        n = self._checks = self._checks + 1
        stats = estimator.stats
        outliers = stats["encoder_outliers"] + stats["accel_outliers"]
        window = self._outlier_checks
        if outliers != self._last_outliers:
            self._last_outliers = outliers
            window.append(n)
        if window and window[0] <= n - OUTLIER_WINDOW:  # (at most one leaves per check)
            window.popleft()
        # an estimate that cannot be trusted cannot steer a stop either: the drive stops itself (DISABLE)
        if not estimator.healthy:
            return Trip(RuntimeStop("estimator", ExitCode.ESTIMATOR, "the estimate or its covariance is not finite"),
                        False)
        if len(window) > outlier_limit:
            return Trip(RuntimeStop("estimator", ExitCode.ESTIMATOR,
                                    f"encoder/accelerometer outliers on {len(window)} of the last "
                                    f"{OUTLIER_WINDOW} ticks (model and sensors disagree)"), False)
        return None

    def _state_trip(self, x, tip_error: float, base_error: float) -> Trip | None:
        """The state left its bounds (following error, travel, speed): the trip naming the
        first bound broken. (NaN breaks none: the estimator's health check names it.)"""
        rt = self._runtime
        if abs(tip_error) > rt.tip_error_limit:
            stop = RuntimeStop("following error", ExitCode.FOLLOWING_ERROR,
                               f"tip error {1e3 * tip_error:+.3f} mm beyond ±{1e3 * rt.tip_error_limit:g} mm")
        elif abs(base_error) > rt.base_error_limit:
            stop = RuntimeStop("following error", ExitCode.FOLLOWING_ERROR,
                               f"base error {1e3 * base_error:+.3f} mm beyond ±{1e3 * rt.base_error_limit:g} mm")
        elif not self._travel[0] <= x[0] <= self._travel[1]:
            stop = RuntimeStop("travel limit", ExitCode.TRAVEL_LIMIT,
                               f"base at {1e3 * (x[0] - self._x0):+.2f} mm from the start, outside "
                               f"[{1e3 * rt.travel[0]:g}, {1e3 * rt.travel[1]:g}] mm")
        elif abs(x[2]) > rt.speed_limit:
            stop = RuntimeStop("speed limit", ExitCode.SPEED_LIMIT,
                               f"base speed {x[2]:+.3f} m/s beyond ±{rt.speed_limit:g} m/s")
        else:
            return None
        return Trip(stop, True)


class LinkWatch:
    """Link loss in wall time: no SENSOR frame within ``runtime.link_timeout`` (checked from a timer).

    A freeze of this process (or of the VM) is not the link's silence: a
    check that comes more than half the timeout late counts a host freeze and
    grants the link :data:`TIMER_GRACE` from now (the frames queued meanwhile
    arrive in a burst).
    """

    __slots__ = ("last_sensor_time", "last_tick_done", "host_freezes", "_last_check", "_timeout")

    def __init__(self, link_timeout: float) -> None:
        self._timeout = link_timeout
        self.start()
        self.host_freezes = 0

    def start(self) -> None:
        now = time.monotonic()
        self.last_sensor_time = now  #: the arrival of the last fused SENSOR frame [s, monotonic]
        self.last_tick_done = now  #: the arrival of the last SENSOR frame whose tick completed
        self._last_check = now

    def check(self) -> RuntimeStop | None:
        """The link-loss trip, or ``None``."""
        now = time.monotonic()
        late = now - self._last_check
        self._last_check = now
        if late > 0.5 * self._timeout:
            self.host_freezes += 1
            self.last_sensor_time = max(self.last_sensor_time, now - TIMER_GRACE)
            return None
        silent = now - self.last_sensor_time
        if silent > self._timeout:
            return RuntimeStop("link lost", ExitCode.LINK_LOST,
                               f"no SENSOR frame for {1e3 * silent:.0f} ms (limit {1e3 * self._timeout:g} ms)")
        return None
