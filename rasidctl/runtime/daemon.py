"""``rasidctl run`` from start to exit code.

connect → handshake → constants check → enable → settle → trajectory →
hold → disable → exit, with a controlled stop on any trip or signal.  Every
ending names its cause in the log and in the exit code
(:class:`rasidctl.errors.ExitCode`), flushes the telemetry and, on a fault, dumps
the last frames each way.

Under systemd (:mod:`rasidctl.runtime.notify`) the daemon reports each step
as ``STATUS=``, ``READY=1`` once the drive is enabled and holding,
``WATCHDOG=1`` from the 5 ms timer while the loop is healthy (rate-limited
to half the watchdog period) and ``STOPPING=1`` as soon as it begins to
stop.  Phase changes happen inside the tick; their notification is
deferred to the event loop (``call_soon``), so no tick makes a syscall for
it.  The opt-in real-time measures (:mod:`rasidctl.runtime.realtime`) are
applied after every start-up allocation, just before ENABLE.
"""

from __future__ import annotations

import asyncio
import gc
import signal
import sys
import time
import traceback
from dataclasses import dataclass
from typing import TYPE_CHECKING

from firmware_protocol import Disable, DriveState, FaultFlag, describe_code, plan_depth

from rasidctl.errors import ExitCode, RasidctlError
from rasidctl.estimator import build_estimator
from rasidctl.logs import get_logger
from rasidctl.method.motion_check import MotionError, check_motion
from rasidctl.runtime import stop_requests
from rasidctl.runtime.connection import Device, Emulated
from rasidctl.runtime.emulator import EmbeddedEmulator, score_on_truth
from rasidctl.runtime.errors import RuntimeStop
from rasidctl.runtime.link import SerialLink
from rasidctl.runtime.loop import ControlLoop, Phase
from rasidctl.runtime.realtime import apply_realtime
from rasidctl.runtime.records import DriveAnnounced
from rasidctl.runtime.channels import INFO, WARNING
from rasidctl.runtime.stats import run_summary
from rasidctl.runtime.session import FrameQueue, check_constants, disable_drive, enable, first_sensor, handshake
from rasidctl.runtime.units import DeviceUnits

if TYPE_CHECKING:  # (job.py imports this module when it runs a job)
    from rasidctl.runtime.connection import Connection
    from rasidctl.runtime.job import JobRecorder, PlannedJob, RunHooks

#: How often the link-loss and camera timers are checked [s].
TIMER_PERIOD = 0.005
#: GIL switch interval while the telemetry thread runs [s] (default 5 ms).
RECORDER_SWITCH_INTERVAL = 0.0005
#: Trips that another reader of the device would cause (then named as such, exit 30).
_LINK_TROUBLE = (ExitCode.LINK_LOST, ExitCode.SENSOR_GAP)
#: What each phase means, for ``STATUS=`` (``systemctl status``).
_PHASE_TEXT = {
    Phase.SETTLE: "enabled, holding at the start position",
    Phase.RUN: "following the trajectory",
    Phase.HOLD: "trajectory done, holding at rest",
}


@dataclass
class RunResult:
    code: int
    summary: dict


