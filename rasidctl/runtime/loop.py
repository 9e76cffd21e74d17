"""The device-clocked control loop: one SENSOR frame is one tick.

Every read of the serial port hands its frames to :meth:`ControlLoop.on_frames`
(the asyncio reader callback — there is no timer pacing the loop).  Per
tick, for the newest SENSOR frame of the read::

    units → estimator.step (encoder, accelerometer, applied force)
          → camera frames (fused at their capture tick)
          → predict over the measured loop delay D with the forces in flight
          → law.step (VSC / LQR / PD, the same objects the simulations run)
          → Eq. 13 → SETPOINT(for_tick = sensor tick) → write
          → safety monitors → telemetry tuple onto the writer's queue

Nothing in the tick logs, allocates beyond a few tuples, or touches a file.

Loop delay: every setpoint is *scheduled* (``apply_tick = k + D`` with
``D = runtime.setpoint_lead``), so it acts exactly ``D`` ticks after the
sample it was computed from, whatever the USB jitter; the drive confirms it
in SENSOR (``sp_applied_tick − sp_for_tick``, logged as
``measured_delay_ticks``).  The law is given ``x̂(k + D | k)``, predicted
through the drive's own PD loop with the targets already scheduled
(:class:`rasidctl.estimator.pd_predictor.PDPredictor`), and the reference
of tick ``k + D``.  (An unscheduled setpoint
would act "when it arrives": one tick of jitter then changes the delay, and
with Eq. 13's large discrete derivative gain that is a force error of
hundreds of newtons — measured: every law goes unstable in simulation with
the delay off by one tick.)

The drive's plan (protocol 1.1, a drive that announced one): the loop keeps
``runtime.plan_ticks`` of the law's planned Eq. 13 setpoints beyond the lead
(PLAN frames, one every 28 ticks), so that a stall of this process leaves the
drive on the planned motion instead of a stale target; it truncates the plan
when it stops, answers no frame of a stall's backlog, and enters the ticks the
drive reports ON_PLAN into its schedule (docs/reliability.md §12). A 1.0
drive gets the bridge instead: one provisional setpoint ``bridge_ticks``
beyond the lead each tick.

Phases (:mod:`rasidctl.runtime.phases`): ``settle``, ``run``, ``hold``,
``done``.  A trip or a signal switches to ``stopping``: the law follows a
jerk-limited profile from the predicted state to rest and holds it
(:mod:`rasidctl.runtime.safety`), then the loop is ``done`` and the daemon
disables the drive.  A trip that leaves nothing trustworthy to command with
(the drive's own state, link loss, a tick gap, a failed sensor, the
estimator, a bug) ends the loop at once: the daemon sends DISABLE and the
drive runs its own stop.  The checks of each frame are in
:mod:`rasidctl.runtime.intake`, the monitors and the stop in :mod:`rasidctl.runtime.safety`.
"""

from __future__ import annotations

import math
import time
import traceback

from firmware_protocol import (PLAN_ENTRIES, Camera, Fault, Plan, PlanFlag, Sensor, SensorFlag,
                               SensorLimits, Setpoint, Status)

from rasidctl.errors import ExitCode
from rasidctl.config import Config
from rasidctl.estimator.pd_predictor import PDPredictor
from rasidctl.tick.pipeline import TickPipeline
from rasidctl.runtime.errors import RuntimeStop
from rasidctl.runtime.intake import SensorIntake
from rasidctl.runtime.safety import OUTLIER_WINDOW, ControlledStop, SafetyMonitors
from rasidctl.runtime.stats import LoopStats
from rasidctl.runtime.records import PlanWritten, Read, SetpointsWritten, Started, StopRequested
from rasidctl.runtime.phases import DONE, HOLD, PHASE_CODE, RUN, SETTLE, STOPPING, Phase
from rasidctl.runtime.sensor_guard import SensorGuard
from rasidctl.runtime.units import DeviceUnits
from rasidctl.tick.row import TickRow

