"""The loop's intake: each frame from the drive checked before it is believed.

:class:`Intake` is one part of :class:`rasidctl.runtime.loop.ControlLoop`
with its own state: a SENSOR frame is checked for the drive's state, a
tick that advances by 1 … ``max_sensor_gap + 1`` and plausible values
(:mod:`rasidctl.runtime.sensor_guard`), then fused into the tick pipeline;
CAMERA, FAULT and STATUS frames are checked and handled. Every outcome that
is not "fused" is counted (:class:`IntakeCounts`) or leaves a
:class:`rasidctl.runtime.errors.Trip` for the loop (:meth:`Intake.take_trip`),
with its documented exit code (docs/reliability.md). The plan's flags of a
fused frame go to the plan keeper (:class:`rasidctl.runtime.plan_keeper.PlanKeeper`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from firmware_protocol import (Camera, DriveState, Fault, FaultCode, FaultFlag, Sensor, SensorFlag, SensorLimits, Status,
                               describe_code, tick_delta)

from rasidctl.errors import ExitCode
from rasidctl.estimator.multirate import CameraOutcome
from rasidctl.runtime.errors import RuntimeStop, Trip
from rasidctl.runtime.sensor_guard import SensorGuard
from rasidctl.runtime.units import DeviceUnits

#: SensorFlag bits as plain ints (IntFlag arithmetic costs ~1 µs per tick)
_SETPOINT_VALID = int(SensorFlag.SETPOINT_VALID)
_SETPOINT_MISSED = int(SensorFlag.SETPOINT_MISSED)
_FORCE_SATURATED = int(SensorFlag.FORCE_SATURATED)
_ON_PLAN = int(SensorFlag.ON_PLAN)
_ENABLED = int(DriveState.ENABLED)
_NEWTON_PER_MN = DeviceUnits.NEWTON_PER_MN
#: Limits for a drive that announced none (tests): nothing a 32-bit field holds is refused.
NO_LIMITS = SensorLimits(-(1 << 31), (1 << 31) - 1, 1 << 31, 1 << 31, 1 << 31)
#: No linear stage of this kind moves faster [m/s]: an encoder reading that
#: implies more is a sensor fault, not motion (a real overspeed, far below it,
#: is the speed monitor's: runtime.speed_limit).
PLAUSIBLE_SPEED = 10.0


def _printable(text) -> str:
    """A drive's text field as one printable line (it comes off the wire)."""
    text = text if isinstance(text, str) else str(text)
    return "".join(c if c.isprintable() else "?" for c in text.strip())[:64]


@dataclass(slots=True)
class IntakeCounts:
    """What the intake saw of the drive's frames, for the statistics and the summary."""

    ticks: int = 0  #: SENSOR frames fused
    missed_ticks: int = 0  #: ticks the drive's counter skipped between two fused frames
    stale_sensors: int = 0  #: SENSOR frames whose tick was not newer than the last one
    setpoints_missed: int = 0  #: ticks the drive reports without a new setpoint (after the settle phase)
    force_limit_ticks: int = 0  #: SENSOR frames whose force was clamped at the amplifier limit
    max_abs_force: float = 0.0  #: the largest force the drive reported [N]
    measured_delay: int = 0  #: ticks from a setpoint's sample to its action, as the drive reports them
    camera_quality_zero: int = 0  #: CAMERA frames without a detection
    camera_rejected: int = 0  #: CAMERA frames farther from the base than the beam is long
    faults: list = field(default_factory=list)  #: the drive's faults, as reported


