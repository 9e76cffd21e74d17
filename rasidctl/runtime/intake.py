"""The loop's intake: each frame from the drive checked before it is believed.

Part of :class:`rasidctl.runtime.loop.ControlLoop` (a mixin, so the 1 kHz
path stays plain attribute access): SENSOR frames are checked for the
drive's state, a tick that advances by 1 … ``max_sensor_gap + 1`` and
plausible values (:mod:`rasidctl.runtime.sensor_guard`), then fused;
CAMERA, FAULT and STATUS frames are checked and handled. Every outcome that
is not "fused" is counted or trips with its documented exit code
(docs/reliability.md).
"""

from __future__ import annotations

import math

from firmware_protocol import Camera, DriveState, Fault, FaultCode, FaultFlag, Sensor, SensorFlag, Status, describe_code, tick_delta

from rasidctl.errors import ExitCode
from rasidctl.runtime.errors import RuntimeStop
from rasidctl.runtime.phases import SETTLE

#: SensorFlag bits as plain ints (IntFlag arithmetic costs ~1 µs per tick)
_SETPOINT_VALID = int(SensorFlag.SETPOINT_VALID)
_SETPOINT_MISSED = int(SensorFlag.SETPOINT_MISSED)
_FORCE_SATURATED = int(SensorFlag.FORCE_SATURATED)
_ON_PLAN = int(SensorFlag.ON_PLAN)
_ENABLED = int(DriveState.ENABLED)
_SETTLE = SETTLE


def _printable(text) -> str:
    """A drive's text field as one printable line (it comes off the wire)."""
    text = text if isinstance(text, str) else str(text)
    return "".join(c if c.isprintable() else "?" for c in text.strip())[:64]


