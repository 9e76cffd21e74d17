"""The device-clocked control loop: one SENSOR frame is one tick.

Every read of the serial port hands its frames to :meth:`ControlLoop.on_frames`
(the asyncio reader callback — there is no timer pacing the loop).  Per
tick, for the newest SENSOR frame of the read::

    intake: checks, units → estimator.step (encoder, accelerometer, applied force)
          → camera frames (fused at their capture tick)
          → predict over the measured loop delay D with the forces in flight
          → law.step (VSC / LQR / PD, the same objects the simulations run)
          → Eq. 13 → SETPOINT(for_tick = sensor tick) → write
          → the plan topped up → monitors → the tick's row onto the writer's queue

Nothing in the tick logs, allocates beyond a few tuples, or touches a file.

``ControlLoop`` owns the wire and the phases; the rest is parts, each a small
class with its own state and a plain input and output:

=================================================  ==================================================
part                                               in → out
=================================================  ==================================================
:class:`rasidctl.tick.pipeline.TickPipeline`       sample → setpoint (estimator, prediction, law, Eq. 13)
:class:`rasidctl.runtime.intake.Intake`            frame → fused sample, counts, or a :class:`Trip`
:class:`rasidctl.runtime.monitors.Monitors`        ``check(k, u, phase, camera tick)`` → ``None`` or a :class:`Trip`
:class:`rasidctl.runtime.plan_keeper.PlanKeeper`   the drive's plan: top-up, truncation, its counters
:class:`rasidctl.runtime.controlled_stop.StopSteering`  the controlled stop: ``(u, r, X_d)`` until rest
:class:`rasidctl.runtime.monitors.LinkWatch`       wall time → link lost, host freezes
:class:`rasidctl.runtime.stats.LoopCounters`       what the loop itself counts (skipped frames, latencies)
=================================================  ==================================================

Loop delay: every setpoint is *scheduled* (``apply_tick = k + D`` with
``D = runtime.setpoint_lead``), so it acts exactly ``D`` ticks after the
sample it was computed from, whatever the USB jitter; the drive confirms it
in SENSOR (``sp_applied_tick − sp_for_tick``, logged as
``measured_delay_ticks``).  The law is given ``x̂(k + D | k)``, predicted
through the drive's own PD loop with the targets already scheduled
(:class:`rasidctl.estimator.pd_predictor.PDPredictor`), and the reference
of tick ``k + D``.  (An unscheduled setpoint would act "when it arrives":
one tick of jitter then changes the delay, and with Eq. 13's large discrete
derivative gain that is a force error of hundreds of newtons — measured:
every law goes unstable in simulation with the delay off by one tick.)

The drive's plan (protocol 1.1) is the plan keeper's; a stall's backlog (a
read of more than :data:`CATCH_UP_FRAMES` SENSOR frames, one on the plan) is
fused and not answered. A 1.0 drive gets the bridge instead: one provisional
setpoint ``bridge_ticks`` beyond the lead each tick.

Phases (:mod:`rasidctl.runtime.phases`): ``settle``, ``run``, ``hold``,
``done``.  A trip or a signal switches to ``stopping``: the law follows a
jerk-limited profile from the predicted state to rest and holds it
(:mod:`rasidctl.runtime.controlled_stop`), then the loop is ``done`` and the
daemon disables the drive.  A trip that leaves nothing trustworthy to command
with (the drive's own state, link loss, a tick gap, a failed sensor, the
estimator, a bug) ends the loop at once: the daemon sends DISABLE and the
drive runs its own stop.
"""

from __future__ import annotations

import time
import traceback

from firmware_protocol import Camera, Fault, Sensor, SensorFlag, Setpoint, Status

from rasidctl.config import Config
from rasidctl.errors import ExitCode
from rasidctl.estimator.pd_predictor import PDPredictor
from rasidctl.method.learning import CycleLearner, correct_rows
from rasidctl.runtime.controlled_stop import StopSteering
from rasidctl.runtime.errors import RuntimeStop, Trip
from rasidctl.runtime.intake import NO_LIMITS, Intake
from rasidctl.runtime.monitors import LinkWatch, Monitors
from rasidctl.runtime.phases import DONE, HOLD, PHASE_CODE, RUN, SETTLE, STOPPING, Phase
from rasidctl.runtime.plan_keeper import PlanKeeper
from rasidctl.runtime.records import EndedFromOutside, Read, SetpointsWritten, Started, StopRequested
from rasidctl.runtime.stats import LoopCounters, stats_line
from rasidctl.runtime.units import DeviceUnits
from rasidctl.tick.pipeline import TickPipeline
from rasidctl.tick.row import TickRow

