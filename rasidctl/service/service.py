"""``rasidctl serve``: a long-running motion service that owns the drive.

The service connects to the drive (or starts the emulator) and handshakes
once, keeps the link with the drive disabled between jobs, and reconnects
when the drive comes back. Jobs arrive on the local API
(:mod:`rasidctl.service.server`, ``docs/api.md``), are checked up front
(:func:`rasidctl.service.jobs.prepare_job`) and run one at a time, each as a
:class:`rasidctl.runtime.daemon.Daemon` run on the service's connection: the
same tick, the same monitors, the same summary and exit code as
``rasidctl run``.

Safety invariants (each tested, ``tests/service/``):

* nothing moves without an explicit ``run`` or ``queue``; a restart of the
  service replays nothing (jobs live in memory only);
* a trip (any job that ends with a non-zero code after ENABLE went out), an
  ``estop`` or a drive fault latches: no job starts until ``clear_fault``,
  which is never automatic; a latch cancels the queued jobs;
* one job moves at a time; queued jobs wait;
* a client that disconnects does not stop its job; ``stop`` does;
* a slow or dead subscriber never delays a tick: the tick appends rows to a
  bounded ring, a 10 ms timer sends them, and a subscriber whose socket
  buffer is full loses messages, counted.
"""

from __future__ import annotations

import asyncio
import collections
import os
import signal
import time
from pathlib import Path

import numpy as np
from firmware_protocol import ClearFault, DriveState, Estop, Sensor

from rasidctl import __version__
from rasidctl.config import config_to_dict, load_config
from rasidctl.errors import ExitCode, RasidctlError
from rasidctl.logs import get_logger, log_run_end
from rasidctl.runtime.daemon import Daemon, RunOptions, summary_defaults
from rasidctl.runtime.errors import RuntimeStop
from rasidctl.runtime.framelog import metadata as frame_log_metadata
from rasidctl.runtime.notify import Notifier
from rasidctl.runtime.session import FrameQueue
from rasidctl.safe_files import claim_run_files, write_and_close
from rasidctl.service import rpc
from rasidctl.service.drive import DriveConnection
from rasidctl.service.jobs import Job, prepare_job
from rasidctl.service.telemetry import TelemetryHub
from rasidctl.sim.metrics import tip_scores

#: Most jobs waiting in the queue.
MAX_QUEUED = 16
#: Jobs kept in the history (the oldest are forgotten first).
MAX_HISTORY = 200
#: Between reconnection attempts while the drive is away [s].
RECONNECT_PERIOD = 1.0
#: How often the supervisor looks at the drive and pings the watchdog [s].
SUPERVISE_PERIOD = 0.1


class JobNotifier:
    """A job's notifications inside the service: its status as ``STATUS=``, nothing else.

    A job's READY=1 and STOPPING=1 would tell systemd the *service* is ready
    or stopping; the service sends those itself, and its own watchdog (from a
    timer of the event loop, in a job too).
    """

    def __init__(self, notifier: Notifier, job_id: int) -> None:
        self.notifier, self.prefix = notifier, f"job {job_id}: "

    def status(self, text: str) -> None:
        self.notifier.status(self.prefix + text)

    def ready(self, status: str | None = None) -> None:
        if status:
            self.status(status)

    def stopping(self, status: str | None = None) -> None:
        if status:
            self.status(status)

    def watchdog(self) -> None:
        pass

    def barrier(self, timeout: float = 1.0) -> bool:
        return True


