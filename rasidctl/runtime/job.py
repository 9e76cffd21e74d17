"""One job, from its request to its outcome: the one runner of ``run``, the service, ``identify`` and ``check-config``.

:func:`plan_job` does everything that needs no drive — the trajectory with its
bounds, the law's design, the model-based motion and its check relative to the
start (and, for a drive whose constants are known, their check) — and returns a
:class:`PlannedJob`, or raises the refusal with its exit code before anything
connects. :func:`open_recording` claims a job's files (exclusively, before
anything moves). :class:`Execution` runs a planned job on a connection
(:mod:`rasidctl.runtime.connection`) through the daemon
(:class:`rasidctl.runtime.daemon.Daemon`) and makes its :class:`Outcome`: the
summary (scored on the emulator's truth, or on the estimate), its JSON file
and the final ``run end`` line; :func:`execute` is the same for a process of
its own (``rasidctl run``), with the last systemd notification.
"""

from __future__ import annotations

import asyncio
import dataclasses
import math
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, NamedTuple, Protocol


from rasidctl import __version__
from rasidctl.config import Config, config_to_dict
from rasidctl.errors import ExitCode, InputError, RasidctlError
from rasidctl.files.writing import write_and_close
from rasidctl.logs import get_logger, log_run_end
from rasidctl.method.laws import Law, build_law
from rasidctl.method.learning import Learned, LearningPlan
from rasidctl.method.motion_check import MotionReport, check_motion, model_reference
from rasidctl.method.reference import Reference
from rasidctl.method.trajectory import Trajectory, resolve
from rasidctl.output.plain import strict_json
from rasidctl.runtime.connection import Connection, Emulated
from rasidctl.runtime.emulator import with_embedded_link_timeout
from rasidctl.runtime.estimate_scores import EstimateScores
from rasidctl.runtime.framelog import metadata
from rasidctl.sim.responses import learning_plan


@dataclass(frozen=True)
class PlannedJob:
    """A job checked and planned: what the daemon needs before it connects.

    Attributes
    ----------
    config : Config
        The run's effective configuration (with the embedded emulator's link timeout).
    law : Law
        The designed law and its reference.
    trajectory : Trajectory
        The planned trajectory (bounded).
    motion : Reference
        The model-based motion the daemon checks against the drive's absolute travel
        before ENABLE (checked relative to the start already).
    trajectory_text : str
        The trajectory as given (a preset, ``<N>mm``, a CSV path): what a replay resolves.
    cycles : int or None
        The cycles asked for.
    report : MotionReport or None
        What the motion needs (:func:`rasidctl.method.motion_check.check_motion`'s report).
    learning : LearningPlan or None
        The run's learning across cycles (``control.learning``; :func:`rasidctl.sim.responses.learning_plan`).
    learned : Learned or None
        Where an earlier run of the same move left the learning (the service sets it); the frame
        log's metadata records it, so that a replay starts there too.
    """

    config: Config
    law: Law
    trajectory: Trajectory
    motion: Reference
    trajectory_text: str
    cycles: int | None = None
    report: MotionReport | None = None
    learning: LearningPlan | None = None
    learned: Learned | None = None

    def metadata(self) -> dict:
        """The frame log's metadata line (:func:`rasidctl.runtime.framelog.metadata`)."""
        meta = metadata(__version__, self.law.name, self.trajectory_text, self.cycles, config_to_dict(self.config))
        if self.learned is not None and self.learning is not None:
            meta["learned"] = self.learned.as_dict()
        return meta


