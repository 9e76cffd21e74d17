"""Clients of ``rasidctl serve``: ``status``, ``history``, ``stop``, ``estop``,
``clear-fault``, ``watch``, and ``run --socket``.

Each talks to the service's socket (``--socket``, default
:data:`rasidctl.service.server.DEFAULT_SOCKET`), prints a short text or,
with ``--json``, the API's result as one JSON object. No service answering
exits 14; a refusal exits 2 (or the job's code). ``run --socket`` submits
the job (``queue``: it waits its turn), follows it and prints the same
summary and exit code as a standalone ``run``; Ctrl-C asks the service for
the job's controlled stop (a second Ctrl-C stops waiting; the job still
stops). Disconnecting never stops a job.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import time

from rasidctl.errors import ExitCode
from rasidctl.service.client import Client, ServiceUnavailable
from rasidctl.service.server import DEFAULT_SOCKET

#: How long ``run --socket`` waits for the service to check its job [s] (a long move takes seconds).
SUBMIT_TIMEOUT = 120.0
#: How often ``run --socket`` asks for its job's state [s].
POLL_PERIOD = 0.2
#: ``watch``'s redraw period [s] (10 Hz).
WATCH_PERIOD = 0.1
#: ``run`` flags that only a standalone run takes.
_STANDALONE_ONLY = ("device", "emulator", "true", "sim_fault", "sim_profile", "record", "record_dir")


def _add_common(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--socket", metavar="PATH", default=DEFAULT_SOCKET,
                        help=f"the service's socket (default {DEFAULT_SOCKET})")
    parser.add_argument("--json", action="store_true", help="print the API's result as one JSON object")


#: The commands :func:`add_parsers` adds (``rasidctl.cli`` parses them without the controller).
COMMANDS = frozenset({"status", "history", "stop", "estop", "clear-fault", "watch"})


def add_parsers(commands) -> None:
    specs = (
        ("status", "the service's state: phase, job, drive, faults, latest tick, link", _status),
        ("history", "past jobs with their summaries and recording paths", _history),
        ("stop", "the controlled stop of the running job (or a queued job taken off the queue)", _stop),
        ("estop", "emergency stop: ESTOP to the drive now; latches a fault", _estop),
        ("clear-fault", "clear a latched fault (explicit; never automatic)", _clear_fault),
    )
    for name, text, function in specs:
        parser = commands.add_parser(name, help=text, description=text[0].upper() + text[1:] + ".")
        _add_common(parser)
        if name == "history":
            parser.add_argument("--job", type=int, metavar="N", help="one job, with its whole summary")
        if name == "stop":
            parser.add_argument("--job", type=int, metavar="N", help="this job only")
        parser.set_defaults(run=function)
    parser = commands.add_parser("watch", help="a live view of the service: tip error, force, phase, misses, faults",
                                 description="Subscribe to the service's telemetry and events and show them, "
                                 "redrawn 10 times a second; Ctrl-C leaves.")
    parser.add_argument("--socket", metavar="PATH", default=DEFAULT_SOCKET,
                        help=f"the service's socket (default {DEFAULT_SOCKET})")
    parser.add_argument("--hz", type=int, default=20, help="telemetry rate asked for [Hz] (default 20)")
    parser.add_argument("--for", dest="duration", type=float, metavar="S", help="leave after S seconds")
    parser.set_defaults(run=_watch)


def _print(args, result, text: str) -> None:
    if args.json:
        json.dump(result, sys.stdout)
        sys.stdout.write("\n")
    else:
        print(text)


def _status(args) -> int:
    with Client(args.socket) as client:
        result = client.call("status")
    drive = result.get("drive") or {}
    job = result.get("job")
    lines = [f"state: {result['state']}" + (f" (latched: {result['latched_fault']})" if result.get("latched_fault")
                                            else ""),
             f"drive: {drive.get('name') or '-'} on {drive.get('device')}, {drive.get('state') or 'unknown'}"
             + ("" if drive.get("connected") else f" (not connected: {drive.get('lost')})")]
    if job:
        lines.append(f"job {job['job']}: {job['controller']} {job['trajectory']}, phase {result.get('phase')}")
    if result.get("queue"):
        lines.append("queued: " + ", ".join(map(str, result["queue"])))
    tick = result.get("tick")
    if tick:
        lines.append(f"last tick {tick['tick']}: tip error {tick['tip_error_mm']:+.4f} mm, force {tick['force']:+.2f} N")
    _print(args, result, "\n".join(lines))
    return ExitCode.OK


def _history(args) -> int:
    with Client(args.socket) as client:
        result = client.call("history", **({"job": args.job} if args.job is not None else {}))
    lines = []
    for job in result["jobs"]:
        lines.append(f"job {job['job']:>4}  {job['state']:<9}  {job['controller']:<10} {job['trajectory']:<8} "
                     f"exit {job['exit_code'] if job['exit_code'] is not None else '-'}: {job['exit_reason'] or ''}"
                     + (f"  [{job['record']}]" if job.get("record") else ""))
    _print(args, result, "\n".join(lines) or "no jobs yet")
    return ExitCode.OK


def _stop(args) -> int:
    with Client(args.socket) as client:
        result = client.call("stop", **({"job": args.job} if args.job is not None else {}))
    _print(args, result, f"job {result['job']}: {result['state']}" if result["job"] else "nothing running")
    return ExitCode.OK


def _estop(args) -> int:
    with Client(args.socket) as client:
        result = client.call("estop")
    _print(args, result, f"ESTOP {'sent' if result['sent'] else 'NOT sent (no drive link)'}; fault latched"
           + (f"; job {result['job']} ended" if result["job"] else ""))
    return ExitCode.OK if result["sent"] else ExitCode.LINK_LOST


def _clear_fault(args) -> int:
    with Client(args.socket) as client:
        result = client.call("clear_fault")
    _print(args, result, f"cleared: {result['cleared'] or 'nothing latched'}; drive {result['drive_state']}")
    return ExitCode.OK


# ------------------------------------------------------------------- run

def submit_to_service(args) -> int | None:
    """``run`` through the service: the exit code, or ``None`` to run standalone."""
    path = args.socket
    standalone_flags = [name for name in _STANDALONE_ONLY if getattr(args, name, None) not in (None, False, [])]
    if getattr(args, "clock", "realtime") != "realtime":
        standalone_flags.append("clock")
    if path is None:
        if standalone_flags or not os.path.exists(DEFAULT_SOCKET):
            return None
        try:
            Client(DEFAULT_SOCKET, timeout=1.0).close()
        except ServiceUnavailable:
            return None  # nobody answers: standalone, as without a service
        path = DEFAULT_SOCKET
    elif standalone_flags:
        flag = "--" + standalone_flags[0].replace("_", "-")
        sys.stderr.write(f"rasidctl run: error: {flag} applies to a standalone run, not with --socket "
                         "(the service owns the drive)\n")
        return ExitCode.USAGE
    from rasidctl.output.summary import summary_text
    from rasidctl.config.files import read_yaml_file
    from rasidctl.logs import get_logger

    trajectory = args.trajectory
    if os.path.isfile(trajectory):  # a CSV file named here: the service resolves it from its own directory
        trajectory = os.path.abspath(trajectory)
    params = {"trajectory": trajectory}
    if args.controller is not None:  # (else the service's configuration's control.law, as a standalone run)
        params["controller"] = args.controller
    if args.cycles is not None:
        params["cycles"] = args.cycles
    if args.config is not None:
        params["config"] = read_yaml_file(args.config)  # the file's layer, over the service's configuration
    log = get_logger()
    interrupts: list = []
    previous = signal.signal(signal.SIGINT, lambda *_: interrupts.append(time.monotonic()))
    try:
        with Client(path, timeout=SUBMIT_TIMEOUT) as client:
            # checking a long move takes the service a while; a Ctrl-C meanwhile stops the job once it is known
            submitted = client.call("queue", **params)
            job_id = submitted["job"]
            client.sock.settimeout(10.0)
            log.info("job submitted", socket=path, job=job_id, position=submitted.get("position"))
            asked_stop = False
            while True:
                if interrupts and not asked_stop:
                    client.call("stop", job=job_id)
                    asked_stop = True
                    log.info("stop requested", job=job_id)
                if len(interrupts) > 1:
                    sys.stderr.write(f"rasidctl run: not waiting for job {job_id} any longer (it was asked to "
                                     f"stop; rasidctl history --job {job_id} tells how it ended)\n")
                    return 130
                job = client.call("history", job=job_id)["jobs"][0]
                if job["state"] in ("done", "failed", "cancelled"):
                    break
                time.sleep(POLL_PERIOD)
    finally:
        signal.signal(signal.SIGINT, previous)
    summary = job.get("summary") or {"exit_reason": job["exit_reason"], "exit_code": None, "job": job_id}
    if job["state"] == "cancelled":
        code = ExitCode.USAGE
        summary["exit_code"] = int(code)
    else:
        code = job["exit_code"]
    if args.json:
        json.dump(summary, sys.stdout)
        sys.stdout.write("\n")
    else:
        print(summary_text(summary))
    return int(code)


# ----------------------------------------------------------------- watch

def _watch(args) -> int:
    from rasidctl.service.telemetry import RATES

    if args.hz not in RATES:
        sys.stderr.write(f"rasidctl watch: error: --hz must be one of {', '.join(map(str, RATES))}\n")
        return ExitCode.USAGE
    tty = sys.stdout.isatty()
    leave: list = []  # Ctrl-C: leave at the next redraw (the socket's timeout bounds the wait)
    previous = signal.signal(signal.SIGINT, lambda *_: leave.append(True))
    try:
        with Client(args.socket, timeout=5.0) as client:
            status = client.call("status")
            client.call("subscribe", telemetry_hz=args.hz, events=True)
            client.sock.settimeout(WATCH_PERIOD)
            view = WatchView(status)
            start = time.monotonic()
            next_draw = 0.0
            while not leave and (args.duration is None or time.monotonic() - start < args.duration):
                try:
                    view.take(client.notification())
                except ServiceUnavailable as exc:
                    if "no answer" not in str(exc):
                        raise
                now = time.monotonic()
                if now >= next_draw and not leave:
                    next_draw = now + WATCH_PERIOD
                    text = view.render()
                    if tty:
                        sys.stdout.write("\x1b[H\x1b[J" + text + "\n")
                    else:
                        sys.stdout.write(text.replace("\n", " | ") + "\n")
                    sys.stdout.flush()
    finally:
        signal.signal(signal.SIGINT, previous)
    return ExitCode.OK


class WatchView:
    """What ``watch`` shows: the latest tick, the phase, the misses, the last events."""

    def __init__(self, status: dict) -> None:
        self.state = status.get("state")
        self.latched = status.get("latched_fault")
        self.drive = (status.get("drive") or {}).get("state")
        self.tick: dict | None = status.get("tick")
        self.job = (status.get("job") or {}).get("job")
        self.events: list[str] = []
        self.ticks_seen = 0
        self.peak_error = 0.0

    def take(self, message: dict) -> None:
        params = message.get("params") or {}
        if message.get("method") == "telemetry":
            self.tick = params
            self.ticks_seen += 1
            self.job = params.get("job", self.job)
            error = params.get("tip_error_mm")
            if isinstance(error, (int, float)):
                self.peak_error = max(self.peak_error, abs(error))
        elif message.get("method") == "event":
            kind = params.get("kind")
            if kind == "fault":
                self.latched = params.get("latched")
            if kind == "job" and params.get("state") == "running":
                self.peak_error = 0.0
            text = ", ".join(f"{k}={v}" for k, v in params.items() if k != "kind")
            self.events = (self.events + [f"{kind}: {text}"])[-5:]

    def render(self) -> str:
        tick = self.tick or {}
        lines = [f"rasidctl watch — job {self.job if self.job is not None else '-'}   "
                 f"phase {tick.get('phase', '-')}   fault {self.latched or 'none'}"]
        if tick:
            lines.append(f"tip error {tick.get('tip_error_mm', 0.0):+9.4f} mm   (peak {self.peak_error:.4f} mm)   "
                         f"force {tick.get('force', 0.0):+8.2f} N   cmd {tick.get('cmd_force', 0.0):+8.2f} N")
            lines.append(f"x_d {1e3 * tick.get('x_d', 0.0):+8.3f} mm   x2 {1e3 * tick.get('x2', 0.0):+8.3f} mm   "
                         f"delay {tick.get('delay_ticks', '-')} ticks   reply {tick.get('reply_latency_us', 0.0):7.1f} us")
        else:
            lines.append("no tick yet")
        lines.extend(self.events)
        return "\n".join(lines)