class MotionService:
    """The service: the drive, the queue, the history, the latch, the subscribers."""

    def __init__(self, config_path: str | None, device: str | None, emulator: dict | None,
                 record_dir: str | None, notifier: Notifier | None = None) -> None:
        self.config_path = config_path
        self.config = load_config(config_path)  # checked by the caller first: errors exit 2
        self.drive = DriveConnection(device, emulator)
        self.record_dir = Path(record_dir) if record_dir else None
        self.notifier = notifier if notifier is not None else Notifier()
        self.log = get_logger()
        self.jobs: collections.OrderedDict[int, Job] = collections.OrderedDict()
        self.queue: collections.deque[Job] = collections.deque()
        self.current: Job | None = None
        self.daemon: Daemon | None = None
        self.latched: str | None = None
        self.next_id = 1
        self.started = time.monotonic()
        self.stopping = False
        self.hub = TelemetryHub()
        self.wakeup: asyncio.Event | None = None
        self.last_connect_error: str | None = None
        self._next_connect = 0.0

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
        self.log.info("service ready", api=rpc.API_VERSION, drive=self.drive.describe()["device"])
        try:
            while not self.stopping:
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
            for sig in (signal.SIGTERM, signal.SIGINT):
                loop.remove_signal_handler(sig)
        self.log.info("service stopped", jobs=len(self.jobs))
        return ExitCode.OK

    def _on_signal(self, name: str) -> None:
        self.log.info("signal", signal=name, job=self.current.id if self.current else None)
        self.stopping = True
        if self.daemon is not None:
            self.daemon.request_stop(name)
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
            if drive.state == DriveState.FAULT and self.latched is None:
                self._latch(f"drive fault: {drive.describe()['fault_flags']}")
            return
        if drive.lost is not None and drive.link is not None:
            self.log.warning("drive lost", detail=drive.lost)
            self.hub.event("drive", {"connected": False, "detail": drive.lost})
            drive.close_link()
        if time.monotonic() >= self._next_connect:
            await self._try_connect()

    async def _try_connect(self) -> None:
        self._next_connect = time.monotonic() + RECONNECT_PERIOD
        try:
            await self.drive.connect(self.config, self.config.runtime.handshake_timeout)
        except (RasidctlError, OSError) as exc:
            text = str(exc)
            if text != self.last_connect_error:  # once per change, not once a second
                self.log.warning("drive not connected", detail=text)
            self.last_connect_error = text
            self.drive.lost = text
            return
        self.last_connect_error = None
        describe = self.drive.describe()
        self.log.info("drive connected", device=describe["device"], name=describe["name"],
                      serial=describe["serial"], protocol=describe["protocol"])
        self.hub.event("drive", {"connected": True, "device": describe["device"]})
        self.notifier.status(self._status_line())

    # ---------------------------------------------------------------- jobs

    def _next_job(self) -> Job | None:
        if (self.current is not None or not self.queue or self.latched is not None or not self.drive.connected
                or self.drive.state == DriveState.FAULT):
            return None  # (a drive fault latches at the next supervision, never cleared by a start)
        return self.queue.popleft()

    async def _run_job(self, job: Job) -> None:
        self.current = job
        job.state, job.started = "running", time.time()
        self.hub.event("job", {"job": job.id, "state": "running"})
        recorder, json_fd, json_path = self._recording(job)
        tap = self.hub.tap(job.id)
        options = RunOptions(config=job.config, law=job.law, trajectory_name=job.trajectory_name,
                             recorder=recorder, motion=job.motion, notifier=JobNotifier(self.notifier, job.id),
                             connection=self.drive, handle_signals=False, tap=tap)
        daemon = self.daemon = Daemon(options)
        try:
            result = await daemon.run()
            code, summary = result.code, summary_defaults(result.summary)
        except Exception as exc:  # noqa: BLE001 - a bug: the job fails, the service stays
            code = ExitCode.INTERNAL
            summary = summary_defaults({"exit_reason": f"internal error: {type(exc).__name__}: {exc}",
                                        "exit_code": code})
            self.log.error("internal error in a job", job=job.id, detail=summary["exit_reason"])
        finally:
            self.daemon = None
            self.current = None
        if recorder is not None:
            recorder.close()
            summary["record"] = str(recorder.path)
            job.record = str(recorder.path)
        summary["job"] = job.id
        if summary.get("tip_mse_mm2") is None and len(self.hub.tip_errors):
            # no ground truth on a drive: scored on the estimate, exactly as replay scores the frame log
            errors = np.frombuffer(self.hub.tip_errors, dtype=float)
            summary.update(tip_scores(errors), scored_on="estimate", scored_ticks=len(errors))
        if json_fd is not None:
            failed = write_and_close(json_fd, rpc.encode(summary))
            if failed:
                self.log.warning("summary not written", path=str(json_path), detail=failed)
        job.summary, job.exit_code = summary, int(code)
        job.exit_reason = summary.get("exit_reason")
        job.state, job.ended = ("done" if code == ExitCode.OK else "failed"), time.time()
        log_run_end(self.log, summary, job=job.id)
        self.hub.event("job", {"job": job.id, "state": job.state, "exit_code": job.exit_code,
                               "exit_reason": job.exit_reason})
        if code != ExitCode.OK and daemon.enable_sent:
            self._latch(f"job {job.id}: {job.exit_reason}")
        link = self.drive.link
        if link is not None and link.lost_reason is not None:
            self.drive.lost = link.lost_reason
        elif link is not None and link.is_open:
            self.drive.watch()
        self.notifier.status(self._status_line())

    def _recording(self, job: Job):
        """The job's recorder and summary file in ``--record-dir`` (or nothing)."""
        want = job.request.get("record")
        if self.record_dir is None or want is False:
            return None, None, None
        from rasidctl.runtime.telemetry import Recorder

        stamp = f"job{job.id}-" + time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
        try:
            (csv_path, csv_fd), (json_path, json_fd), (frames_path, frames_fd) = claim_run_files(
                self.record_dir, stamp)
        except RasidctlError as exc:
            self.log.warning("job not recorded", job=job.id, detail=str(exc))
            return None, None, None
        meta = frame_log_metadata(__version__, job.law.name, job.request["trajectory"], job.request["cycles"],
                                  config_to_dict(job.config))
        return Recorder(csv_path, csv_fd, frames=(frames_path, frames_fd, meta)), json_fd, json_path

    def _latch(self, reason: str) -> None:
        self.latched = reason
        self.log.error("fault latched", detail=reason)
        self.hub.event("fault", {"latched": reason})
        for job in list(self.queue):
            self._cancel(job, f"cancelled: {reason}")

    def _cancel(self, job: Job, reason: str) -> None:
        if job in self.queue:
            self.queue.remove(job)
        job.state, job.ended, job.exit_reason = "cancelled", time.time(), reason
        self.hub.event("job", {"job": job.id, "state": "cancelled", "exit_reason": reason})

    def _status_line(self) -> str:
        if self.current is not None:
            return f"job {self.current.id} running"
        if self.latched:
            return f"fault latched: {self.latched} (clear_fault to go on)"
        if not self.drive.connected:
            return f"waiting for the drive: {self.drive.lost}"
        return f"idle, drive {self.drive.describe()['name']} connected, disabled"

    # ------------------------------------------------------------- methods

    def submit(self, params: dict, now: bool) -> dict:
        """``run`` (``now``: refused unless the service could start it at once) and ``queue``."""
        if self.stopping:
            raise rpc.RpcError(rpc.REFUSED, "refused: the service is stopping")
        if self.latched is not None:
            raise rpc.RpcError(rpc.FAULT_LATCHED, f"refused: fault latched ({self.latched}); clear_fault first")
        if now and (self.current is not None or self.queue):
            busy = self.current.id if self.current is not None else self.queue[0].id
            raise rpc.RpcError(rpc.REFUSED, f"refused: job {busy} is running or waiting; use queue to wait")
        if now and not self.drive.connected:
            raise rpc.RpcError(rpc.NO_DRIVE, f"refused: the drive is not connected ({self.drive.lost})")
        if len(self.queue) >= MAX_QUEUED:
            raise rpc.RpcError(rpc.REFUSED, f"refused: {MAX_QUEUED} jobs are waiting already")
        job = prepare_job(self.next_id, params, self.config_path, self.drive.configured_device is None)
        self.next_id += 1
        self.jobs[job.id] = job
        while len(self.jobs) > MAX_HISTORY:
            oldest = next(iter(self.jobs.values()))
            if oldest.state in ("queued", "running"):
                break
            self.jobs.popitem(last=False)
        self.queue.append(job)
        self.log.info("job queued", job=job.id, controller=job.law.name, trajectory=job.trajectory_name)
        self.hub.event("job", {"job": job.id, "state": "queued"})
        self.wakeup.set()
        return {"job": job.id, "state": job.state, "position": len(self.queue)}

    def stop(self, params: dict) -> dict:
        """The controlled stop of the running job, or a queued job taken off the queue."""
        args = rpc.take(params, {"job": ((int,), None)})
        wanted = args["job"]
        if wanted is not None and wanted not in self.jobs:
            raise rpc.RpcError(rpc.NOT_FOUND, f"no job {wanted}")
        if wanted is not None and self.jobs[wanted].state == "queued":
            self._cancel(self.jobs[wanted], "cancelled by stop")
            return {"job": wanted, "state": "cancelled"}
        if self.current is None or (wanted is not None and wanted != self.current.id):
            return {"job": None, "state": "nothing running"}
        self.daemon.request_stop("stop request")
        return {"job": self.current.id, "state": "stopping"}

    def estop(self) -> dict:
        """ESTOP to the drive at once (always honoured; the drive latches a fault), the job ended."""
        sent = False
        if self.drive.link is not None and self.drive.link.is_open:
            sent = self.drive.link.send(Estop())
        job = self.current.id if self.current is not None else None
        if self.daemon is not None and self.daemon.control is not None and self.daemon.control.started:
            self.daemon.control.trip_now(RuntimeStop("estop", ExitCode.DRIVE_FAULT, "estop request"),
                                         can_command=False)
        elif self.daemon is not None:
            self.daemon.request_stop("estop request")
        self._latch("estop request")
        return {"sent": bool(sent), "job": job}

    async def clear_fault(self) -> dict:
        """Clear the latch and the drive's latched fault (refused while a job runs)."""
        if self.current is not None:
            raise rpc.RpcError(rpc.REFUSED, f"refused: job {self.current.id} is running")
        drive = self.drive
        cleared_drive = None
        if drive.connected and drive.state == DriveState.FAULT:
            cleared_drive = await self._clear_drive_fault()
        was, self.latched = self.latched, None
        self.log.info("fault cleared", was=was, drive_cleared=cleared_drive)
        self.hub.event("fault", {"latched": None, "cleared": was})
        self.wakeup.set()
        self.notifier.status(self._status_line())
        return {"cleared": was, "drive_state": drive.describe()["state"]}

    async def _clear_drive_fault(self, timeout: float = 1.0) -> bool:
        """CLEAR_FAULT until a SENSOR frame says the drive left FAULT (``True``), or
        ``timeout``; the drive stays disabled either way."""
        drive, loop = self.drive, asyncio.get_running_loop()
        frames = FrameQueue()
        drive.link.route(frames.on_frame, frames.on_lost)
        deadline = loop.time() + timeout
        try:
            drive.link.send(ClearFault(session=drive.ack.session))
            while loop.time() < deadline:
                try:
                    message = await frames.next(max(deadline - loop.time(), 0.0))
                except (asyncio.TimeoutError, RuntimeStop):
                    return False
                if type(message) is Sensor:
                    drive.state, drive.fault_flags = message.state, message.fault_flags
                    if message.state != DriveState.FAULT:
                        return True
                    drive.link.send(ClearFault(session=drive.ack.session))  # a lockstep drive ticks on answers
            return False
        finally:
            if drive.link is not None and drive.link.is_open:
                drive.watch()

    def reload(self, params: dict) -> dict:
        """A new configuration file (default: the same path), validated, between jobs only."""
        args = rpc.take(params, {"config": ((str,), None)})
        if self.current is not None or self.queue:
            raise rpc.RpcError(rpc.REFUSED, "refused: a job is running or waiting; reload between jobs")
        path = args["config"] if args["config"] is not None else self.config_path
        try:
            config = load_config(path)
        except RasidctlError as exc:
            raise rpc.RpcError(rpc.INVALID_PARAMS, f"invalid configuration: {exc}") from None
        self.config, self.config_path = config, path
        self.log.info("configuration reloaded", path=path)
        return {"reloaded": path}

    def status(self) -> dict:
        current = self.current
        control = self.daemon.control if self.daemon is not None else None
        return {
            "api": rpc.API_VERSION,
            "version": __version__,
            "pid": os.getpid(),
            "uptime_s": round(time.monotonic() - self.started, 3),
            "state": ("running" if current is not None else "fault" if self.latched
                      else "disconnected" if not self.drive.connected else "idle"),
            "latched_fault": self.latched,
            "job": current.describe() if current is not None else None,
            "phase": control.phase.value if control is not None else None,
            "queue": [job.id for job in self.queue],
            "drive": self.drive.describe(),
            "tick": self.hub.latest(),
            "timing": self.daemon.last_stats if self.daemon is not None else None,
            "subscribers": self.hub.describe(),
        }

    def history(self, params: dict) -> dict:
        args = rpc.take(params, {"job": ((int,), None), "limit": ((int,), 50)})
        if args["job"] is not None:
            job = self.jobs.get(args["job"])
            if job is None:
                raise rpc.RpcError(rpc.NOT_FOUND, f"no job {args['job']}")
            return {"jobs": [job.describe(with_summary=True)]}
        limit = max(1, min(int(args["limit"]), MAX_HISTORY))
        return {"jobs": [job.describe() for job in list(self.jobs.values())[-limit:]]}