def plan_job(config: Config, trajectory: str | Trajectory, controller: str, *, cycles: int | None = None,
             embedded: bool = False, max_duration: float | None = None, drive=None,
             motion: Reference | None = None, trajectory_text: str | None = None) -> PlannedJob:
    """Check and plan a job; nothing connects, nothing moves.

    Parameters
    ----------
    config : Config
        The configuration as loaded (defaults, the law's tuned values, the file, the flags).
    trajectory : str or Trajectory
        A preset, ``<N>mm`` or a CSV file (resolved with its bounds), or a planned trajectory.
    controller : str
        The law (:data:`rasidctl.method.laws.LAWS`).
    cycles : int, optional
        Cycles of the trajectory (a preset or ``<N>mm``).
    embedded : bool
        The drive is the built-in emulator (its link timeout: :func:`with_embedded_link_timeout`).
    max_duration : float, optional
        The longest move a job may take [s] (the service's bound).
    drive : firmware_protocol.HelloAck, optional
        A drive's announced constants, checked against the configuration now (exit 12).
    motion : Reference, optional
        The motion to check (an identification experiment's predicted one); by default the
        model-based reference of the law's commanded trajectory.
    trajectory_text : str, optional
        The trajectory as given, for the frame log (default: ``trajectory`` if it is text).

    Raises
    ------
    RasidctlError
        A refusal with its exit code: a trajectory beyond its bounds or too long (2), a design
        that cannot be done (3), a motion that breaks a limit (2), a drive that differs (12).
    """
    if cycles is not None and cycles < 1:
        raise InputError("--cycles must be >= 1")
    if embedded:
        config = with_embedded_link_timeout(config)
    if isinstance(trajectory, str):
        trajectory_text, planned = trajectory, resolve(trajectory, config, cycles=cycles)
    else:
        planned = trajectory
    if max_duration is not None and planned.duration > max_duration:
        raise InputError(f"the move takes {planned.duration:.1f} s, a job at most {max_duration:g} s: "
                         "queue it as several jobs")
    if drive is not None:
        from rasidctl.runtime.session import check_constants

        check_constants(drive, config)
    law = build_law(config, controller, planned)
    if motion is None:
        motion = model_reference(config, law.commanded, law.reference)  # a shaper: the shaped command
    report = check_motion(config, motion)  # relative to the start; absolute once the drive reports its position
    learning = learning_plan(config, law, planned)  # (None unless control.learning is on)
    return PlannedJob(config, law, planned, motion, trajectory_text or planned.name, cycles, report, learning)


# ------------------------------------------------------------------ execution

class Notifications(Protocol):
    """Where a run reports its steps (sd_notify: :class:`rasidctl.runtime.notify.Notifier`)."""

    def ready(self, status: str = "") -> None: ...

    def status(self, text: str) -> None: ...

    def watchdog(self) -> None: ...

    def stopping(self, status: str | None = None) -> None: ...

    def barrier(self) -> None: ...


#: ``tap(put) -> record``: wraps the per-tick row callback (the recorder's ``put``, or ``None``).
RowTap = Callable[[Callable | None], Callable]


def _default_notifier():
    from rasidctl.runtime.notify import Notifier

    return Notifier()


@dataclass(frozen=True)
class RunHooks:
    """How a run is embedded in its process.

    Attributes
    ----------
    notifier : Notifications
        sd_notify-like (a no-op without ``NOTIFY_SOCKET``).
    live_status : bool
        A status line on a terminal's stderr each second.
    handle_signals : bool
        SIGTERM / SIGINT stop the run (standalone); ``False``: the owner calls
        :meth:`Execution.request_stop` (the service).
    clear_faults : bool
        Clear a fault the drive latched before the start (and report it), as a
        person's ``rasidctl run`` does; ``False`` (the service): a latched fault
        ends the start (exit 21), only an explicit ``clear_fault`` clears it.
    tap : RowTap, optional
        Sees every tick's row too (the service's live stream).
    estimate_scores : EstimateScores, optional
        The scored ticks' estimated tip errors the tap collects: the run is scored on them when
        there is no ground truth (a drive). Without one, a run on a drive collects its own.
    on_learning : callable, optional
        Called with each update of the learning across cycles (``control.learning``; the
        summary's ``learning.updates`` entry), once a second at most, outside the tick (the
        service's ``learning`` event).
    """

    notifier: Notifications = field(default_factory=_default_notifier)
    live_status: bool = False
    handle_signals: bool = True
    clear_faults: bool = True
    tap: RowTap | None = None
    estimate_scores: EstimateScores | None = None
    on_learning: Callable[[dict], None] | None = None


class JobRecorder(Protocol):
    """What a run asks of its recorder (:class:`rasidctl.runtime.telemetry.Recorder`, a CSV with
    its frame log, or :class:`rasidctl.runtime.mcap_recorder.McapRecorder`, one MCAP file)."""

    path: Path
    rows: int
    frames: object | None  # the frame log's counts, or None without one

    def put(self, row) -> None: ...

    def put_frames(self, record) -> None: ...

    def put_event(self, kind: str, level: int, text: str, tick: int | None = None) -> None: ...

    def finish(self, truth, reference_of, summary: dict) -> str | None: ...

    def report(self) -> dict: ...

    def close(self) -> None: ...