#: Ticks the drive is ahead of the newest sample we hold (USB latency + 1):
#: samples older than ``D − ANSWER_MARGIN`` cannot be answered in time.
ANSWER_MARGIN = 3
#: A read with more SENSOR frames than this, one of them on the plan, is a
#: stall's backlog: fused, not answered (a late read of 2 or 3 frames is
#: answered as before; skipping only makes the host faster, so it cannot
#: starve the drive of setpoints).
CATCH_UP_FRAMES = 3

#: Phases as module constants: the tick compares with ``is`` (no enum lookups)
_SETTLE, _RUN, _HOLD, _STOPPING, _DONE = SETTLE, RUN, HOLD, STOPPING, DONE
_ON_PLAN = int(SensorFlag.ON_PLAN)
_U32 = 0xFFFFFFFF
_new_row = tuple.__new__  # a TickRow from its values in order, without NamedTuple's keyword call
_monotonic = time.monotonic


class ControlLoop:
    """The per-tick work of the daemon: the wire and the phases around its parts.

    Parameters
    ----------
    config : Config
    law : rasidctl.method.laws.Law
        Controller and reference (planned from 0; offset to the start position).
    estimator : MultirateEstimator
    units : DeviceUnits
    link : SerialLink
    record : callable, optional
        Called with each tick's :class:`rasidctl.tick.row.TickRow` (the telemetry queue's ``put``).
    log_frames : callable, optional
        Called with each of the loop's inputs as a frame-log record
        (:mod:`rasidctl.runtime.records`: the reads, the setpoints and plans
        offered, stop requests and trips from outside the frames), for ``rasidctl replay``.
    plan_depth : int
        The drive's plan depth in this session [ticks] (protocol 1.1,
        :func:`firmware_protocol.plan_depth`; 0: a 1.0 drive, the bridge instead).
    learning : rasidctl.method.learning.LearningPlan, optional
        Learning across the cycles (``control.learning``): a
        :class:`rasidctl.method.learning.CycleLearner` is given the camera frames fused, and
        at the end of each cycle rewrites the feed-forward of the reference rows still to
        come (:meth:`_learn`).
    learned : rasidctl.method.learning.Learned, optional
        Where an earlier run of the same move left the learning (the service's): the rows are
        corrected from the start.
    """

    __slots__ = ("pipeline", "intake", "monitors", "plan", "steering", "watch", "counters", "link", "record",
                 "log_frames", "delay", "rate", "run_start", "run_end", "end", "x0", "tick0", "travel", "trip",
                 "stop_reason", "left_at", "phase", "on_phase", "started", "internal_error", "_wire",
                 "_travel_limits", "_rows", "learner", "_learn_due")

    def __init__(self, config: Config, law, estimator, units: DeviceUnits, link, record=None,
                 log_frames=None, plan_depth: int = 0, learning=None, learned=None) -> None:
        rt = config.runtime
        rate = self.rate = config.rates.control_hz
        delay = self.delay = rt.setpoint_lead  # setpoints are scheduled: the delay is exact
        plan_ticks = PlanKeeper.ticks_for(rt.plan_ticks, plan_depth, delay)
        bridge_ticks = 0 if plan_ticks else rt.bridge_ticks
        self.run_start = int(round(rt.settle * rate))
        #: everything between a sample and a setpoint (the simulation's too)
        pipeline = self.pipeline = TickPipeline(
            law, estimator, delay,
            PDPredictor(config.plant, config.pd, config.rates.control_period, config.rates.pd_substeps),
            bridge_ticks, run_start=self.run_start, plan_ticks=plan_ticks,
        )
        self.run_end = self.run_start + len(pipeline.reference)
        self.end = self.run_end + int(round(rt.final_hold * rate))
        limits = units.limits or NO_LIMITS
        self.plan = PlanKeeper(plan_ticks, delay, plan_depth, rate, pipeline, link, units.metres_per_count,
                               (limits.encoder_lo, limits.encoder_hi), log_frames)
        if plan_ticks:  # what the drive has for a tick no closed-loop setpoint reached: the plan's entry
            pipeline.schedule.fallback = self.plan.planned
        self.learner = CycleLearner(learning, self.run_start, delay, learned) if learning is not None else None
        self._learn_due = self.learner.due if self.learner is not None else -1
        self.intake = Intake(config, units, pipeline, self.plan.sensor_flags if plan_ticks else None, self.learner)
        self.monitors = Monitors(config, estimator, pipeline.reference_at, pipeline.rows_by_tick(self.end + 1))
        self.steering = StopSteering(config, law.reference, pipeline, delay)
        self.watch = LinkWatch(rt.link_timeout)
        self.counters = LoopCounters()
        self.link, self.record, self.log_frames = link, record, log_frames
        # the tick's calls and the wire's constants, bound once and unpacked at once in the tick
        calls = pipeline.calls()
        self._wire = (calls.predict, calls.command, calls.sent, calls.prepare_next, self.monitors.check,
                      units.metres_per_count, limits.encoder_lo, limits.encoder_hi, bridge_ticks, plan_ticks)
        self._travel_limits = rt.travel
        #: the reference rows by tick to the end of the hold and the lead beyond (the tick indexes
        #: them; :meth:`_reference_at` beyond)
        self._rows = pipeline.rows_by_tick(self.end + delay + 1)
        if self.learner is not None and self.learner.theta:  # an earlier run's correction, from the start
            correct_rows(self._rows, pipeline.reference, self.run_start, *self.learner.initial())
        self.x0 = 0.0  # the start position [m]
        self.tick0 = 0  # the drive's tick of the first frame
        self.travel = (0.0, 0.0)  # the travel in machine coordinates [m], from the start
        self.trip: RuntimeStop | None = None
        self.stop_reason: str | None = None
        self.left_at: int | None = None  # the tick from which the trajectory was left (a trip, a signal)
        self.phase = Phase.SETTLE
        self.on_phase = None  # callback(phase), e.g. systemd STATUS
        self.started = False
        self.internal_error: str | None = None  # traceback of an exception inside the tick

    # ------------------------------------------------------ the parts' faces

    def _reference_at(self, tick: int) -> tuple:
        """The reference row of ``tick`` (:meth:`rasidctl.tick.pipeline.TickPipeline.reference_at`)."""
        rows = self._rows
        return rows[tick] if 0 <= tick < len(rows) else self.pipeline.reference_at(tick)

    @property
    def estimator(self):
        return self.pipeline.estimator

    @property
    def controller(self):
        return self.pipeline.controller

    @property
    def reference(self) -> list:
        """The run's reference rows ``((x1d, x2d, v1d, v2d), F_ff)``, relative to the start."""
        return self.pipeline.reference

    @property
    def schedule(self):
        """The PD target of every tick as scheduled with the drive (closed-loop, the plan's, or the bridge's)."""
        return self.pipeline.schedule

    @property
    def stop(self):
        """The controlled stop, once planned (:class:`rasidctl.runtime.controlled_stop.ControlledStop`)."""
        return self.steering.stop

    @property
    def tick(self) -> int:
        """The loop's tick: unwrapped ticks since the start (the first frame is tick 0)."""
        return self.intake.tick

    @property
    def ticks(self) -> int:
        """SENSOR frames fused."""
        return self.intake.counts.ticks

    @property
    def faults(self) -> list:
        return self.intake.counts.faults

    @property
    def warnings(self) -> list:
        """What the monitors warned of since the daemon last logged (it empties the list)."""
        return self.monitors.warnings

    @property
    def scored_end(self) -> int:
        """The end of the ticks the trajectory is scored on: its end, or where a
        trip or a signal left it (the controlled stop that follows is not it)."""
        return self.run_end if self.left_at is None else min(self.run_end, self.left_at)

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
        problem, counts, force = self.intake.start(first, checked)
        x0 = self.x0 = counts * self._wire[5]  # (DeviceUnits.base_position: the wire's metres per count)
        self.pipeline.reset((x0, x0, 0.0, 0.0), tick=-1, force=force)
        lo, hi = self._travel_limits
        self.travel = (x0 + lo, x0 + hi)
        self.monitors.start(x0, self.travel)
        self.plan.start(x0)
        if self.learner is not None:
            self.learner.start(x0)
        self.watch.start()
        self.started = True
        self.phase = Phase.SETTLE
        if self.on_phase is not None:
            self.on_phase(Phase.SETTLE)
        if problem is not None:
            self.trip_now(RuntimeStop("estimator", ExitCode.ESTIMATOR,
                                      f"the first ENABLED frame is implausible: {problem}; nothing was commanded"),
                          can_command=False)

    def _set_phase(self, phase: Phase) -> None:
        if phase == self.phase:
            return
        self.phase = phase
        if self.on_phase is not None:
            self.on_phase(phase)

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
            message = frames[0].message if len(frames) == 1 else None
            if type(message) is Sensor:  # the read of every tick: one SENSOR frame (_sensor, inlined)
                intake = self.intake
                fused = intake.sensor(message, self.phase is _SETTLE)
                if intake.trip is not None:
                    self._take_trip(intake.take_trip())
                if fused:
                    self.watch.last_sensor_time = t_rx
                    if self.phase is not _DONE:
                        self._control(message, t_rx)
                        return
                self.counters.skipped_frames += 1
            else:
                self._read(frames, t_rx)
        except Exception as exc:  # a bug: never let the reader callback swallow it tick after tick
            self.internal_error = traceback.format_exc()
            self.trip_now(RuntimeStop("internal error", ExitCode.INTERNAL,
                                      f"{type(exc).__name__} in the control tick: {exc}"), can_command=False)

    def _read(self, frames, t_rx: float) -> None:
        """A read of several frames (a burst, or a camera, status or fault frame beside the sample)."""
        sensors = 0
        on_plan = 0
        for frame in frames:
            if type(frame.message) is Sensor:
                sensors += 1
                on_plan |= frame.message.flags
        answer_from = sensors - max(1, self.delay - ANSWER_MARGIN)
        if on_plan & _ON_PLAN and sensors > CATCH_UP_FRAMES and self.plan.plan_ticks:
            # the backlog of a stall (the drive is on the plan): the newest of
            # this read may still be far behind the drive, and a setpoint that
            # arrives late would act nowhere while the predictor counted on it;
            # fuse all, answer none, until the reads are short again
            answer_from = sensors
            self.plan.catch_up_reads += 1
        intake = self.intake
        index = 0
        for frame in frames:
            message = frame.message
            kind = type(message)
            if kind is Sensor:
                self._sensor(message, t_rx, index >= answer_from)
                index += 1
            else:
                if kind is Camera:
                    intake.camera(message)
                elif kind is Fault:
                    intake.fault(message)
                elif kind is Status:
                    intake.status(message)
                if intake.trip is not None:
                    self._take_trip(intake.take_trip())
            if self.phase is _DONE:  # a trip in this read: nothing after it is used
                return

    def _sensor(self, msg: Sensor, t_rx: float, answer: bool) -> None:
        """One SENSOR frame: fused (and answered, if ``answer`` and the run goes on), or counted."""
        intake = self.intake
        fused = intake.sensor(msg, self.phase is _SETTLE)
        if intake.trip is not None:
            self._take_trip(intake.take_trip())
        if fused:
            self.watch.last_sensor_time = t_rx
            if answer and self.phase is not _DONE:
                self._control(msg, t_rx)
                return
        self.counters.skipped_frames += 1

    def _control(self, msg: Sensor, t_rx: float) -> None:
        predict, command, sent, prepare_next, check, metres_per_count, enc_lo, enc_hi, bridge_ticks, plan_ticks = \
            self._wire
        k = self.intake.tick
        D = self.delay
        # x̂(k + D | k): through the drive's PD with the targets of intervals
        # k … k+D−1 (scheduled earlier; a tick without one holds the previous)
        state = predict(k)
        phase = self.phase
        stopping = phase is _STOPPING
        x0 = self.x0
        if stopping:
            stop_command = self.steering.command(k + D, state, x0, self.run_start, self.travel)
            if stop_command is None:  # the stop ended (at rest, or abandoned): nothing more is sent
                self._stop_ended()
                return
            u, r, ref = stop_command
        else:
            try:
                (x1d, x2d, v1d, v2d), f_ff = self._rows[k + D]
            except IndexError:  # (beyond the hold)
                (x1d, x2d, v1d, v2d), f_ff = self.pipeline.reference_at(k + D)
            ref = (x1d + x0, x2d + x0, v1d, v2d)
            u, r = command(state, ref, f_ff)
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
        if not enc_lo <= counts <= enc_hi:  # beyond the drive's travel: never onto the wire
            self.trip_now(RuntimeStop("travel limit", ExitCode.TRAVEL_LIMIT,
                                      f"the law asked for a setpoint of {counts} counts, beyond the drive's "
                                      f"travel ({self.intake.guard.valid_range('encoder').split(',')[0]}); nothing "
                                      "more is sent"), can_command=False)
            return
        apply_tick = (raw + D) & _U32
        if apply_tick and not bridge_ticks:  # the tick's one setpoint (with the drive's plan)
            values = (raw, counts, force_mn, apply_tick)
            written = self.link.send_values(Setpoint, values)
            if self.log_frames is not None:
                self.log_frames(SetpointsWritten(written, (values,)))
            if written:  # the schedule records only a frame that left whole
                sent(k + D, counts * metres_per_count, u)
        else:
            self._write(k, raw, counts, force_mn, u, stopping)
        if plan_ticks:
            plan = self.plan
            if not stopping:
                if k >= plan.due:
                    plan.top_up(k, raw)
                elif k == plan.prepare_at:
                    plan.prepare(k, raw)
            elif not plan.truncated:
                plan.truncate(k, raw)
        latency = (_monotonic() - t_rx) * 1e6
        self.counters.latencies_us.append(latency)
        prepare_next()  # the next prior covariance, now that the setpoint is out
        if 0 <= self._learn_due <= k and not stopping:  # (<=: the update's own tick may be a frame that never came)
            self._learn(k)
        if self.record is not None:
            self._record_row(k, msg, phase, ref, u, r, latency)
        self.watch.last_tick_done = t_rx
        if not stopping and self.phase is phase:  # (a link lost in the write has ended the run)
            trip = check(k, u, phase, self.intake.last_camera_tick)
            if trip is not None:  # a monitor tripped: the stop owns the phase now
                self._take_trip(trip)
            elif k >= self.end:
                self._set_phase(_DONE)
            elif k >= self.run_end:
                if phase is not _HOLD:
                    self._set_phase(_HOLD)
            elif k >= self.run_start and phase is not _RUN:
                self._set_phase(_RUN)

    def _learn(self, k: int) -> None:
        """The end of a cycle's learning window (once a cycle, in the rest before the next move):
        the learner's correction goes into the feed-forward of the rows from ``k + D + 1`` on
        (the first not planned yet) up to the next update's reach."""
        learner = self.learner
        correct_rows(self._rows, self.pipeline.reference, self.run_start, *learner.update(k))
        self._learn_due = learner.due

    def _write(self, k: int, raw: int, counts: int, force_mn: int, u: float, stopping: bool) -> None:
        """The tick's SETPOINT and the 1.0 bridge's in one write (or the tick whose number is 0);
        the schedule records only the frames that left whole, in order (a dropped write leaves the
        drive on what it had). (The tick's one setpoint with the drive's plan: :meth:`_control`.)"""
        D = self.delay
        *_, metres_per_count, _, _, bridge_ticks, plan_ticks = self._wire
        pipe = self.pipeline
        apply_tick = (raw + D) & _U32
        # apply_tick 0 means "unscheduled" on the wire: the one tick in 2^32
        # whose number is 0 gets no setpoint, the drive holds the previous
        # target there (and the schedule knows it)
        frames = [(raw, counts, force_mn, apply_tick)] if apply_tick else []
        ahead = 0
        if not apply_tick and plan_ticks:
            # with the plan there is no bridge frame to answer this SENSOR with (protocol
            # §10: one SETPOINT per SENSOR; a lockstep drive waits for it): this tick's
            # target goes to the tick after, where the next closed-loop setpoint replaces it
            ahead = k + D + 1
            bridge_counts = counts
            frames.append((raw, counts, force_mn, 1))
        elif bridge_ticks and not stopping:
            # a provisional target further ahead: the planned trajectory's own
            # Eq. 13 setpoint. The closed-loop one overwrites it in time; if
            # this process stalls, the drive follows the plan instead of
            # holding a stale target (docs/decisions.md, "Bridging host stalls")
            ahead = k + D + bridge_ticks
            bridge_counts = round(pipe.planned_setpoint(ahead, self.x0) / metres_per_count)
            bridge_tick = (raw + D + bridge_ticks) & _U32
            if bridge_tick:
                frames.append((raw, bridge_counts, 0, bridge_tick))
            else:
                ahead = 0
        if not frames:
            return
        written = self.link.send_values(Setpoint, *frames)
        if self.log_frames is not None:
            self.log_frames(SetpointsWritten(written, frames))
        if written and apply_tick:
            pipe.sent(k + D, counts * metres_per_count, u)
            written -= 1
        if written and ahead:
            pipe.bridged(ahead, bridge_counts * metres_per_count)

    def _record_row(self, k: int, msg: Sensor, phase: Phase, ref: tuple, u: float, r: float,
                    latency: float) -> None:
        """The tick's row: tick ``k``'s reference (the stop's once it acts) and estimate; the
        ``cmd_*`` values are those of ``k + D``."""
        estimator = self.pipeline.estimator
        x = estimator.state
        nis = estimator.last_nis
        stop = self.steering.stop
        (_, x2d, _, v2d), _ = stop.reference(k) if stop is not None and k >= stop.tick else self._reference_at(k)
        intake, raw, D = self.intake, msg.tick, self.delay
        # positionally, in the columns' order (tick/row.py; a keyword call costs 1 µs more a tick)
        self.record(_new_row(TickRow, (
            k / self.rate, raw, PHASE_CODE[phase],  # t, tick, phase
            1 if self.run_start <= k < self.scored_end else 0, x2d + self.x0, v2d,  # scored, x_d, v_d
            x[0], x[1], x[2], x[3], intake.force, intake.force_mean,  # x1, x2, v1, v2, force, force_mean
            intake.encoder, msg.accel_raw, msg.flags,  # encoder, accel_raw, sensor_flags
            (raw + D) & _U32, ref[1], u, r, D,  # cmd_tick, cmd_x_d, cmd_force, cmd_setpoint, delay_ticks
            latency, nis["encoder"], nis["accel"], nis["camera"],  # reply_latency_us, nis_*
        )))

    def reference_of(self, raw: int):
        """What the run's reference says of device tick ``raw`` (after the run: for
        the recording's truth-only rows): ``(t, x_d, v_d, phase code, scored)``,
        or ``None`` before the start. The same reference each recorded row has."""
        k = (raw - self.tick0) & _U32
        if k >= 0x80000000:
            return None
        stop = self.steering.stop
        (_, x2d, _, v2d), _ = stop.reference(k) if stop is not None and k >= stop.tick else self._reference_at(k)
        if stop is not None and k >= stop.tick - self.delay:
            phase = PHASE_CODE[_STOPPING]
        else:
            phase = PHASE_CODE[_SETTLE if k < self.run_start else _RUN if k < self.run_end else _HOLD]
        return k / self.rate, x2d + self.x0, v2d, phase, 1 if self.run_start <= k < self.scored_end else 0

    # --------------------------------------------------------------- stops

    def _take_trip(self, trip: Trip) -> None:
        self.trip_now(trip.stop, trip.can_command)

    def _stop_ended(self) -> None:
        """The controlled stop sends nothing more: it came to rest (done), or it was abandoned (a trip)."""
        abandoned = self.steering.take_trip()
        if abandoned is not None:
            self._take_trip(abandoned)  # recorded even after a signal: exit 0 would hide it
        else:
            self._set_phase(Phase.DONE)  # at rest and settled: the daemon disables the drive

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
            self.left_at = self.intake.tick + 1  # the trajectory is scored up to here, not what follows
        if self.phase in (Phase.STOPPING, Phase.DONE):
            if not can_command and self.phase == Phase.STOPPING:
                self._set_phase(Phase.DONE)
            return
        if not can_command or not self.started:
            self._set_phase(Phase.DONE)
            return
        self.steering.begin()  # planned at the next tick, from the state its setpoint acts on
        self._set_phase(Phase.STOPPING)

    # ------------------------------------------------- from outside the tick

    def check_timers(self) -> None:
        """Called every few ms from the event loop: link loss (in wall time)."""
        if not self.started or self.phase == Phase.DONE:
            return
        lost = self.watch.check()
        if lost is not None:
            self.end_from_outside(lost)

    def link_lost(self, reason: str) -> None:
        self.end_from_outside(RuntimeStop("link lost", ExitCode.LINK_LOST, reason))

    def end_from_outside(self, stop: RuntimeStop) -> None:
        """A trip that comes from no frame (a silent or vanished link): it ends the
        loop at once, and the frame log records it (a replay ends there too)."""
        if self.log_frames is not None and self.started and self.phase is not Phase.DONE:
            self.log_frames(EndedFromOutside(stop.cause, stop.code, stop.detail))
        self.trip_now(stop, can_command=False)

    def take_stats(self) -> dict:
        """What the loop did since the last call (for the once-a-second log line)."""
        return stats_line(self)
