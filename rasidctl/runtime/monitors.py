"""The loop's safety monitors and its once-a-second statistics.

Part of :class:`rasidctl.runtime.loop.ControlLoop` (a mixin): after each
tick's setpoint is written, the estimate is checked against the following
error, travel and speed limits, the force against the saturation time, the
camera's silence and the estimator's health; every trip names its cause
and its exit code. The link-loss check runs from a 5 ms timer in wall time.
"""

from __future__ import annotations

import math
import time

from rasidctl.errors import ExitCode
from rasidctl.percentiles import percentile_sorted
from rasidctl.runtime.errors import RuntimeStop
from rasidctl.runtime.phases import RUN, Phase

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
            self.log_frames(("X", stop.cause, stop.code, stop.detail))
        self.trip_now(stop, can_command=False)

    # --------------------------------------------------------------- stats

    def take_stats(self) -> dict:
        """Aggregate since the last call (for the once-a-second log line)."""
        lat = sorted(self.latencies_us)
        self.latency_all.extend(lat)
        self.latencies_us = []

        x = self.estimator.state if self.started else (math.nan,) * 4
        stats = {
            "phase": self.phase.value,
            "ticks": self.ticks,
            "missed_ticks": self.missed_ticks + self.skipped_frames,
            "skipped_frames": self.skipped_frames,
            "delay_ticks": self.delay,
            "measured_delay_ticks": self.measured_delay,
            "drive_missed_setpoints": self.setpoints_missed,
            "host_freezes": self.host_freezes,
            "reply_latency_us_p50": round(percentile_sorted(lat, 50), 1),
            "reply_latency_us_p99": round(percentile_sorted(lat, 99), 1),
            "x2_mm": round(1e3 * (x[1] - self.x0), 4) if self.started else None,
        }
        link = self.link.stats()
        stats.update({k: link[k] for k in ("crc_errors", "bytes_invalid", "seq_gaps", "tx_dropped") if k in link})
        est = self.estimator.stats
        stats.update(camera_fused=est["camera_fused"] + est["camera_replayed"], outliers=est["encoder_outliers"] + est["accel_outliers"])
        if self.last_status is not None:
            stats["drive_late_setpoints"] = self.last_status.late_setpoints
        return stats
