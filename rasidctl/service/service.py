"""``rasidctl serve``: a long-running motion service that owns the drive.

The service connects to the drive (or starts the emulator) and handshakes
once, keeps the link with the drive disabled between jobs, and reconnects
when the drive comes back. Jobs arrive on the local API
(:mod:`rasidctl.service.server`, ``docs/api.md``), are checked up front and
built at their start in a worker process (:mod:`rasidctl.service.jobs`: the
event loop, where the tick runs, never plans a move), and run one at a
time, each as a :class:`rasidctl.runtime.job.Execution` on the service's
connection: the same tick, the same monitors, the same summary and exit code
as ``rasidctl run``.

Safety invariants (each tested, ``tests/service/``):

* nothing moves without an explicit ``run`` or ``queue``; a restart of the
  service replays nothing (jobs live in memory only);
* a trip (any job that ends with a non-zero code after ENABLE went out, or
  whose drive is not seen DISABLED after it), an ``estop`` or a drive fault
  latches: no job starts until ``clear_fault``, which is never automatic (a
  job's start never clears a drive fault either: it ends with exit 21), and
  the latch survives a restart (``<record-dir>/latched-fault``); a latch
  cancels the queued jobs;
* a job starts only on a drive seen DISABLED since the last job;
* one job moves at a time; queued jobs wait;
* a client that disconnects does not stop its job; ``stop`` does;
* a slow or dead subscriber never delays a tick: the tick appends rows to a
  bounded ring, a 10 ms timer sends them, and a subscriber whose socket
  buffer is full loses messages, counted.
"""

from __future__ import annotations

import asyncio
import collections
import concurrent.futures
import multiprocessing
import os
import signal
import time
from pathlib import Path

import structlog
from firmware_protocol import ClearFault, Disable, DriveState, Estop, Sensor

from rasidctl.config import load_config
from rasidctl.config.files import read_yaml_file
from rasidctl.errors import ExitCode, RasidctlError
from rasidctl.logs import get_logger
from rasidctl.runtime.connection import Emulated
from rasidctl.runtime.errors import RuntimeStop
from rasidctl.runtime.job import Execution, Outcome, Recording, RunHooks, open_recording, unstarted
from rasidctl.runtime.notify import Notifier
from rasidctl.runtime.session import FrameQueue
from rasidctl.service import rpc
from rasidctl.service.drive import DriveConnection
from rasidctl.service.jobs import ConfigBase, Job, Refused, build_job, check_job, start_worker, worker_ready
from rasidctl.service.latch import LATCH_FILE, FaultLatch
from rasidctl.service.commissioning import Commissioning, checked_params, run_on_drive
from rasidctl.service.learned import LearnedStore
from rasidctl.service.status import status_line, status_of
from rasidctl.service.notify import JobNotifier
from rasidctl.service.telemetry import TelemetryHub

#: Most jobs waiting in the queue (and most submissions being checked at once).
MAX_QUEUED = 16
#: Jobs kept in the history (the oldest finished ones are forgotten first).
MAX_HISTORY = 200
#: Between reconnection attempts while the drive is away [s].
RECONNECT_PERIOD = 1.0
#: How often the supervisor looks at the drive and pings the watchdog [s].
SUPERVISE_PERIOD = 0.1
#: An idle lockstep emulator is nudged (one DISABLE) this often while its state is unknown [s].
NUDGE_PERIOD = 0.5
#: Ticks of DISABLED without a fault that ``clear_fault`` waits for (longer than
#: the frames in flight: the link's latency is 2 ticks).
SETTLED_TICKS = 5


def _read_base(path: str | None) -> ConfigBase:
    """The configuration file, read and validated now (a ``ConfigError`` if bad)."""
    if path is None:
        return ConfigBase(None, None)
    document = read_yaml_file(path)
    load_config(path, document=document)
    return ConfigBase(str(path), document)


