"""Jobs of the service: a request checked up front, then queued, built, run and kept in the history.

A job request (``run`` / ``queue`` params, ``docs/api.md``) names a
trajectory (a preset, ``<N>mm`` or a CSV file the service can read), the
number of cycles, the control law and configuration overrides (a mapping
layered over the service's configuration, validated by the same schema).
:func:`check_job` applies every check ``rasidctl run`` applies before it
connects: the configuration, the trajectory's bounds, the design, and the
motion check of the whole move and its worst-case stops against the travel
relative to the start. The absolute check (from where the base is) runs when
the job starts, as in ``run``. A request that fails any check is refused
with a JSON-RPC error naming the cause; nothing is queued.

Checking and building a job plans the whole move (10 cycles of the 55 mm
move: 0.5 to 0.7 s measured here), so both run in a worker process
(:func:`check_job` at submission, :func:`build_job` at the start): the
service's event loop, where the 1 kHz tick, ``estop`` and the watchdog run,
never waits for them. Both functions take and return only plain data.
"""

from __future__ import annotations

import os
import threading
import time
from dataclasses import dataclass, field
from typing import NamedTuple

from rasidctl.config import load_config
from rasidctl.config.schema import MAX_CYCLES
from rasidctl.errors import RasidctlError
from rasidctl.method.laws import LAWS, law_of
from rasidctl.runtime.job import PlannedJob, plan_job
from rasidctl.runtime.recorders import FORMATS as RECORD_FORMATS
from rasidctl.service.rpc import INVALID_PARAMS, RpcError, take

#: Longest trajectory text (a preset, ``<N>mm`` or a path) [characters].
MAX_TRAJECTORY_TEXT = 4096
#: Longest move of one job [s]: its plan is built and handed over at the start,
#: between jobs, in well under the watchdog period. Longer work is several jobs.
MAX_JOB_DURATION = 120.0

JOB_PARAMS = {
    "trajectory": ((str,), "55mm"),
    "cycles": ((int,), None),
    "controller": ((str,), None),
    "config": ((dict,), None),
    "record": ((bool,), None),
    "record_format": ((str,), None),
}



@dataclass(frozen=True)
class ConfigBase:
    """The service's configuration file as it was validated (at start or ``reload``):
    its name and its document, so that jobs layer over what was checked, not over
    whatever the file says later."""

    source: str | None
    document: dict | None


@dataclass
class Job:
    """One job: its checked request, its state, and at the end its summary."""

    id: int
    request: dict
    controller: str
    trajectory_name: str
    duration: float
    state: str = "queued"  # queued → running → done | failed | cancelled
    submitted: float = field(default_factory=time.time)
    started: float | None = None
    ended: float | None = None
    exit_code: int | None = None
    exit_reason: str | None = None
    summary: dict | None = None
    record: str | None = None
    stop_requested: bool = False  # a stop while the job was being built

    def describe(self, with_summary: bool = False) -> dict:
        out = {"job": self.id, "state": self.state, "controller": self.controller,
               "trajectory": self.trajectory_name, "cycles": self.request.get("cycles"),
               "duration_s": round(self.duration, 3),
               "submitted": self.submitted, "started": self.started, "ended": self.ended,
               "exit_code": self.exit_code, "exit_reason": self.exit_reason, "record": self.record}
        if with_summary:
            out["summary"] = self.summary
        return out