class SensorIntake:
    """Frames from the drive → fused samples, counts and trips (mixin of ControlLoop)."""

    def _fuse_sensor(self, msg: Sensor, t_rx: float) -> bool:
        """Check, unwrap the tick, convert to SI (:mod:`rasidctl.runtime.units`' factors) and fuse.

        The drive's own state comes first: anything but ENABLED with no fault
        flag, while the host runs, is a trip (21). Then the tick: it must
        advance by 1 … ``max_sensor_gap + 1`` (a repeated or reordered frame
        is counted and ignored; a jump or a run backwards is a trip, 29, so the
        work per frame never depends on the gap). Then each value's
        plausibility (:mod:`rasidctl.runtime.sensor_guard`).

        Returns
        -------
        bool
            Whether the sample was fused (only a fused sample is answered).
        """
        raw = msg.tick
        step = (raw - self._raw_tick) & 0xFFFFFFFF  # tick_delta, inlined (uint32 wrap)
        if step >= 0x80000000:
            step -= 0x100000000
        if -self._max_gap <= step <= 0 and self._stale_run < self._max_gap:
            self.stale_sensors += 1  # a repeated or reordered frame (of any state): nothing new in it
            self._stale_run += 1
            return False
        if msg.state != _ENABLED or msg.fault_flags:
            self._drive_state(msg)
            return False
        if step < 1 or step > self._max_step:
            self._odd_tick(raw, step)
            return False
        self._stale_run = 0
        self._raw_tick = raw
        if step > 1:
            self.missed_ticks += step - 1
        tick = self.tick = self.tick + step
        counts = msg.encoder_counts
        moved = counts - self._enc_good
        limit = self._enc_step * step
        if self._enc_lo <= counts <= self._enc_hi and -limit <= moved <= limit:
            x1 = counts * self._metres_per_count
            self._enc_good = counts
        else:
            x1 = math.nan
            self._reject("encoder", tick, counts)
        accel = msg.accel_raw
        clip = self._accel_clip
        if -clip < accel < clip:
            accel *= self._accel_per_lsb
        else:
            self._reject("accelerometer", tick, accel, clipped=-self._accel_implausible <= accel <= self._accel_implausible)
            accel = math.nan
        to_newton = self._newton_per_mn
        fmax = self._force_max_mn
        f = msg.force_mn
        if -fmax <= f <= fmax:
            force = self._force_good = f * to_newton
        else:
            force = self._force_good
            self._reject("force", tick, f)
        f = msg.force_mean_mn
        if -fmax <= f <= fmax:
            force_mean = self._force_mean_good = f * to_newton
        else:
            force_mean = self._force_mean_good
            self._reject("force", tick, f)
        self.pipeline.fuse(tick, x1, accel, force, force_mean)
        self.encoder = x1
        self.applied_force = force
        self.mean_force = force_mean
        if force > self.max_abs_force or -force > self.max_abs_force:
            self.max_abs_force = abs(force)
        flags = msg.flags
        if flags & _SETPOINT_VALID:
            delay = (msg.sp_applied_tick - msg.sp_for_tick) & 0xFFFFFFFF
            self.measured_delay = delay - 0x100000000 if delay >= 0x80000000 else delay
        if flags & _SETPOINT_MISSED and self.phase is not _SETTLE:
            self.setpoints_missed += 1
        if flags & _FORCE_SATURATED:
            self.force_limit_ticks += 1
        if flags & _ON_PLAN and self.plan_ticks:  # (1.0: an unknown bit, ignored)
            if msg.sp_applied_tick == raw:  # "a setpoint applied at this tick" and "on the plan": a lie
                self.contradictory_flags += 1
            else:  # the drive followed the plan: this process (or its link) stalled
                self.ticks_on_plan += 1
                self._on_plan_run += 1
                # what acted at this tick was the plan's entry, not a setpoint that came late:
                # the predictor's schedule says so from now on
                self.pipeline.bridged(tick, self.plan_target(tick))
        elif self._on_plan_run:
            self.end_of_stall()
        self.ticks += 1
        self.last_sensor_time = t_rx
        return True

    def end_of_stall(self) -> None:
        """A run of ON_PLAN ticks ended (or the run did): one stall, of that many ticks."""
        self.stalls += 1
        self.longest_stall = max(self.longest_stall, self._on_plan_run)
        self._on_plan_run = 0

    def _reject(self, sensor: str, tick: int, value, clipped: bool = False) -> None:
        """One implausible reading: counted; a sensor that keeps failing trips 26."""
        failed = self.guard.bad(sensor, tick, value, clipped)
        if failed is not None:
            self.trip_now(RuntimeStop("estimator", ExitCode.ESTIMATOR, failed), can_command=False)

    def _odd_tick(self, raw: int, step: int) -> None:
        """A SENSOR frame whose tick does not advance by 1 … max_sensor_gap + 1 (and is
        not one of up to max_sensor_gap repeated or reordered frames in a row): trip 29."""
        if -self._max_gap <= step <= 0:
            what = f"did not advance for {self._stale_run + 1} frames (last {self._raw_tick}, now {raw})"
        elif step > 0:
            what = f"jumped forward by {step} ticks, from {self._raw_tick} to {raw}"
        else:
            what = f"ran backwards by {-step} ticks, from {self._raw_tick} to {raw}"
        self.trip_now(RuntimeStop("sensor gap", ExitCode.SENSOR_GAP,
                                  f"the drive's tick {what} (runtime.max_sensor_gap is {self._max_gap}); "
                                  "nothing more is sent, the drive is disabled"), can_command=False)

    def _drive_state(self, msg: Sensor) -> None:
        """A SENSOR frame says the drive is not ENABLED, or has a fault latched: trip 21 now."""
        state = describe_code(DriveState, msg.state)
        flags = describe_code(FaultFlag, msg.fault_flags)
        if msg.fault_flags and not self.faults:
            self.faults.append(f"{flags}: in SENSOR (state {state}); no FAULT frame received")
        self.trip_now(RuntimeStop("drive fault", ExitCode.DRIVE_FAULT,
                                  f"the drive reports state {state}, fault flags {flags} at tick {msg.tick} "
                                  "while the host expects ENABLED"), can_command=False)

    def _status(self, msg: Status) -> None:
        """STATUS: kept for the stats; a fault the drive counted but did not report trips 21."""
        self.last_status = msg
        if self.status_faults is None:
            self.status_faults = msg.faults_total
            return
        new = (msg.faults_total - self.status_faults) & 0xFFFF
        if new:
            self.trip_now(RuntimeStop("drive fault", ExitCode.DRIVE_FAULT,
                                      f"the drive counted {new} new fault(s) (STATUS.faults_total "
                                      f"{self.status_faults} -> {msg.faults_total}) without a FAULT frame or "
                                      "FAULT state"), can_command=False)

    def _camera(self, msg: Camera) -> None:
        if msg.quality == 0:
            self.camera_quality_zero += 1
            return
        tip = self.units.tip_position(msg.tip_um)
        if not -self._beam_length <= tip - self._enc_good * self._metres_per_count <= self._beam_length:
            self.camera_rejected += 1  # farther from the base than the beam is long
            self.guard.counts["camera"]["rejected"] += 1
            return
        capture = self.tick + tick_delta(msg.capture_tick, self._raw_tick)
        self.pipeline.fuse_camera(capture, tip)
        self.last_camera_tick = self.tick
        self.camera_stale_warned = False

    def _drive_fault(self, msg: Fault) -> None:
        try:
            name = FaultCode(msg.code).name
        except ValueError:
            name = f"code {msg.code}"
        detail = _printable(msg.detail)
        self.faults.append(f"{name}: {detail}")
        self.trip_now(RuntimeStop("drive fault", ExitCode.DRIVE_FAULT, f"{name} — {detail}"), can_command=False)