@dataclass(slots=True)
class Recording:
    """A job's files, claimed before anything connects: the recorder, and its summary file (or none)."""

    recorder: JobRecorder
    json_path: Path | None = None
    json_fd: int | None = None

    def close(self, summary: dict | None = None) -> None:
        """Close the recorder (closing twice is harmless) and the summary file, ``summary``
        written into it (as :func:`rasidctl.output.plain.print_json` prints it); never raises:
        a file that cannot be written is said in the log."""
        self.recorder.close()
        if self.json_fd is None:
            return
        text = strict_json(summary, compact=False) + "\n" if summary is not None else ""
        fd, self.json_fd = self.json_fd, None  # (closed once: the number may be another file's next)
        failed = write_and_close(fd, text.encode())
        if failed:
            get_logger().warning("summary not written", path=str(self.json_path), detail=failed)


def open_recording(planned: PlannedJob, record: str | None = None, record_dir: str | None = None,
                   fmt: str = "csv", stamp: str = "") -> Recording | None:
    """The recorder of ``record`` (a CSV with its frame log, or an MCAP file) or of a new name in
    ``record_dir`` (``run-<stamp>``, with the summary's ``.json`` beside it), or ``None``.

    Raises
    ------
    RecordingError
        (exit 2) A file cannot be created (it exists, a symlink, a full disk): nothing has moved.
    """
    from rasidctl.runtime.recorders import open_claimed, open_recorder

    if record_dir is not None:
        return Recording(*open_claimed(record_dir, stamp, planned.metadata(), fmt))
    if record is not None:
        return Recording(open_recorder(record, planned.metadata()))
    return None


class Outcome(NamedTuple):
    """How a job ended: its exit code, its summary (the documented keys always there), its recording."""

    code: int
    summary: dict
    record: str | None = None


#: The documented ``--json`` keys, present even when a run ended early.
SUMMARY_KEYS = ("max_tip_error_mm", "tip_mse_mm2", "peak_force_N", "ticks", "missed_ticks",
                "reply_latency_us_p50", "reply_latency_us_p99")


def summary_defaults(summary: dict) -> dict:
    """``summary`` with every documented key (``None`` where the run had no value) and no NaN."""
    out = dict(summary)
    for key in SUMMARY_KEYS:
        out.setdefault(key, None)
    out.setdefault("faults", [])
    out.setdefault("cycles", [])
    out.setdefault("exit_reason", "unknown")
    for key, value in list(out.items()):
        if isinstance(value, float) and math.isnan(value):
            out[key] = None
    return out


def unstarted(code: int, reason: str, extra: dict | None = None) -> Outcome:
    """The outcome of a job that ended before its run began (nothing connected, nothing moved):
    its summary with the documented keys and ``extra``, and its ``run end`` line."""
    summary = summary_defaults({"exit_reason": reason, "exit_code": int(code)})
    summary.update(extra or {})
    log_run_end(get_logger(), summary)
    return Outcome(int(code), summary)