class MotionService:
    """The service: the drive, the queue, the history, the latch, the subscribers."""

    def __init__(self, config_path: str | None, device: str | None, emulator: Emulated | None,
                 record_dir: str | None, notifier: Notifier | None = None, record_format: str = "csv") -> None:
        self.base = _read_base(config_path)  # checked by the caller first: errors exit 2
        self.config = load_config(self.base.source, document=self.base.document)
        self.drive = DriveConnection(device, emulator)
        self.record_dir = Path(record_dir) if record_dir else None
        self.record_format = record_format
        self.latch = FaultLatch(self.record_dir / LATCH_FILE if self.record_dir else None)
        self.notifier = notifier if notifier is not None else Notifier()
        self.log = get_logger()
        self.jobs: collections.OrderedDict[int, Job] = collections.OrderedDict()
        self.queue: collections.deque[Job] = collections.deque()
        self.current: Job | None = None
        self.execution: Execution | None = None  # the running job's
        self.estops = 0
        self.checking = 0  # submissions being checked in the worker
        self.next_id = 1
        self.started = time.monotonic()
        self.stopping = False
        self.hub = TelemetryHub()
        self.learned = LearnedStore()  # the learning's estimates, carried from job to job of a move
        self.commissioning: Commissioning | None = None  # the last (or running) commissioning of the drive
        self.wakeup: asyncio.Event | None = None
        self.last_connect_error: str | None = None
        self._next_connect = 0.0
        self._next_nudge = 0.0
        self._pool: concurrent.futures.ProcessPoolExecutor | None = None

    # ----------------------------------------------------------- lifecycle

    async def run(self, serve_api) -> int:
        """Serve until SIGTERM / SIGINT: ``serve_api(self)`` starts the API server
        (returns an object with ``close()`` and ``await wait_closed()``)."""
        loop = asyncio.get_running_loop()
        self.wakeup = asyncio.Event()
        for sig in (signal.SIGTERM, signal.SIGINT):
            loop.add_signal_handler(sig, self._on_signal, sig.name)
        server = await serve_api(self)
        self.hub.start(loop)
        self._ping(loop)
        await self._try_connect()
        self.notifier.ready(self._status_line())
        self._worker().submit(worker_ready)  # the worker starts (imports) now, not at the first job
        self.log.info("service ready", api=rpc.API_VERSION, drive=self.drive.describe()["device"],
                      latched_fault=self.latch.reason)
        try:
            while not self.stopping:
                if self.commissioning is not None and self.commissioning.state == "starting" and self.current is None:
                    await self._commission()
                    continue
                job = self._next_job()
                if job is not None:
                    await self._run_job(job)
                    continue
                self.wakeup.clear()
                try:
                    await asyncio.wait_for(self.wakeup.wait(), SUPERVISE_PERIOD)
                except asyncio.TimeoutError:
                    pass
                await self._supervise()
        finally:
            self.notifier.stopping("service stopping")
            for job in list(self.queue):
                self._cancel(job, "the service stopped")
            server.close()
            await server.wait_closed()
            self.hub.close()
            self.drive.close()
            if self._pool is not None:
                self._pool.shutdown(wait=False, cancel_futures=True)
            for sig in (signal.SIGTERM, signal.SIGINT):
                loop.remove_signal_handler(sig)
        self.log.info("service stopped", jobs=len(self.jobs))
        return ExitCode.OK

    def _on_signal(self, name: str) -> None:
        self.log.info("signal", signal=name, job=self.current.id if self.current else None)
        self.stopping = True
        if self.execution is not None:
            self.execution.request_stop(name)
        self.wakeup.set()

    def _ping(self, loop) -> None:
        """WATCHDOG=1 while the event loop runs (rate-limited by the notifier to half
        the period), idle or in a job alike: a hung loop stops it and systemd
        restarts the service (the drive's own watchdog has stopped the beam)."""
        if self.stopping:
            return
        self.notifier.watchdog()
        loop.call_later(SUPERVISE_PERIOD, self._ping, loop)

    async def _supervise(self) -> None:
        """Idle: the drive's state, and reconnection while it is away."""
        drive = self.drive
        if drive.connected:
            if drive.state == DriveState.FAULT and self.latch.reason is None:
                self._latch(f"drive fault: {drive.describe()['fault_flags']}")
            elif drive.state == DriveState.ENABLED and self.current is None:
                # enabled with no job (a DISABLE that never got through): disable it, and a person looks
                drive.link.send(Disable())
                if self.latch.reason is None:
                    self._latch("the drive was ENABLED between jobs (DISABLE sent)")
            elif drive.state is None and drive.lockstep and time.monotonic() >= self._next_nudge:
                # an idle lockstep drive ticks only on an answer: one DISABLE (idempotent) shows its state
                self._next_nudge = time.monotonic() + NUDGE_PERIOD
                drive.link.send(Disable())
            return
        if drive.lost is not None and drive.link is not None:
            self.log.warning("drive lost", detail=drive.lost)
            self.hub.event("drive", {"connected": False, "detail": drive.lost})
            drive.close_link()
        if time.monotonic() >= self._next_connect:
            await self._try_connect()

    async def _try_connect(self, config=None) -> bool:
        self._next_connect = time.monotonic() + RECONNECT_PERIOD
        try:
            await self.drive.connect(config or self.config, self.config.runtime.handshake_timeout)
        except (RasidctlError, OSError) as exc:
            text = str(exc)
            if text != self.last_connect_error:  # once per change, not once a second
                self.log.warning("drive not connected", detail=text)
            self.last_connect_error = text
            self.drive.lost = text
            return False
        self.last_connect_error = None
        describe = self.drive.describe()
        self.log.info("drive connected", device=describe["device"], name=describe["name"],
                      serial=describe["serial"], protocol=describe["protocol"])
        self.hub.event("drive", {"connected": True, "device": describe["device"]})
        self.notifier.status(self._status_line())
        return True

    # ---------------------------------------------------------------- jobs

    def _worker(self) -> concurrent.futures.ProcessPoolExecutor:
        if self._pool is None:
            self._pool = concurrent.futures.ProcessPoolExecutor(
                1, mp_context=multiprocessing.get_context("spawn"), initializer=start_worker,
                initargs=(os.getpid(),))
        return self._pool

    async def _in_worker(self, function, *args):
        """``function(*args)`` in the worker process; a dead worker is replaced (refused: -32603)."""
        loop = asyncio.get_running_loop()
        try:
            return await loop.run_in_executor(self._worker(), function, *args)
        except concurrent.futures.process.BrokenProcessPool:
            self._pool = None
            return Refused(rpc.INTERNAL_ERROR, "internal error: the job checker died (it is restarted)")

    # ---------------------------------------------------------- commission

    def commissioning_now(self) -> bool:
        return self.commissioning is not None and self.commissioning.state in ("starting", "running")

    def commission(self, params: dict) -> dict:
        """``commission``: the drive given to ``rasidctl commission`` (refused while a job runs,
        waits or is checked, with a fault latched, without a drive, or while one commissions)."""
        args = checked_params(params)
        refusal = self._refusal(True)
        if refusal is None and self.checking:
            refusal = rpc.RpcError(rpc.REFUSED, "refused: a job is being checked; commission when it is queued "
                                                "and done")
        if refusal is None and self.commissioning_now():
            refusal = rpc.RpcError(rpc.REFUSED, "refused: the drive is being commissioned already")
        if refusal is not None:
            raise refusal
        self.commissioning = Commissioning(args)
        self.log.info("commission requested", **args)
        self.hub.event("commission", {"state": "starting", "params": args})
        self.wakeup.set()
        return {"commission": "starting", "params": args}

    async def _commission(self) -> None:
        """The child on the drive, from start to end: the drive released (a device) and taken back."""
        commissioning = self.commissioning
        device = self.drive.configured_device
        if device is not None:
            self.drive.close_link()  # (the child opens the tty; the service waits, not reconnecting)
        self.notifier.status("commissioning the drive")

        def line(text: str) -> None:
            self.log.info("commission", line=text)
            self.hub.event("commission", {"state": "running", "line": text})

        await run_on_drive(commissioning, self.base.source, device, self.drive.emulated, self.record_dir, line)
        described = commissioning.describe()
        self.log.info("commission end", state=commissioning.state, exit_code=commissioning.exit_code,
                      chosen=described["chosen"])
        self.hub.event("commission", {key: described[key] for key in ("state", "exit_code", "chosen")})
        if device is not None:
            self.drive.lost = "given back after commissioning"
            await self._try_connect()
        self.notifier.status(self._status_line())

    def _next_job(self) -> Job | None:
        drive = self.drive
        if (self.current is not None or not self.queue or self.latch.reason is not None or not drive.connected
                or drive.state != DriveState.DISABLED):
            return None  # (a drive fault latches at the next supervision, never cleared by a start)
        return self.queue.popleft()

    async def _run_job(self, job: Job) -> None:
        """One job, built in the worker, run on the service's drive, finished (under its id in the log)."""
        self.current = job
        job.state, job.started = "running", time.time()
        self.hub.event("job", {"job": job.id, "state": "running"})
        with structlog.contextvars.bound_contextvars(job=job.id):
            try:
                outcome = await self._job_outcome(job)
            finally:
                enabled = self.execution is not None and self.execution.enable_sent
                self.execution = None
                self.current = None
                self.hub.flush()  # the job's last rows go out under its id
            self._finish(job, outcome, enabled)

    async def _job_outcome(self, job: Job) -> Outcome:
        """The job's outcome: ended before its start (an estop or a stop while it was built, a
        refusal, no drive) or its run's (:class:`rasidctl.runtime.job.Execution`)."""
        extra = {"job": job.id}
        estops = self.estops
        try:
            built = await self._in_worker(build_job, job.request, self.base, self.drive.configured_device is None)
            if self.estops != estops:  # while it was being built: it never starts
                return unstarted(ExitCode.DRIVE_FAULT, "estop: estop request before the start; nothing moved", extra)
            if job.stop_requested:
                return unstarted(ExitCode.OK, "stopped by stop request before the start; nothing moved", extra)
            if isinstance(built, Refused):
                data = built.data if isinstance(built.data, dict) else {}
                code = data.get("exit_code", ExitCode.INTERNAL if built.code == rpc.INTERNAL_ERROR else ExitCode.USAGE)
                return unstarted(code, f"refused at the start: {built.message}", extra)
            planned = self.learned.start(built.planned)  # (where the last job of its move left its learning)
            config = planned.config
            if self.drive.emulator_gains_differ((config.pd.kp, config.pd.kd)):
                # the emulated drive set up for this law's gains, as a standalone run does
                await self._try_connect(config)
                await self._await_disabled()
            if not self.drive.connected:
                return unstarted(ExitCode.EMULATOR, f"emulator: the drive is not connected ({self.drive.lost}); "
                                 "nothing moved", extra)
            tap = self.hub.tap(job.id, config.actuator.force_limit)  # (a new tip-error array for the job)
            hooks = RunHooks(notifier=JobNotifier(self.notifier, job.id), handle_signals=False,
                             clear_faults=False, tap=tap, estimate_scores=self.hub.scores,
                             on_learning=lambda update: self.hub.event("learning", {
                                 "job": job.id, "cycle": update["cycle"], "correction_N": update["theta_N"],
                                 "state": update["state"]}))
            # (a recording is closed by Execution if it cannot be built, with the summary written)
            self.execution = Execution(planned, self.drive, self._recording(job, planned), hooks, extra)
            outcome = await self.execution.run()  # (never raises)
            self.learned.keep(planned, outcome.summary)
            return outcome
        except Exception as exc:  # noqa: BLE001 - a bug before the run: the job fails, nothing moved
            self.log.error("internal error in a job", detail=f"{type(exc).__name__}: {exc}")
            return unstarted(ExitCode.INTERNAL, f"internal error: {type(exc).__name__}: {exc}", extra)

    async def _await_disabled(self, timeout: float = 3.0) -> None:
        deadline = time.monotonic() + timeout
        while self.drive.connected and self.drive.state != DriveState.DISABLED and time.monotonic() < deadline:
            await self._supervise()
            await asyncio.sleep(0.02)

    def _finish(self, job: Job, outcome: Outcome, enabled: bool) -> None:
        """The job's history entry and event, the drive watched again, a trip latched."""
        job.summary, job.exit_code, job.record = outcome.summary, outcome.code, outcome.record
        job.exit_reason = outcome.summary.get("exit_reason")
        job.state, job.ended = ("done" if outcome.code == ExitCode.OK else "failed"), time.time()
        self.hub.event("job", {"job": job.id, "state": job.state, "exit_code": job.exit_code,
                               "exit_reason": job.exit_reason})
        drive = self.drive
        link = drive.link
        if link is not None and link.lost_reason is not None:
            drive.lost = link.lost_reason
        elif link is not None and link.is_open:
            drive.state = None  # until a SENSOR frame after the job says what the drive is now
            drive.watch()
        if outcome.code != ExitCode.OK and enabled:
            self._latch(f"job {job.id}: {job.exit_reason}")
        self.notifier.status(self._status_line())

    def _recording(self, job: Job, planned) -> Recording | None:
        """The job's recorder and summary file in ``--record-dir`` (or nothing: none asked
        for, or its files cannot be created — the job runs unrecorded, said in the log)."""
        if self.record_dir is None or job.request.get("record") is False:
            return None
        stamp = f"job{job.id}-" + time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
        try:
            return open_recording(planned, record_dir=str(self.record_dir),
                                  fmt=job.request.get("record_format") or self.record_format, stamp=stamp)
        except RasidctlError as exc:
            self.log.warning("job not recorded", detail=str(exc))
            return None

    # --------------------------------------------------------------- latch

    def _latch(self, reason: str) -> None:
        problem = self.latch.set(reason)
        self.log.error("fault latched", detail=reason)
        self.hub.event("fault", {"latched": reason})
        if problem is not None:
            self.log.warning("latch not kept on disk", path=str(self.latch.path), detail=problem)
        for job in list(self.queue):
            self._cancel(job, f"cancelled: {reason}")

    def _cancel(self, job: Job, reason: str) -> None:
        if job in self.queue:
            self.queue.remove(job)
        job.state, job.ended, job.exit_reason = "cancelled", time.time(), reason
        self.hub.event("job", {"job": job.id, "state": "cancelled", "exit_reason": reason})

    def _status_line(self) -> str:
        return status_line(self)

    # ------------------------------------------------------------- methods

    def _refusal(self, now: bool) -> rpc.RpcError | None:
        if self.stopping:
            return rpc.RpcError(rpc.REFUSED, "refused: the service is stopping")
        if self.latch.reason is not None:
            return rpc.RpcError(rpc.FAULT_LATCHED, f"refused: fault latched ({self.latch.reason}); clear_fault first")
        if self.commissioning_now():
            return rpc.RpcError(rpc.REFUSED, "refused: the drive is being commissioned (stop ends it)")
        if now and (self.current is not None or self.queue):
            busy = self.current.id if self.current is not None else self.queue[0].id
            return rpc.RpcError(rpc.REFUSED, f"refused: job {busy} is running or waiting; use queue to wait")
        if now and not self.drive.connected:
            return rpc.RpcError(rpc.NO_DRIVE, f"refused: the drive is not connected ({self.drive.lost})")
        if len(self.queue) + self.checking >= MAX_QUEUED:
            return rpc.RpcError(rpc.REFUSED, f"refused: {MAX_QUEUED} jobs are waiting already")
        return None

    async def submit(self, params: dict, now: bool) -> dict:
        """``run`` (``now``: refused unless the service could start it at once) and ``queue``."""
        refusal = self._refusal(now)
        if refusal is not None:
            raise refusal
        self.checking += 1
        latches = self.latch.count
        try:
            device_ack = self.drive.ack if self.drive.configured_device is not None else None
            checked = await self._in_worker(check_job, params, self.base, self.drive.configured_device is None,
                                            device_ack)
        finally:
            self.checking -= 1
        if isinstance(checked, Refused):
            raise rpc.RpcError(checked.code, checked.message, checked.data)
        refusal = self._refusal(now)  # what changed while the worker checked
        if refusal is None and self.latch.count != latches:
            refusal = rpc.RpcError(rpc.FAULT_LATCHED, "refused: a fault latched while the job was checked")
        if refusal is not None:
            raise refusal
        job = Job(self.next_id, checked.request, checked.controller, checked.trajectory_name, checked.duration)
        self.next_id += 1
        self.jobs[job.id] = job
        self._forget_old_jobs()
        self.queue.append(job)
        self.log.info("job queued", job=job.id, controller=job.controller, trajectory=job.trajectory_name)
        self.hub.event("job", {"job": job.id, "state": "queued"})
        self.wakeup.set()
        return {"job": job.id, "state": job.state, "position": len(self.queue)}

    def _forget_old_jobs(self) -> None:
        excess = len(self.jobs) - MAX_HISTORY
        if excess <= 0:
            return
        for job_id in [j.id for j in self.jobs.values() if j.state not in ("queued", "running")][:excess]:
            del self.jobs[job_id]

    def stop(self, params: dict) -> dict:
        """The controlled stop of the running job, or a queued job taken off the queue."""
        args = rpc.take(params, {"job": ((int,), None)})
        wanted = args["job"]
        if wanted is None and self.commissioning_now():  # the commissioning's run makes its controlled stop
            self.commissioning.stop()
            return {"job": None, "state": "stopping", "commission": "stopping"}
        if wanted is not None and wanted not in self.jobs:
            raise rpc.RpcError(rpc.NOT_FOUND, f"no job {wanted}")
        if wanted is not None and self.jobs[wanted].state == "queued":
            self._cancel(self.jobs[wanted], "cancelled by stop")
            return {"job": wanted, "state": "cancelled"}
        if self.current is None or (wanted is not None and wanted != self.current.id):
            return {"job": None, "state": "nothing running"}
        if self.execution is not None:
            self.execution.request_stop("stop request")
        else:  # still being built: it ends before it enables anything
            self.current.stop_requested = True
        return {"job": self.current.id, "state": "stopping"}

    def estop(self) -> dict:
        """ESTOP to the drive at once (always honoured; the drive latches a fault), the job
        ended at whatever stage it is (exit 21), the service's fault latched."""
        self.estops += 1
        sent = False
        if self.drive.link is not None and self.drive.link.is_open:
            sent = self.drive.link.send(Estop())
        job = self.current.id if self.current is not None else None
        if self.execution is not None:
            self.execution.abort(RuntimeStop("estop", ExitCode.DRIVE_FAULT, "estop request"))
        if self.commissioning_now():  # the child holds the drive: killed, the drive's watchdog stops it
            self.commissioning.kill()
        self._latch("estop request")
        return {"sent": bool(sent), "job": job}

    async def clear_fault(self) -> dict:
        """Clear the latch and the drive's latched fault (refused while a job runs)."""
        if self.current is not None:
            raise rpc.RpcError(rpc.REFUSED, f"refused: job {self.current.id} is running")
        latches, estops = self.latch.count, self.estops
        drive = self.drive
        cleared_drive = None
        if drive.connected:
            # always: the state known here may be older than an estop still on its way
            cleared_drive = await self._clear_drive_fault(estops)
        if self.latch.count != latches or self.estops != estops:
            raise rpc.RpcError(rpc.REFUSED, f"refused: a new fault latched while clearing ({self.latch.reason})")
        was = self.latch.clear()
        self.log.info("fault cleared", was=was, drive_cleared=cleared_drive)
        self.hub.event("fault", {"latched": None, "cleared": was})
        self.wakeup.set()
        self.notifier.status(self._status_line())
        return {"cleared": was, "drive_state": drive.describe()["state"]}

    async def _clear_drive_fault(self, estops: int, timeout: float = 3.0) -> bool:
        """CLEAR_FAULT until the drive's SENSOR frames say DISABLED with no fault for
        :data:`SETTLED_TICKS` ticks after the first answer (``True``), or ``timeout``
        (an ESTOP's stop may still be running: up to ``stop_hold_max``), or an estop.
        Frames already on their way when CLEAR_FAULT (or an ESTOP just before) went
        out show the old state: only a run of ticks after it counts. The drive stays
        disabled either way."""
        drive, loop = self.drive, asyncio.get_running_loop()
        frames = FrameQueue()
        drive.link.route(frames.on_frame, frames.on_lost)
        deadline = loop.time() + timeout
        since = None  # the first tick of the current run of clean frames
        try:
            drive.link.send(ClearFault(session=drive.ack.session))
            while loop.time() < deadline and self.estops == estops:
                try:
                    message = await frames.next(max(deadline - loop.time(), 0.0))
                except (asyncio.TimeoutError, RuntimeStop):
                    return False
                if type(message) is not Sensor:
                    continue
                drive.state, drive.fault_flags = message.state, message.fault_flags
                if message.state == DriveState.DISABLED and not message.fault_flags:
                    since = message.tick if since is None else since
                    if (message.tick - since) & 0xFFFFFFFF >= SETTLED_TICKS:
                        return True
                else:
                    since = None
                if self.estops == estops:  # again; and an answer a lockstep drive ticks on
                    drive.link.send(ClearFault(session=drive.ack.session))
            return False
        finally:
            if drive.link is not None and drive.link.is_open:
                drive.watch()

    def reload(self, params: dict) -> dict:
        """A new configuration file (default: the same path), validated, between jobs only."""
        args = rpc.take(params, {"config": ((str,), None)})
        if self.current is not None or self.queue or self.checking:
            raise rpc.RpcError(rpc.REFUSED, "refused: a job is running or waiting; reload between jobs")
        path = args["config"] if args["config"] is not None else self.base.source
        try:
            base = _read_base(path)
            config = load_config(base.source, document=base.document)
        except RasidctlError as exc:
            raise rpc.RpcError(rpc.INVALID_PARAMS, f"invalid configuration: {exc}") from None
        self.base, self.config = base, config
        self.log.info("configuration reloaded", path=path)
        return {"reloaded": path}

    def status(self) -> dict:
        return status_of(self)

    def history(self, params: dict) -> dict:
        args = rpc.take(params, {"job": ((int,), None), "limit": ((int,), 50)})
        if args["job"] is not None:
            job = self.jobs.get(args["job"])
            if job is None:
                raise rpc.RpcError(rpc.NOT_FOUND, f"no job {args['job']}")
            return {"jobs": [job.describe(with_summary=True)]}
        limit = max(1, min(int(args["limit"]), MAX_HISTORY))
        return {"jobs": [job.describe() for job in list(self.jobs.values())[-limit:]]}