class Intake:
    """Frames from the drive → fused samples, counts and trips.

    A SENSOR frame (:meth:`sensor`): the drive's own state comes first:
    anything but ENABLED with no fault flag, while the host runs, is a trip
    (21). Then the tick: it must advance by 1 … ``max_sensor_gap + 1`` (a
    repeated or reordered frame is counted and ignored; a jump or a run
    backwards is a trip, 29, so the work per frame never depends on the gap).
    Then each value's plausibility (:mod:`rasidctl.runtime.sensor_guard`): a
    rejected one is not fused (NaN), a sensor that keeps failing trips 26.

    Parameters
    ----------
    config : Config
    units : DeviceUnits
        The drive's units and plausible values (HELLO_ACK).
    pipeline : rasidctl.tick.pipeline.TickPipeline
        Fused into (:meth:`~rasidctl.tick.pipeline.TickPipeline.fuse`,
        :meth:`~rasidctl.tick.pipeline.TickPipeline.fuse_camera`).
    plan_flags : callable, optional
        ``plan_flags(tick, raw, msg)`` for every fused frame while the drive
        holds a plan (:meth:`rasidctl.runtime.plan_keeper.PlanKeeper.sensor_flags`).
    learner : rasidctl.method.learning.CycleLearner, optional
        Given every camera frame the estimator took, after it.
    """

    __slots__ = ("guard", "counts", "trip", "tick", "raw_tick", "encoder", "force", "force_mean", "last_camera_tick",
                 "last_status", "status_faults", "_bounds", "_fuse", "_fuse_camera", "_plan_flags", "_units",
                 "_beam_length", "_stale_run", "_enc_good", "_force_good", "_force_mean_good", "_on_plan")

    def __init__(self, config, units: DeviceUnits, pipeline, plan_flags=None, learner=None) -> None:
        rt = config.runtime
        limits = units.limits or NO_LIMITS
        encoder_step = math.ceil(PLAUSIBLE_SPEED / config.rates.control_hz / units.metres_per_count) + 10
        self.guard = SensorGuard(limits, rt.sensor_reject_limit, encoder_step)
        self.counts = IntakeCounts()
        self.trip: Trip | None = None  # the first trip since the loop last took one
        # the hot path's constants, unpacked at once (one attribute, not eleven)
        self._bounds = (limits.encoder_lo, limits.encoder_hi, encoder_step, limits.accel_clip,
                        limits.accel_implausible, limits.force_max_mn, units.metres_per_count, units.accel_per_lsb,
                        config.drive.accel_bias, rt.max_sensor_gap, rt.max_sensor_gap + 1)
        self._fuse, self._fuse_camera, self._plan_flags = pipeline.fuser, pipeline.fuse_camera, plan_flags
        if learner is not None:  # learning across cycles (control.learning) sees the camera frames fused, too
            self._fuse_camera = _also_camera(learner.camera, pipeline.fuse_camera)
        self._units, self._beam_length = units, config.plant.L
        self.tick = -1  # unwrapped ticks since the start; the first frame is tick 0
        self.raw_tick = 0
        self._stale_run = 0
        self._on_plan = False  # the last fused frame was on the plan
        self._enc_good = 0
        self._force_good = self._force_mean_good = 0.0
        self.encoder = self.force = self.force_mean = 0.0  # the newest fused sample [m, N, N]
        self.last_camera_tick = 0
        self.last_status: Status | None = None
        self.status_faults: int | None = None  # STATUS.faults_total when first seen

    # --------------------------------------------------------------- start

    def start(self, first: Sensor, checked: Sensor | None) -> tuple[str | None, int, float]:
        """Begin at the first ENABLED SENSOR frame (the loop's tick -1 is the one before it).

        Returns ``(problem, counts, force)``: why the frame cannot be a start
        (or ``None``), and the encoder [counts] and force [N] to start from
        (the motion check's frame's position if the first is implausible).
        """
        problem = self._implausible_start(first, checked)
        counts = first.encoder_counts if problem is None else (checked.encoder_counts if checked else 0)
        force = DeviceUnits.force(first.force_mn) if problem is None else 0.0
        self.raw_tick = (first.tick - 1) & 0xFFFFFFFF
        self.tick = -1
        self._enc_good = counts
        self._force_good = self._force_mean_good = force
        self.last_camera_tick = 0
        return problem, counts, force

    def _implausible_start(self, first: Sensor, checked: Sensor | None) -> str | None:
        """Why the hand-over frame cannot be a start, or ``None``."""
        enc_lo, enc_hi, enc_step, _, _, fmax, *_ = self._bounds
        counts = first.encoder_counts
        if not enc_lo <= counts <= enc_hi:
            return f"encoder {counts} counts, {self.guard.valid_range('encoder')}"
        if not (-fmax <= first.force_mn <= fmax and -fmax <= first.force_mean_mn <= fmax):
            return f"force {first.force_mn} / {first.force_mean_mn} mN, {self.guard.valid_range('force')}"
        if checked is not None:
            ticks = (first.tick - checked.tick) & 0xFFFFFFFF
            moved = counts - checked.encoder_counts
            if ticks >= 0x80000000 or abs(moved) > enc_step * (min(ticks, 1000) + 1):
                return (f"the base is at {counts} counts, {moved:+d} from the {checked.encoder_counts} the "
                        f"motion check planned from {ticks} ticks before")
        return None

    def take_trip(self) -> Trip:
        """The trip this part found (the first since the last call), handed over once."""
        trip, self.trip = self.trip, None
        return trip

    def _trip(self, stop: RuntimeStop) -> None:
        if self.trip is None:
            self.trip = Trip(stop, False)  # nothing the intake doubts may steer a stop

    # ---------------------------------------------------------------- tick

    def sensor(self, msg: Sensor, settling: bool) -> bool:
        """Check, unwrap the tick, convert to SI and fuse one SENSOR frame (the order of the
        checks: the class's docstring); ``settling``: the run is in its settle phase (the drive's
        missed setpoints are not counted before the first). Whether the sample was fused (only a
        fused sample is answered)."""
        enc_lo, enc_hi, enc_step, accel_clip, accel_implausible, fmax, to_metres, to_accel, accel_bias, max_gap, \
            max_step = self._bounds
        raw = msg.tick
        step = (raw - self.raw_tick) & 0xFFFFFFFF  # tick_delta, inlined (uint32 wrap)
        if step >= 0x80000000:
            step -= 0x100000000
        counts = self.counts
        if -max_gap <= step <= 0 and self._stale_run < max_gap:
            counts.stale_sensors += 1  # a repeated or reordered frame (of any state): nothing new in it
            self._stale_run += 1
            return False
        if msg.state != _ENABLED or msg.fault_flags:
            self._drive_state(msg)
            return False
        if step < 1 or step > max_step:
            self._odd_tick(raw, step)
            return False
        self._stale_run = 0
        self.raw_tick = raw
        if step > 1:
            counts.missed_ticks += step - 1
        tick = self.tick = self.tick + step
        encoder = msg.encoder_counts
        moved = encoder - self._enc_good
        limit = enc_step * step
        if enc_lo <= encoder <= enc_hi and -limit <= moved <= limit:
            x1 = encoder * to_metres
            self._enc_good = encoder
        else:
            x1 = math.nan
            self._reject("encoder", tick, encoder)
        accel = msg.accel_raw
        if -accel_clip < accel < accel_clip:
            accel = accel * to_accel - accel_bias  # (drive.accel_bias: identified; 0 leaves it exact)
        else:
            self._reject("accelerometer", tick, accel, clipped=-accel_implausible <= accel <= accel_implausible)
            accel = math.nan
        f = msg.force_mn
        if -fmax <= f <= fmax:
            force = self._force_good = f * _NEWTON_PER_MN
        else:
            force = self._force_good
            self._reject("force", tick, f)
        f = msg.force_mean_mn
        if -fmax <= f <= fmax:
            force_mean = self._force_mean_good = f * _NEWTON_PER_MN
        else:
            force_mean = self._force_mean_good
            self._reject("force", tick, f)
        self._fuse(tick, x1, accel, force, force_mean)
        self.encoder, self.force, self.force_mean = x1, force, force_mean
        if force > counts.max_abs_force or -force > counts.max_abs_force:
            counts.max_abs_force = abs(force)
        flags = msg.flags
        if flags & _SETPOINT_VALID:
            delay = (msg.sp_applied_tick - msg.sp_for_tick) & 0xFFFFFFFF
            counts.measured_delay = delay - 0x100000000 if delay >= 0x80000000 else delay
        if flags & _SETPOINT_MISSED and not settling:
            counts.setpoints_missed += 1
        if flags & _FORCE_SATURATED:
            counts.force_limit_ticks += 1
        plan_flags = self._plan_flags
        if plan_flags is not None and (flags & _ON_PLAN or self._on_plan):  # (1.0: an unknown bit, ignored)
            self._on_plan = bool(flags & _ON_PLAN)
            plan_flags(tick, raw, msg)  # on the plan, or the first frame after a stretch on it
        counts.ticks += 1
        return True

    def _reject(self, sensor: str, tick: int, value, clipped: bool = False) -> None:
        """One implausible reading: counted; a sensor that keeps failing trips 26."""
        failed = self.guard.bad(sensor, tick, value, clipped)
        if failed is not None:
            self._trip(RuntimeStop("estimator", ExitCode.ESTIMATOR, failed))

    def _odd_tick(self, raw: int, step: int) -> None:
        """A SENSOR frame whose tick does not advance by 1 … max_sensor_gap + 1 (and is
        not one of up to max_sensor_gap repeated or reordered frames in a row): trip 29."""
        *_, max_gap, _ = self._bounds
        if -max_gap <= step <= 0:
            what = f"did not advance for {self._stale_run + 1} frames (last {self.raw_tick}, now {raw})"
        elif step > 0:
            what = f"jumped forward by {step} ticks, from {self.raw_tick} to {raw}"
        else:
            what = f"ran backwards by {-step} ticks, from {self.raw_tick} to {raw}"
        self._trip(RuntimeStop("sensor gap", ExitCode.SENSOR_GAP,
                               f"the drive's tick {what} (runtime.max_sensor_gap is {max_gap}); "
                               "nothing more is sent, the drive is disabled"))

    def _drive_state(self, msg: Sensor) -> None:
        """A SENSOR frame says the drive is not ENABLED, or has a fault latched: trip 21 now."""
        state = describe_code(DriveState, msg.state)
        flags = describe_code(FaultFlag, msg.fault_flags)
        faults = self.counts.faults
        if msg.fault_flags and not faults:
            faults.append(f"{flags}: in SENSOR (state {state}); no FAULT frame received")
        self._trip(RuntimeStop("drive fault", ExitCode.DRIVE_FAULT,
                               f"the drive reports state {state}, fault flags {flags} at tick {msg.tick} "
                               "while the host expects ENABLED"))

    # ------------------------------------------------------- other frames

    def status(self, msg: Status) -> None:
        """STATUS: kept for the stats; a fault the drive counted but did not report trips 21."""
        self.last_status = msg
        if self.status_faults is None:
            self.status_faults = msg.faults_total
            return
        new = (msg.faults_total - self.status_faults) & 0xFFFF
        if new:
            self._trip(RuntimeStop("drive fault", ExitCode.DRIVE_FAULT,
                                   f"the drive counted {new} new fault(s) (STATUS.faults_total "
                                   f"{self.status_faults} -> {msg.faults_total}) without a FAULT frame or "
                                   "FAULT state"))

    def camera(self, msg: Camera) -> None:
        """CAMERA: fused at its capture tick, unless it shows nothing or a tip farther from the base
        than the beam is long."""
        counts = self.counts
        if msg.quality == 0:
            counts.camera_quality_zero += 1
            return
        tip = self._units.tip_position(msg.tip_um)
        if not -self._beam_length <= tip - self._enc_good * self._units.metres_per_count <= self._beam_length:
            counts.camera_rejected += 1
            self.guard.counts["camera"]["rejected"] += 1
            return
        capture = self.tick + tick_delta(msg.capture_tick, self.raw_tick)
        self._fuse_camera(capture, tip)
        self.last_camera_tick = self.tick

    def fault(self, msg: Fault) -> None:
        """FAULT: named and kept; trip 21."""
        try:
            name = FaultCode(msg.code).name
        except ValueError:
            name = f"code {msg.code}"
        detail = _printable(msg.detail)
        self.counts.faults.append(f"{name}: {detail}")
        self._trip(RuntimeStop("drive fault", ExitCode.DRIVE_FAULT, f"{name} — {detail}"))


#: The camera frames the learning is given: those the estimator took (not one it found invalid,
#: from the future, too late, a duplicate, or beyond its innovation gate).
_LEARNABLE = frozenset((CameraOutcome.FUSED, CameraOutcome.REPLAYED, CameraOutcome.DEFERRED))


def _also_camera(learn, fuse_camera):
    """``fuse_camera`` of each frame, and the frame to the learner
    (:class:`rasidctl.method.learning.CycleLearner`) if the estimator took it."""
    def fuse_and_learn(capture, tip):
        if fuse_camera(capture, tip) in _LEARNABLE:
            learn(capture, tip)
    return fuse_and_learn