class Execution:
    """A planned job run on a connection, to its outcome.

    Parameters
    ----------
    planned : PlannedJob
    connection : Device, Emulated or DriveLink
    recording : Recording, optional
        The job's files (:func:`open_recording`).
    hooks : RunHooks, optional
    extra : dict, optional
        Keys the summary carries besides the run's (the service's ``job``).
    """

    def __init__(self, planned: PlannedJob, connection: Connection, recording: Recording | None = None,
                 hooks: RunHooks | None = None, extra: dict | None = None) -> None:
        from rasidctl.runtime.daemon import Daemon

        hooks = hooks if hooks is not None else RunHooks()
        if hooks.estimate_scores is None and hooks.tap is None and not isinstance(connection, Emulated):
            scores = EstimateScores()  # no ground truth: scored on the estimate
            hooks = dataclasses.replace(hooks, tap=scores.tap, estimate_scores=scores)
        self.hooks = hooks
        self.recording = recording
        self.connection = connection
        self.extra = dict(extra or {})
        try:
            self.daemon = Daemon(planned, connection, recording.recorder if recording is not None else None,
                                 self.hooks)
        except Exception as exc:  # a bug before the run: its files closed, the summary says why
            if recording is not None:
                recording.close(summary_defaults({"exit_reason": f"internal error: {type(exc).__name__}: {exc}",
                                                  "exit_code": int(ExitCode.INTERNAL), **self.extra}))
            raise

    @property
    def enable_sent(self) -> bool:
        """ENABLE went out (the drive may have moved)."""
        return self.daemon.enable_sent

    @property
    def phase(self) -> str | None:
        """The control loop's phase (``settle``, ``run``, ``hold``, ``stopping``, ``done``), once it is built."""
        control = self.daemon.control
        return control.phase.value if control is not None else None

    @property
    def moving(self) -> bool:
        """The loop runs on an enabled drive (it trips on any other state)."""
        control = self.daemon.control
        return control is not None and control.started and control.phase.value != "done"

    @property
    def last_stats(self) -> dict | None:
        """The latest once-a-second statistics (the service's ``status``)."""
        return self.daemon.last_stats

    def request_stop(self, reason: str) -> None:
        """A controlled stop (exit 0) for ``reason``: before ENABLE nothing moves and the run ends."""
        self.daemon.request_stop(reason)

    def abort(self, stop) -> None:
        """End the run with the trip ``stop`` at whatever stage it is (the service's estop)."""
        self.daemon.abort(stop)

    async def run(self) -> Outcome:
        """The run, then its outcome (never raises: a bug is an internal-error outcome, logged)."""
        try:
            result = await self.daemon.run()
            code, summary = result.code, result.summary
        except RasidctlError as exc:  # a deliberate refusal that escaped the run: its exit code
            code, summary = exc.code, {"exit_reason": f"error: {exc}", "exit_code": exc.code}
        except Exception as exc:  # noqa: BLE001 - a bug: one line, the details in the log, still a summary
            code = ExitCode.INTERNAL
            summary = {"exit_reason": f"internal error: {type(exc).__name__}: {exc}", "exit_code": code}
            get_logger().error("internal error", traceback=traceback.format_exc())
            await self._disable_after_a_bug()
        try:
            return self._outcome(code, summary)
        except Exception as exc:  # noqa: BLE001 - a bug in the summary itself: the plain outcome, files closed
            get_logger().error("internal error in the summary", traceback=traceback.format_exc())
            summary = summary_defaults({**summary, **self.extra, "exit_code": int(ExitCode.INTERNAL),
                                        "exit_reason": f"internal error: {type(exc).__name__}: {exc}"})
            if self.recording is not None:
                self.recording.close(summary)
            return Outcome(int(ExitCode.INTERNAL), summary)

    async def _disable_after_a_bug(self) -> None:
        """DISABLE, if ENABLE went out and the link is open (best effort: never raises)."""
        link = self.daemon.link
        if self.enable_sent and link is not None and link.is_open:
            from rasidctl.runtime.session import disable_drive

            try:
                await disable_drive(link)
            except Exception:  # noqa: BLE001 - the drive's watchdog stops it if DISABLE cannot go out
                get_logger().error("DISABLE after an internal error failed", traceback=traceback.format_exc())

    def _outcome(self, code: int, summary: dict) -> Outcome:
        """The summary completed, written beside the recording, and the run's last line logged."""
        summary = summary_defaults(summary)
        record = None
        if self.recording is not None:
            recorder = self.recording.recorder
            recorder.close()  # normally closed already; never raises
            summary.setdefault("telemetry", recorder.report())
            record = summary["record"] = str(recorder.path)
        if isinstance(self.connection, Emulated):
            summary["sim_profile"] = self.connection.profile
        summary.update(self.extra)
        scores, control = self.hooks.estimate_scores, self.daemon.control
        if summary.get("tip_mse_mm2") is None and scores and self.enable_sent and control is not None:
            # no ground truth: scored on the estimate, exactly as replay scores the frame log
            config = self.daemon.planned.config
            starts = self.daemon.planned.trajectory.cycle_ticks(config.rates.control_hz)
            summary.update(scores.summary(config.rates.control_hz, control.run_start, starts), scored_on="estimate")
        if self.recording is not None:
            self.recording.close(summary)
        log_run_end(get_logger(), summary)
        return Outcome(int(code), summary, record)


def execute(planned: PlannedJob, connection: Connection, recording: Recording | None = None,
            hooks: RunHooks | None = None) -> Outcome:
    """:class:`Execution` in a fresh event loop, for a process of its own (``rasidctl run``).

    The last notification is ``STATUS=exit: <reason> (code N)``, which
    ``systemctl status`` shows after the exit (until the next start),
    followed by a barrier so that it is not lost.
    """
    execution = Execution(planned, connection, recording, hooks)
    notifier = execution.hooks.notifier
    outcome = asyncio.run(execution.run())
    notifier.stopping(f"exit: {outcome.summary.get('exit_reason', 'unknown')} (code {outcome.code})")
    notifier.barrier()  # the exit status line must reach systemd before we are gone
    return outcome