class Daemon:
    """One run of a planned job: :meth:`start`, :meth:`enable`, :meth:`supervise`,
    :meth:`shutdown`, :meth:`summarise` (or :meth:`refuse`, when it cannot run).

    Everything it creates (the emulator, the link, the control loop) it ends
    in :meth:`close`, whatever happened; the drive is disabled whenever
    ENABLE went out. (:class:`rasidctl.runtime.job.Execution` runs it.)

    Parameters
    ----------
    planned : rasidctl.runtime.job.PlannedJob
    connection : Device, Emulated or DriveLink (:mod:`rasidctl.runtime.connection`)
    recorder : Recorder, optional
        The telemetry recorder (created, with its file, before anything connects).
    hooks : rasidctl.runtime.job.RunHooks
    """

    def __init__(self, planned: PlannedJob, connection: Connection, recorder: JobRecorder | None,
                 hooks: RunHooks) -> None:
        self.planned, self.connection, self.hooks = planned, connection, hooks
        self.config = planned.config
        self.log = get_logger()
        self.notifier = hooks.notifier
        self.summary: dict = {"controller": planned.law.name, "trajectory": planned.trajectory.name, "faults": []}
        self.recorder = recorder
        self.emulator: EmbeddedEmulator | None = None
        self.link: SerialLink | None = None
        self.control: ControlLoop | None = None
        self.loop = None
        self.stop_event: asyncio.Event | None = None
        self.signalled: list = []
        self._previous_handlers: dict = {}  # SIGTERM, SIGINT: the handlers before the run took them
        self.enable_sent = False
        self.finished = None
        self.frames: FrameQueue | None = None  # the session's frames, until the loop takes the link
        self.ack = None  # the drive's HELLO_ACK
        self.checked = None  # the SENSOR frame the motion check planned from
        self._switch_interval = sys.getswitchinterval()
        self.last_stats: dict | None = None  # the latest once-a-second statistics (the service's status)
        self.aborted: RuntimeStop | None = None  # a trip from outside (the service's estop)
        self._learning_told = 0  # the learning's updates logged so far

    # ---------------------------------------------------------------- run

    async def run(self) -> RunResult:
        self.loop = asyncio.get_running_loop()
        self.stop_event = asyncio.Event()
        if self.recorder is not None:
            # the writer thread must not hold the GIL for the default 5 ms while
            # a SENSOR frame waits
            sys.setswitchinterval(RECORDER_SWITCH_INTERVAL)
        if self.hooks.handle_signals:
            for sig in (signal.SIGTERM, signal.SIGINT):
                self._previous_handlers[sig] = signal.getsignal(sig)  # (given back at close)
                self.loop.add_signal_handler(sig, self._on_signal, sig.name)
            asked = stop_requests.pending()  # a signal its command noted before this run took them
            if asked is not None:
                self._on_signal(asked)
        try:
            await self.start()
            await self.enable()
            await self.supervise()
            await self.shutdown()
            return await self.summarise()
        except Exception as exc:  # noqa: BLE001 - a refusal (RuntimeStop) or a bug: the drive is disabled either way
            return await self.refuse(exc)
        finally:
            self.close()

    def request_stop(self, reason: str) -> None:
        """A controlled stop (exit 0) for ``reason`` (a signal's name, or the
        service's ``stop``): before ENABLE nothing moves and the run ends."""
        self._on_signal(reason)

    def abort(self, stop: RuntimeStop) -> None:
        """End the run with the trip ``stop`` at whatever stage it is (the service's
        estop): a running loop trips without a stop of its own (the drive's ESTOP
        stops the beam); before, the start ends with ``stop``'s code."""
        if self.aborted is None:
            self.aborted = stop
        control = self.control
        if control is not None and control.started:
            control.trip_now(stop, can_command=False)
        elif self.stop_event is not None:
            self.stop_event.set()

    def _on_signal(self, name: str) -> None:
        self.signalled.append(name)
        if self.control is not None and self.control.started:
            self.control.request_stop(name)
        self.stop_event.set()

    async def _until_stopped(self, coroutine):
        """Run a start-up step unless a signal arrives first."""
        task = asyncio.ensure_future(coroutine)
        waiter = asyncio.ensure_future(self.stop_event.wait())
        done, _ = await asyncio.wait({task, waiter}, return_when=asyncio.FIRST_COMPLETED)
        waiter.cancel()
        if task in done:
            return task.result()
        task.cancel()
        if self.aborted is not None:
            raise self.aborted
        raise RuntimeStop("signal", ExitCode.OK, f"{self.signalled[0]} before the drive was enabled; nothing moved")

    # -------------------------------------------------------------- start

    async def _connect(self) -> str:
        """The drive's link and its HELLO_ACK: a borrowed drive's, or a tty's opened and
        handshaken (the built-in emulator started on a pty first); the device's name."""
        connection, config, notifier, log = self.connection, self.config, self.notifier, self.log
        if not isinstance(connection, (Device, Emulated)):  # a DriveLink
            # the service's drive: connected and handshaken already, disabled
            link, self.ack = connection.link, connection.ack
            self.link = link
            self.frames = FrameQueue()
            link.route(self.frames.on_frame, self.frames.on_lost)
            if connection.lockstep:
                # an idle lockstep emulator waits (up to its timeout) for an answer
                # to its last frame: a DISABLE (idempotent) lets it tick again
                link.send(Disable())
            return connection.device
        if isinstance(connection, Emulated):
            notifier.status("starting the built-in emulator")
            self.emulator = connection.emulator((config.pd.kp, config.pd.kd))
            device = await self.loop.run_in_executor(None, self.emulator.start)
            log.info("emulator started", pty=device, clock=connection.clock, true=dict(connection.true_params) or None)
        else:
            device = connection.path
        notifier.status(f"connecting to {device}")
        link = self.link = SerialLink(device)
        link.open()
        self.frames = FrameQueue()
        link.attach(self.loop, self.frames.on_frame, self.frames.on_lost)
        notifier.status(f"handshake with {device}")
        self.ack = await self._until_stopped(handshake(link, self.frames, config.runtime.handshake_timeout))
        return device

    async def start(self) -> None:
        """The drive (or the emulator) connected, checked, and the loop built — nothing sent that moves."""
        config, log = self.config, self.log
        if self.aborted is not None:
            raise self.aborted
        device = await self._connect()
        ack = self.ack
        check_constants(ack, config)
        units = DeviceUnits.from_hello_ack(ack)
        # where the base is, before anything moves: the whole move and its
        # worst-case stops must fit the drive's own travel from there
        self.checked = first = await self._until_stopped(first_sensor(self.frames, config.runtime.enable_timeout))
        if not self.hooks.clear_faults and first.state != DriveState.DISABLED:
            state = describe_code(DriveState, first.state)
            flags = describe_code(FaultFlag, first.fault_flags) if first.fault_flags else "none"
            raise RuntimeStop("drive fault" if first.state == DriveState.FAULT else "drive state",
                              ExitCode.DRIVE_FAULT if first.state == DriveState.FAULT else ExitCode.DRIVE_STATE,
                              f"the drive is {state} (faults: {flags}) before the start; nothing was sent")
        start = units.base_position(first.encoder_counts)
        try:
            check_motion(config, self.planned.motion, start, (units.travel_min, units.travel_max),
                         watchdog_ticks=ack.watchdog_ticks)
        except MotionError as exc:
            raise RuntimeStop("motion refused", ExitCode.USAGE, str(exc)) from None
        log.info("drive connected", device=device, name=ack.device_name, serial=ack.device_serial,
                 protocol=f"{ack.version_major}.{ack.version_minor}", tick_rate_hz=ack.tick_rate_hz)
        # everything the tick needs exists before ENABLE is sent
        recorder = self.recorder
        frame_log = recorder.put_frames if recorder is not None and recorder.frames is not None else None
        record = recorder.put if recorder else None
        if self.hooks.tap is not None:
            record = self.hooks.tap(record)
        control = self.control = ControlLoop(config, self.planned.law, build_estimator(config), units, self.link,
                                             record, frame_log, plan_depth=plan_depth(ack),
                                             learning=self.planned.learning, learned=self.planned.learned)
        if frame_log is not None:
            frame_log(DriveAnnounced(ack))  # the drive's units and limits, for a replay
        self.finished = self.loop.create_future()
        control.on_phase = self._on_phase

    def _notify_phase(self, phase: Phase) -> None:
        """Out of the tick (``call_soon``): the phase as STATUS, STOPPING=1 when stopping."""
        if phase == Phase.SETTLE:
            return  # READY=1 carries it
        control = self.control
        if phase in (Phase.STOPPING, Phase.DONE):
            why = str(control.trip) if control.trip is not None else control.stop_reason
            self.notifier.stopping(f"phase {phase.value}" + (f": {why}" if why else ""))
            if why and self.recorder is not None:
                self.recorder.put_event("stopping", 4 if control.trip is not None else 2,
                                        f"phase {phase.value}: {why}")
        else:
            self.notifier.status(f"phase {phase.value}: {_PHASE_TEXT[phase]}")

    def _on_phase(self, phase: Phase) -> None:
        self.loop.call_soon(self._notify_phase, phase)
        if phase == Phase.DONE and not self.finished.done():
            self.finished.set_result(None)

    # ------------------------------------------------------------- enable

    def _on_enabled(self, batch, t_rx: float) -> None:
        """Inside the reader callback of the first ENABLED frame: the loop takes the link."""
        control = self.control
        self.link.route(control.on_frames, control.link_lost)
        try:
            control.start(batch[0].message, self.checked)
        except Exception as exc:  # a bug: the loop must still end (and the drive be disabled)
            control.internal_error = traceback.format_exc()
            control.started = True
            control.trip_now(RuntimeStop("internal error", ExitCode.INTERNAL,
                                         f"{type(exc).__name__} at the start: {exc}"), can_command=False)
            return
        if self.aborted is not None:
            control.trip_now(self.aborted, can_command=False)
        control.on_frames(batch, t_rx)

    async def enable(self) -> None:
        """Real-time measures, a collected and frozen heap, ENABLE; READY=1 once holding."""
        config, notifier, log, control, ack = self.config, self.notifier, self.log, self.control, self.ack
        # real-time measures last: mlockall locks what start-up allocated,
        # SCHED_FIFO does not reach the threads started above
        realtime = apply_realtime(config.runtime.realtime)
        self.summary["realtime"] = realtime.as_dict()
        log.info("realtime", applied=realtime.applied or None, **realtime.state)
        for refusal in realtime.refused:
            log.warning("realtime not applied", detail=refusal)
        # a full collection takes tens of ms: do it now, then freeze what exists
        # and collect only young objects in idle time (the stats callback)
        gc.collect()
        gc.freeze()
        gc.disable()
        notifier.status(f"enabling the drive {ack.device_name} (serial {ack.device_serial})")
        # ENABLE is not interrupted by a signal (it takes at most
        # enable_timeout): the signal is honoured right after, as a
        # controlled stop from the hold, and the drive is disabled
        self.enable_sent = True
        cleared = await enable(self.link, self.frames, ack, config.runtime.enable_timeout, self._on_enabled,
                               clear_faults=self.hooks.clear_faults)
        if self.aborted is not None and not control.started:
            raise self.aborted
        if cleared:
            self.summary["cleared_faults"] = cleared
            log.warning("cleared a fault latched before the start", faults=cleared)
        notifier.ready(f"phase settle: {_PHASE_TEXT[Phase.SETTLE]}")
        log.info("enabled", start_position_mm=round(1e3 * control.x0, 3), controller=self.planned.law.name,
                 trajectory=self.planned.trajectory.name, ticks=control.end)
        if self.signalled:
            control.request_stop(self.signalled[0])

    # ---------------------------------------------------------- supervise

    def _healthy(self) -> bool:
        """Alive and moving as planned: no trip, no stop, ticks completing
        (a frame that arrives but whose tick fails does not count)."""
        control = self.control
        return (control.trip is None and control.stop_reason is None
                and control.phase in (Phase.SETTLE, Phase.RUN, Phase.HOLD)
                and time.monotonic() - control.watch.last_tick_done < self.config.runtime.link_timeout)

    def _timers(self) -> None:
        if self.finished.done():
            return
        self.control.check_timers()
        if self._healthy():
            self.notifier.watchdog()
        self.loop.call_later(TIMER_PERIOD, self._timers)

    def _stats(self) -> None:
        if self.finished.done():
            return
        control = self.control
        line = self.last_stats = control.take_stats()
        gc.collect(0)  # idle time between ticks; gen 0 only
        if self.hooks.live_status:
            sys.stderr.write(
                f"\r{line['phase']:<8} tick {line['ticks']:>7}  x2 {line['x2_mm']:+9.4f} mm  "
                f"delay {line['delay_ticks']}  latency p99 {line['reply_latency_us_p99']:7.1f} us  "
                f"missed {line['missed_ticks']}  "
            )
            sys.stderr.flush()
        else:
            self.log.info("stats", **line)
        for warning in control.warnings:
            self.log.warning("camera", detail=warning)
        control.warnings.clear()
        if control.learner is not None:
            self._tell_learning(control.learner.history)
        self.loop.call_later(self.config.runtime.stats_interval, self._stats)

    def _tell_learning(self, updates: list) -> None:
        """The learning's new updates (once a second, out of the tick): a log line each, an
        event in the recording, and the hook's call (the service's ``learning`` event)."""
        for update in updates[self._learning_told:]:
            self.log.info("learning", **update)
            text = (f"cycle {update['cycle']}: correction {update['theta_N']:+.2f} N "
                    f"(+- {update['estimate_sd_N']:.2f}), {update['state']}")
            if self.recorder is not None:
                self.recorder.put_event("learning", INFO if update["state"] == "learning" else WARNING, text)
            if self.hooks.on_learning is not None:
                self.hooks.on_learning(update)
        self._learning_told = len(updates)

    async def supervise(self) -> None:
        """The loop runs in the reader callback; here only the timers and the stats, until DONE."""
        self.loop.call_later(TIMER_PERIOD, self._timers)
        self.loop.call_later(self.config.runtime.stats_interval, self._stats)
        await self.finished
        gc.enable()
        if self.hooks.live_status:
            sys.stderr.write("\n")

    # ----------------------------------------------------------- shutdown

    async def shutdown(self) -> None:
        """STOPPING=1 and the drive disabled (best effort if the link is gone)."""
        self.notifier.stopping()  # normally sent already, at the phase change
        if self.link.is_open:
            self.notifier.status("disabling the drive")
            if not await disable_drive(self.link):
                self.log.warning("disable not confirmed by the drive")

    async def summarise(self) -> RunResult:
        """Why the run ended (a trip named by its cause), the summary, the truth and the recording."""
        control, link, log, summary, recorder = self.control, self.link, self.log, self.summary, self.recorder
        trip = control.trip
        if trip is not None and trip.code in _LINK_TROUBLE:
            intruders = link.intruders()
            if intruders:  # the bytes went to another reader: say so, not "link lost"
                trip = control.trip = RuntimeStop(
                    "device stolen", ExitCode.DEVICE_STOLEN,
                    f"{link.path} is also open by {', '.join(intruders)}, which took frames meant for "
                    f"this daemon (the run ended on: {trip.cause}: {trip.detail})")
        if trip is not None:
            log.error("trip", cause=trip.cause, detail=trip.detail, exit_code=trip.code)
            if control.internal_error is not None:
                log.error("internal error in the tick", traceback=control.internal_error)
            for line in link.post_mortem()[-40:]:
                log.error("post-mortem", frame=line)
            code, reason = trip.code, f"{trip.cause}: {trip.detail}"
        elif control.stop_reason is not None:
            code, reason = ExitCode.OK, f"stopped by {control.stop_reason}"
        else:
            code, reason = ExitCode.OK, "trajectory complete"
        summary.update(exit_reason=reason, exit_code=code, **run_summary(control))
        if control.learner is not None:  # the updates since the last stats line
            self._tell_learning(control.learner.history)
        truth = None
        if self.emulator is not None:
            link.close()
            await self.loop.run_in_executor(None, self.emulator.stop)
            truth = self.emulator.read_truth()
            if truth is not None:
                starts = self.planned.trajectory.cycle_ticks(self.planned.config.rates.control_hz)
                scored = score_on_truth(truth, control.tick0, control.run_start, control.reference, control.x0,
                                        control.scored_end, starts)
                summary.update(scored, scored_on="emulator ground truth")
        if recorder is not None:
            failed = recorder.finish(truth, control.reference_of, summary)
            if failed:
                log.warning("ground truth not joined to the recording", detail=failed)
            summary["telemetry"] = recorder.report()
            summary["telemetry_rows"] = recorder.rows
        return RunResult(code, summary)

    async def refuse(self, exc: Exception) -> RunResult:
        """The run could not start (or a bug ended it): its cause and code; the drive disabled
        if ENABLE went out."""
        log, link, summary, recorder = self.log, self.link, self.summary, self.recorder
        if isinstance(exc, RuntimeStop):
            stop = exc
            if stop.code == ExitCode.OK:
                log.info("stopped", detail=stop.detail)
            else:
                log.error("cannot run", cause=stop.cause, detail=stop.detail, exit_code=stop.code)
        elif isinstance(exc, RasidctlError):  # a deliberate refusal with its own exit code
            stop = RuntimeStop("error", exc.code, str(exc))
            log.error("cannot run", cause=stop.cause, detail=stop.detail, exit_code=stop.code)
        else:
            stop = RuntimeStop("internal error", ExitCode.INTERNAL, f"{type(exc).__name__}: {exc}")
            log.error("internal error", traceback=traceback.format_exc())
        if self.enable_sent and link is not None and link.is_open and link.lost_reason is None:
            # ENABLE went out but the run never started (e.g. enable timed
            # out): make sure the drive does not stay enabled
            if not await disable_drive(link):
                log.warning("disable not confirmed by the drive")
        summary.update(exit_reason=f"{stop.cause}: {stop.detail}", exit_code=stop.code)
        if recorder is not None:
            recorder.finish(None, None, summary)  # (an MCAP recording keeps the summary)
            summary["telemetry"] = recorder.report()
            summary["telemetry_rows"] = recorder.rows
        return RunResult(stop.code, summary)

    def close(self) -> None:
        """Everything the run created, ended; safe after any failure."""
        sys.setswitchinterval(self._switch_interval)
        if self.hooks.handle_signals:
            for sig in (signal.SIGTERM, signal.SIGINT):
                self.loop.remove_signal_handler(sig)
                if sig in self._previous_handlers:  # the process's own again (asyncio sets the default)
                    signal.signal(sig, self._previous_handlers.pop(sig))
        if gc.isenabled() is False:
            gc.enable()
        gc.unfreeze()  # a service runs many jobs: what this one froze is collectable again
        if self.recorder is not None:
            self.recorder.close()
        if self.link is not None and isinstance(self.connection, (Device, Emulated)):  # (not a borrowed drive)
            self.link.close()
        if self.emulator is not None:
            self.emulator.stop()
            self.emulator.cleanup()