#: Limits for a drive that announced none (tests): nothing a 32-bit field holds is refused.
_NO_LIMITS = SensorLimits(-(1 << 31), (1 << 31) - 1, 1 << 31, 1 << 31, 1 << 31)
#: Ticks the drive is ahead of the newest sample we hold (USB latency + 1):
#: samples older than ``D − ANSWER_MARGIN`` cannot be answered in time.
ANSWER_MARGIN = 3
#: A read with more SENSOR frames than this, one of them on the plan, is a
#: stall's backlog: fused, not answered (a late read of 2 or 3 frames is
#: answered as before; skipping only makes the host faster, so it cannot
#: starve the drive of setpoints).
CATCH_UP_FRAMES = 3
#: No linear stage of this kind moves faster [m/s]: an encoder reading that
#: implies more is a sensor fault, not motion (a real overspeed, far below it,
#: is the speed monitor's: runtime.speed_limit).
PLAUSIBLE_SPEED = 10.0


#: Phases as module constants: the tick compares with ``is`` (no enum lookups)
_SETTLE, _RUN, _HOLD, _STOPPING, _DONE = SETTLE, RUN, HOLD, STOPPING, DONE
_ON_PLAN = int(SensorFlag.ON_PLAN)


class ControlLoop(SensorIntake, SafetyMonitors, LoopStats):
    """The per-tick work of the daemon and its safety monitors.

    Parameters
    ----------
    config : Config
    law : rasidctl.method.laws.Law
        Controller and reference (planned from 0; offset to the start position).
    estimator : MultirateEstimator
    units : DeviceUnits
    link : SerialLink
    record : callable, optional
        Called with one tuple per tick (the telemetry queue's ``put``).
    log_frames : callable, optional
        Called with each of the loop's inputs as a frame-log record
        (:mod:`rasidctl.runtime.framelog`: the reads, the setpoints and plans
        offered, stop requests and trips from outside the frames), for ``rasidctl replay``.
    plan_depth : int
        The drive's plan depth in this session [ticks] (protocol 1.1,
        :func:`firmware_protocol.plan_depth`; 0: a 1.0 drive, the bridge instead).
    """

    def __init__(self, config: Config, law, estimator, units: DeviceUnits, link, record=None,
                 log_frames=None, plan_depth: int = 0) -> None:
        self.config = config
        self.law = law
        self.controller = law.controller
        self.estimator = estimator
        self.units = units
        self.link = link
        self.record = record
        self.log_frames = log_frames
        rt = config.runtime
        rate = config.rates.control_hz
        self.rate = rate
        self.settle_ticks = int(round(rt.settle * rate))
        self.hold_ticks = int(round(rt.final_hold * rate))
        self.delay = rt.setpoint_lead  # setpoints are scheduled: the delay is exact
        # the drive's plan (1.1): open-loop targets up to plan_ticks beyond the lead,
        # within what the drive holds (the drive is about ANSWER_MARGIN ticks ahead)
        self.plan_depth = plan_depth
        self.plan_ticks = max(0, min(rt.plan_ticks, plan_depth - self.delay - PLAN_ENTRIES))
        self.bridge_ticks = 0 if self.plan_ticks else rt.bridge_ticks
        #: everything between a sample and a setpoint (the simulation's too)
        self.pipeline = TickPipeline(
            law, estimator, self.delay,
            PDPredictor(config.plant, config.pd, config.rates.control_period, config.rates.pd_substeps),
            self.bridge_ticks, run_start=self.settle_ticks, plan_ticks=self.plan_ticks,
        )
        self.plan_end = 0  # the last tick the plan has been sent for (unwrapped)
        self.plan_truncated = False
        self.plan_frames = 0  # PLAN frames that left whole
        self.plan_dropped = 0  # PLAN frames a write could not take
        self.ticks_on_plan = 0  # SENSOR frames flagged ON_PLAN: the drive followed the plan
        self.stalls = 0  # runs of such ticks
        self.catch_up_reads = 0  # reads of a stall's backlog, fused and not answered
        self.contradictory_flags = 0  # ON_PLAN on a frame that also reports a setpoint applied at its tick
        self.longest_stall = 0  # [ticks]
        self._on_plan_run = 0
        self.reference = self.pipeline.reference
        self._reference_at = self.pipeline.reference_at  # bound once: the tick and the monitors call it
        #: the PD target of every tick as scheduled with the drive (closed-loop, the plan's, or the bridge's)
        self.schedule = self.pipeline.schedule
        self._force_limit = config.actuator.force_limit
        # the tick's constants, read once (attribute chains cost per tick)
        self._metres_per_count = units.metres_per_count
        self._accel_per_lsb = units.accel_per_lsb
        self._newton_per_mn = units.NEWTON_PER_MN
        self._tip_error_limit = rt.tip_error_limit
        self._base_error_limit = rt.base_error_limit
        self._speed_limit = rt.speed_limit
        self._camera_stale_ticks = rt.camera_stale * rate
        self._saturation_ticks = rt.saturation_limit * rate
        self._outlier_limit = rt.outlier_limit * OUTLIER_WINDOW
        # plausibility of the drive's values (rasidctl.runtime.sensor_guard)
        limits = units.limits or _NO_LIMITS
        encoder_step = math.ceil(PLAUSIBLE_SPEED / rate / units.metres_per_count) + 10
        self.guard = SensorGuard(limits, rt.sensor_reject_limit, encoder_step)
        self._enc_lo, self._enc_hi, self._enc_step = limits.encoder_lo, limits.encoder_hi, encoder_step
        self._accel_clip, self._accel_implausible = limits.accel_clip, limits.accel_implausible
        self._force_max_mn = limits.force_max_mn
        self._beam_length = config.plant.L
        self._max_step = rt.max_sensor_gap + 1  # ticks from one sample to the next, at most
        self._max_gap = rt.max_sensor_gap
        self.trip: RuntimeStop | None = None
        self.stop_reason: str | None = None
        self.stop: ControlledStop | None = None  # the controlled stop, once planned
        self.left_at: int | None = None  # the tick from which the trajectory was left (a trip, a signal)
        self.stop_abandoned: str | None = None
        self.phase = Phase.SETTLE
        self.on_phase = None  # callback(phase), e.g. systemd STATUS
        self.on_done = None  # callback() when phase becomes DONE
        self.started = False
        # statistics (aggregated, logged once per interval)
        self.ticks = 0
        self.missed_ticks = 0
        self.skipped_frames = 0
        self.latencies_us: list = []
        self.latency_all: list = []
        self.faults: list = []
        self.last_status: Status | None = None
        self.camera_quality_zero = 0
        self.max_abs_force = 0.0
        self.measured_delay = 0
        self.setpoints_missed = 0
        self.force_limit_ticks = 0  # SENSOR frames whose force was clamped at the amplifier limit
        self.stale_sensors = 0  # SENSOR frames whose tick was not newer than the last one
        self._stale_run = 0
        self.camera_rejected = 0
        self.status_faults: int | None = None  # STATUS.faults_total when first seen
        self.host_freezes = 0
        self._last_check = time.monotonic()
        self.last_sensor_time = time.monotonic()
        self.last_tick_done = self.last_sensor_time  # t_rx of the last tick that completed
        self.internal_error: str | None = None  # traceback of an exception inside the tick
        self.last_camera_tick = 0
        self.camera_stale_warned = False
        self.warnings: list = []
        self._saturated_run = 0
        self._outlier_flags: list = [0] * OUTLIER_WINDOW
        self._outlier_sum = 0
        self._outlier_index = 0
        self._last_outliers = 0

    # --------------------------------------------------------------- start

    def start(self, first: Sensor, checked: Sensor | None = None) -> None:
        """Begin at the first ENABLED SENSOR frame: the start position is the encoder's.

        The frame is checked like every other (:mod:`rasidctl.runtime.intake`)
        and, when ``checked`` is the frame the motion check planned from
        (before ENABLE), against it: the base cannot have moved further since
        than a plausible speed allows. An implausible first frame ends the
        loop at once (26): nothing is commanded, the daemon disables the drive.
        """
        if self.log_frames is not None:
            self.log_frames(Started(first, checked))
        self.tick0 = first.tick
        self._raw_tick = first.tick
        self.tick = -1  # unwrapped ticks since the start; the first frame is tick 0
        problem = self._implausible_start(first, checked)
        counts = first.encoder_counts if problem is None else (checked.encoder_counts if checked else 0)
        force = self.units.force(first.force_mn) if problem is None else 0.0
        self.x0 = self.units.base_position(counts)
        self.pipeline.reset((self.x0, self.x0, 0.0, 0.0), tick=-1, force=force)
        self._raw_tick = (first.tick - 1) & 0xFFFFFFFF
        self._enc_good = counts
        self._force_good = self._force_mean_good = force
        self.run_start = self.settle_ticks
        self.run_end = self.settle_ticks + len(self.reference)
        self.end = self.run_end + self.hold_ticks
        lo, hi = self.config.runtime.travel
        self.travel = (self.x0 + lo, self.x0 + hi)
        self.last_sensor_time = self._last_check = self.last_tick_done = time.monotonic()
        self.last_camera_tick = 0
        self.t_start = self.last_sensor_time
        self.started = True
        self.phase = Phase.SETTLE
        if self.on_phase is not None:
            self.on_phase(Phase.SETTLE)
        if problem is not None:
            self.trip_now(RuntimeStop("estimator", ExitCode.ESTIMATOR,
                                      f"the first ENABLED frame is implausible: {problem}; nothing was commanded"),
                          can_command=False)

    def _implausible_start(self, first: Sensor, checked: Sensor | None) -> str | None:
        """Why the hand-over frame cannot be a start, or ``None``."""
        counts, fmax = first.encoder_counts, self._force_max_mn
        if not self._enc_lo <= counts <= self._enc_hi:
            return f"encoder {counts} counts, {self.guard.valid_range('encoder')}"
        if not (-fmax <= first.force_mn <= fmax and -fmax <= first.force_mean_mn <= fmax):
            return f"force {first.force_mn} / {first.force_mean_mn} mN, {self.guard.valid_range('force')}"
        if checked is not None:
            ticks = (first.tick - checked.tick) & 0xFFFFFFFF
            moved = counts - checked.encoder_counts
            if ticks >= 0x80000000 or abs(moved) > self._enc_step * (min(ticks, 1000) + 1):
                return (f"the base is at {counts} counts, {moved:+d} from the {checked.encoder_counts} the "
                        f"motion check planned from {ticks} ticks before")
        return None

    def _set_phase(self, phase: Phase) -> None:
        if phase == self.phase:
            return
        self.phase = phase
        if self.on_phase is not None:
            self.on_phase(phase)
        if phase == Phase.DONE and self.on_done is not None:
            self.on_done()

    # ---------------------------------------------------------------- tick

    def on_frames(self, frames, t_rx: float) -> None:
        """Reader callback: all frames of one read.

        Normally a read holds one SENSOR frame.  After a stall of this process
        several arrive at once; every one is fused, and the newest few are
        answered — their scheduled ticks (``tick + D``) are still ahead of the
        drive (which is about ``ANSWER_MARGIN`` ticks past the newest sample);
        older ones could only arrive late.
        """
        if self.phase is _DONE:
            return
        if self.log_frames is not None:
            self.log_frames(Read(t_rx, frames))
        try:
            self._on_frames(frames, t_rx)
        except Exception as exc:  # a bug: never let the reader callback swallow it tick after tick
            self.internal_error = traceback.format_exc()
            self.trip_now(RuntimeStop("internal error", ExitCode.INTERNAL,
                                      f"{type(exc).__name__} in the control tick: {exc}"), can_command=False)

    def _on_frames(self, frames, t_rx: float) -> None:
        sensors = 0
        on_plan = 0
        for frame in frames:
            if type(frame.message) is Sensor:
                sensors += 1
                on_plan |= frame.message.flags
        answer_from = sensors - max(1, self.delay - ANSWER_MARGIN)
        if on_plan & _ON_PLAN and sensors > CATCH_UP_FRAMES and self.plan_ticks:
            # the backlog of a stall (the drive is on the plan): the newest of
            # this read may still be far behind the drive, and a setpoint that
            # arrives late would act nowhere while the predictor counted on it;
            # fuse all, answer none, until the reads are short again
            answer_from = sensors
            self.catch_up_reads += 1
        index = 0
        for frame in frames:
            message = frame.message
            if type(message) is Sensor:
                if self._fuse_sensor(message, t_rx) and index >= answer_from and self.phase is not _DONE:
                    self._control(message, t_rx)
                else:
                    self.skipped_frames += 1
                index += 1
            elif type(message) is Camera:
                self._camera(message)
            elif type(message) is Fault:
                self._drive_fault(message)
            elif type(message) is Status:
                self._status(message)
            if self.phase is _DONE:  # a trip in this read: nothing after it is used
                return

    def _control(self, msg: Sensor, t_rx: float) -> None:
        k = self.tick
        D = self.delay
        pipe = self.pipeline
        # x̂(k + D | k): through the drive's PD with the targets of intervals
        # k … k+D−1 (scheduled earlier; a tick without one holds the previous)
        state = pipe.predict(k)
        phase = self.phase
        stopping = phase is _STOPPING
        if stopping:
            u, r, ref = self._stop_command(k + D, state)
            if self.phase is _DONE:  # the stop ended (at rest, or abandoned): nothing more is sent
                return
        else:
            (x1d, x2d, v1d, v2d), f_ff = self._reference_at(k + D)
            x0 = self.x0
            ref = (x1d + x0, x2d + x0, v1d, v2d)
            u, r = pipe.command(state, ref, f_ff)
        metres_per_count = self._metres_per_count
        raw = msg.tick
        try:
            counts = round(r / metres_per_count)
            force_mn = round(u * 1000.0)
        except (ValueError, OverflowError):  # NaN or ±inf: never onto the wire
            self.trip_now(RuntimeStop("estimator", ExitCode.ESTIMATOR,
                                      f"the law produced a non-finite command (u = {u}, setpoint = {r}); "
                                      "nothing more is sent; the drive follows what is already scheduled "
                                      "until it is disabled"), can_command=False)
            return
        if not self._enc_lo <= counts <= self._enc_hi:  # beyond the drive's travel: never onto the wire
            self.trip_now(RuntimeStop("travel limit", ExitCode.TRAVEL_LIMIT,
                                      f"the law asked for a setpoint of {counts} counts, beyond the drive's "
                                      f"travel ({self.guard.valid_range('encoder').split(',')[0]}); nothing "
                                      "more is sent"), can_command=False)
            return
        apply_tick = (raw + D) & 0xFFFFFFFF
        # apply_tick 0 means "unscheduled" on the wire: the one tick in 2^32
        # whose number is 0 gets no setpoint, the drive holds the previous
        # target there (and the schedule knows it)
        frames = [(raw, counts, force_mn, apply_tick)] if apply_tick else []
        ahead = 0
        if not apply_tick and self.plan_ticks:
            # with the plan there is no bridge frame to answer this SENSOR with (protocol
            # §10: one SETPOINT per SENSOR; a lockstep drive waits for it): this tick's
            # target goes to the tick after, where the next closed-loop setpoint replaces it
            ahead = k + D + 1
            bridge_counts = counts
            frames.append((raw, counts, force_mn, 1))
        elif self.bridge_ticks and not stopping:
            # a provisional target further ahead: the planned trajectory's own
            # Eq. 13 setpoint. The closed-loop one overwrites it in time; if
            # this process stalls, the drive follows the plan instead of
            # holding a stale target (docs/decisions.md, "Bridging host stalls")
            ahead = k + D + self.bridge_ticks
            bridge_counts = round(pipe.planned_setpoint(ahead, self.x0) / metres_per_count)
            bridge_tick = (raw + D + self.bridge_ticks) & 0xFFFFFFFF
            if bridge_tick:
                frames.append((raw, bridge_counts, 0, bridge_tick))
            else:
                ahead = 0
        # one write for the tick; the schedule records only the frames that
        # left whole, in order (a dropped write leaves the drive on what it had)
        if frames:
            written = self.link.send_values(Setpoint, *frames)
            if self.log_frames is not None:
                self.log_frames(SetpointsWritten(written, frames))
            if written and apply_tick:
                pipe.sent(k + D, counts * metres_per_count, u)
                written -= 1
            if written and ahead:
                pipe.bridged(ahead, bridge_counts * metres_per_count)
        if self.plan_ticks:
            if not stopping:
                self._top_up_plan(k, raw)
            elif not self.plan_truncated:
                self._truncate_plan(k, raw)
        latency = (time.monotonic() - t_rx) * 1e6
        self.latencies_us.append(latency)
        pipe.prepare_next()  # the next prior covariance, now that the setpoint is out
        if self.record is not None:
            x = self.estimator.state
            nis = self.estimator.last_nis
            stop = self.stop  # the row is tick k's (the stop's reference once it acts); cmd_* are k + D's
            (_, x2d, _, v2d), _ = stop.reference(k) if stop is not None and k >= stop.tick else self._reference_at(k)
            self.record(TickRow(
                t=k / self.rate, tick=raw, phase=PHASE_CODE[phase],
                scored=1 if self.run_start <= k < self.scored_end else 0, x_d=x2d + self.x0, v_d=v2d,
                x1=x[0], x2=x[1], v1=x[2], v2=x[3], force=self.applied_force, force_mean=self.mean_force,
                encoder=self.encoder, accel_raw=msg.accel_raw, sensor_flags=msg.flags,
                cmd_tick=(raw + D) & 0xFFFFFFFF, cmd_x_d=ref[1], cmd_force=u, cmd_setpoint=r, delay_ticks=D,
                reply_latency_us=latency, nis_encoder=nis["encoder"], nis_accel=nis["accel"],
                nis_camera=nis["camera"],
            ))
        self.last_tick_done = t_rx
        if not stopping and self.phase is phase:  # (a link lost in the write has ended the run)
            self._monitor(k, u)
            if self.phase is not phase:  # a monitor tripped: the stop owns the phase now
                return
            if k >= self.end:
                self._set_phase(_DONE)
            elif k >= self.run_end:
                if phase is not _HOLD:
                    self._set_phase(_HOLD)
            elif k >= self.run_start and phase is not _RUN:
                self._set_phase(_RUN)

    def reference_of(self, raw: int):
        """What the run's reference says of device tick ``raw`` (after the run: for
        the recording's truth-only rows): ``(t, x_d, v_d, phase code, scored)``,
        or ``None`` before the start. The same reference each recorded row has."""
        k = (raw - self.tick0) & 0xFFFFFFFF
        if k >= 0x80000000:
            return None
        stop = self.stop
        (_, x2d, _, v2d), _ = stop.reference(k) if stop is not None and k >= stop.tick else self._reference_at(k)
        if stop is not None and k >= stop.tick - self.delay:
            phase = PHASE_CODE[_STOPPING]
        else:
            phase = PHASE_CODE[_SETTLE if k < self.run_start else _RUN if k < self.run_end else _HOLD]
        return k / self.rate, x2d + self.x0, v2d, phase, 1 if self.run_start <= k < self.scored_end else 0

    @property
    def scored_end(self) -> int:
        """The end of the ticks the trajectory is scored on: its end, or where a
        trip or a signal left it (the controlled stop that follows is not it)."""
        return self.run_end if self.left_at is None else min(self.run_end, self.left_at)

    # --------------------------------------------------------------- stops

    def trip_now(self, stop: RuntimeStop, can_command: bool = True) -> None:
        """Record the first trip and start the controlled stop (or end at once)."""
        # the first trip counts; one that ends a signalled stop before it
        # could finish (link lost, drive fault) counts too: exit 0 would hide it
        if self.trip is None and (self.stop_reason is None or not can_command):
            self.trip = stop
        self._begin_stop(can_command)

    def request_stop(self, reason: str) -> None:
        """A signal asked for a controlled stop (exit code 0)."""
        if self.log_frames is not None and self.started and self.phase is not _DONE:
            self.log_frames(StopRequested(reason))
        if self.trip is None and self.stop_reason is None:
            self.stop_reason = reason
        if not self.started:
            self._set_phase(Phase.DONE)
            return
        self._begin_stop(True)

    def _begin_stop(self, can_command: bool) -> None:
        if self.started and self.left_at is None:
            self.left_at = self.tick + 1  # the trajectory is scored up to here, not what follows
        if self.phase in (Phase.STOPPING, Phase.DONE):
            if not can_command and self.phase == Phase.STOPPING:
                self._set_phase(Phase.DONE)
            return
        if not can_command or not self.started:
            self._set_phase(Phase.DONE)
            return
        self.stop = None  # planned at the next tick, from the state its setpoint acts on
        self._set_phase(Phase.STOPPING)

    # ------------------------------------------------------------- the plan

    def _top_up_plan(self, k: int, raw: int) -> None:
        """Keep the drive's plan ``plan_ticks`` beyond the lead (protocol 1.1).

        The plan's targets are the law's Eq. 13 along the planned reference
        (:meth:`TickPipeline.planned_setpoint`, the bridge's), sent in full
        frames of 28 once the plan is a frame short (one frame every 28
        ticks), at most two frames a tick after a stall or at the start; the
        closed-loop setpoint of each tick replaces its entry in time. Only
        frames that left whole enter the schedule the predictor reads.
        """
        D = self.delay
        want = k + D + self.plan_ticks
        end = max(self.plan_end, k + D)
        if want - end < PLAN_ENTRIES:
            return
        planned, x0, metres_per_count = self.pipeline.planned_setpoints, self.x0, self._metres_per_count
        lo, hi = self._enc_lo, self._enc_hi
        batches, values = [], []
        while len(batches) < 2 and want - end >= PLAN_ENTRIES:
            first = end + 1
            targets = [round(r / metres_per_count) for r in planned(first, PLAN_ENTRIES, x0)]
            base = targets[0]
            if min(targets) < lo or max(targets) > hi or max(targets) - base > 32767 or base - min(targets) > 32767:
                # (the motion check keeps the plan inside the travel; a fast move: a shorter frame)
                n = 0
                while n < PLAN_ENTRIES and lo <= targets[n] <= hi and -32767 <= targets[n] - base <= 32767:
                    n += 1
                targets = targets[:n]
                if not targets:
                    break
            batches.append((first, targets))
            values.append(Plan.values_of((raw + first - k) & 0xFFFFFFFF, targets))  # flat: no message object
            end = first + len(targets) - 1
        if not values:
            return
        written = self.link.send_values(Plan, *values)
        if self.log_frames is not None:
            self.log_frames(PlanWritten(written, values))
        self.plan_dropped += len(values) - written
        bridged = self.pipeline.bridged
        for first, targets in batches[:written]:
            for j, counts in enumerate(targets):
                bridged(first + j, counts * metres_per_count)
            self.plan_end = first + len(targets) - 1
            self.plan_frames += 1

    def plan_target(self, tick: int) -> float:
        """The plan's target for ``tick`` [m], as it was sent (on the wire's grid): what
        the drive applied at a tick it reports ON_PLAN."""
        metres_per_count = self._metres_per_count
        return round(self.pipeline.planned_setpoint(tick, self.x0) / metres_per_count) * metres_per_count

    def _truncate_plan(self, k: int, raw: int) -> None:
        """Stopping: drop the plan beyond this tick's setpoint (PLAN REPLACE, no entries),
        so a host that dies in its controlled stop leaves the drive no trajectory to
        follow: the drive's own watchdog stops it. Sent until it leaves whole."""
        first = k + self.delay + 1
        values = Plan.values_of((raw + first - k) & 0xFFFFFFFF, [], flags=PlanFlag.REPLACE)
        written = self.link.send_values(Plan, values)
        if self.log_frames is not None:
            self.log_frames(PlanWritten(written, (values,)))
        if written:
            self.plan_truncated = True
            self.pipeline.unplanned(first, max(self.plan_end, first))
            self.plan_end = first - 1
        else:
            self.plan_dropped += 1

    def _stop_command(self, tick: int, state: tuple) -> tuple:
        """The law on the stop profile (:mod:`rasidctl.runtime.safety`): ``(u, r, X_d)`` for ``tick``."""
        stop = self.stop
        x0 = self.x0
        if stop is None:
            stop = self.stop = ControlledStop(self.config, self.law.reference, tick - self.run_start, tick)
        if tick >= stop.end_tick:
            self._set_phase(Phase.DONE)  # at rest and settled: the daemon disables the drive
            return 0.0, state[0], (state[0], state[0], 0.0, 0.0)
        x1 = self.estimator.state[0]
        off = stop.off_track(x1 - x0, tick - self.delay)
        if off is not None or not self.travel[0] <= x1 <= self.travel[1]:
            if off is not None:
                self.stop_abandoned = (f"the base left the controlled stop by {1e3 * off:+.2f} mm (limit "
                                       f"±{1e3 * stop.abandon_error:g} mm); nothing more was commanded, the "
                                       "drive stopped itself (DISABLE)")
                trip = RuntimeStop("following error", ExitCode.FOLLOWING_ERROR, self.stop_abandoned)
            else:
                self.stop_abandoned = f"the base left the travel during the controlled stop ({1e3 * (x1 - x0):+.2f} mm)"
                trip = RuntimeStop("travel limit", ExitCode.TRAVEL_LIMIT, self.stop_abandoned)
            self.trip_now(trip, can_command=False)  # recorded even after a signal: exit 0 would hide it
            return 0.0, state[0], (state[0], state[0], 0.0, 0.0)
        (x1d, x2d, v1d, v2d), f_ff = stop.reference(tick)
        ref = (x1d + x0, x2d + x0, v1d, v2d)
        u, r = self.pipeline.command(state, ref, f_ff)
        return u, r, ref