def _build(params: dict, base: ConfigBase, embedded: bool, ack=None):
    request = take(params, JOB_PARAMS)
    trajectory = request["trajectory"]
    if not trajectory or len(trajectory) > MAX_TRAJECTORY_TEXT:
        raise RpcError(INVALID_PARAMS, f"invalid params: trajectory must be 1 to {MAX_TRAJECTORY_TEXT} characters")
    cycles = request["cycles"]
    if cycles is not None and not 1 <= cycles <= MAX_CYCLES:
        raise RpcError(INVALID_PARAMS, f"invalid params: cycles must be 1 to {MAX_CYCLES}")
    if request["record_format"] is not None and request["record_format"] not in RECORD_FORMATS:
        raise RpcError(INVALID_PARAMS, f"invalid params: record_format must be one of {', '.join(RECORD_FORMATS)}")
    law_name = request["controller"]
    if law_name is not None and law_name not in LAWS:
        raise RpcError(INVALID_PARAMS, f"invalid params: controller must be one of {', '.join(LAWS)}")
    overrides = request["config"] or {}
    runtime = overrides.get("runtime")
    if isinstance(runtime, dict) and "realtime" in runtime:
        raise RpcError(INVALID_PARAMS, "invalid params: config.runtime.realtime is the service's own "
                                       "(set it in the service's configuration file)")
    layers = [("request (config)", overrides)] if overrides else []
    try:
        if law_name is None:  # the configuration's control.law (the job's layer included), else vsc
            law_name = law_of(None, load_config(base.source, layers, document=base.document))
            request = {**request, "controller": law_name}
        config = load_config(base.source, layers, law=law_name, document=base.document)
        # with a device, its constants (PD gains, rates, limits) must be this job's
        planned = plan_job(config, trajectory, law_name, cycles=cycles, embedded=embedded,
                           max_duration=MAX_JOB_DURATION, drive=ack)
    except RasidctlError as exc:
        raise RpcError(INVALID_PARAMS, f"invalid params: {exc}", {"exit_code": int(exc.code)}) from None
    return request, planned


class Refused(NamedTuple):
    """A request the worker refused: the JSON-RPC error's code, message and data
    (``data.exit_code``: the exit code ``rasidctl run`` would give)."""

    code: int
    message: str
    data: dict | None = None


class Checked(NamedTuple):
    """A request that passed every check: as taken (defaults filled in), and what the queue shows."""

    request: dict
    controller: str
    trajectory_name: str
    duration: float


class Built(NamedTuple):
    """A job built at its start: planned (:class:`rasidctl.runtime.job.PlannedJob`)."""

    planned: PlannedJob


def check_job(params: dict, base: ConfigBase, embedded: bool, ack=None) -> Checked | Refused:
    """(In the worker process.) The request checked as its start will check it. With ``ack``
    (a device's HELLO_ACK) the job's configuration is checked against the drive's
    constants too (``data.exit_code`` 12)."""
    try:
        request, planned = _build(params, base, embedded, ack)
    except RpcError as exc:
        return Refused(exc.code, exc.message, exc.data)
    return Checked(request, planned.law.name, planned.trajectory.name, planned.trajectory.duration)


def build_job(request: dict, base: ConfigBase, embedded: bool) -> Built | Refused:
    """(In the worker process, at the job's start.) The job planned, or refused (e.g. its
    CSV file changed since it was checked)."""
    try:
        _, planned = _build(request, base, embedded)
    except RpcError as exc:
        return Refused(exc.code, exc.message, exc.data)
    return Built(planned)


#: How often the worker looks whether the service that started it is still there [s].
PARENT_CHECK_PERIOD = 0.5


def start_worker(service_pid: int) -> None:
    """The worker's initializer: below the service (:func:`lower_priority`), and gone with it
    (:func:`follow_the_parent`; ``service_pid``: the service's pid, passed by the service, since
    by the time a slow start runs this the service may be gone already)."""
    lower_priority()
    follow_the_parent(service_pid)


def worker_ready() -> bool:
    """A no-op the service submits once at its start: the worker process starts (and imports
    what a check needs) then, not at the first job."""
    return True


def lower_priority() -> None:
    """Below the service, whose control thread may run SCHED_FIFO (``runtime.realtime``):
    the worker plans moves under the normal policy (a process may always lower its own),
    and nice."""
    try:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (OSError, AttributeError):
        pass
    try:
        os.nice(10)
    except OSError:
        pass


def follow_the_parent(parent: int) -> None:
    """End this worker when the service that started it (pid ``parent``) is gone (SIGKILL, a
    crash): its pool can no longer tell it, and an orphaned worker (and its resource tracker)
    would stay forever. A daemon thread compares ``getppid()`` every :data:`PARENT_CHECK_PERIOD`."""
    if os.getppid() != parent:
        os._exit(0)

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(PARENT_CHECK_PERIOD)
        os._exit(0)

    threading.Thread(target=watch, name="follow-the-parent", daemon=True).start()
