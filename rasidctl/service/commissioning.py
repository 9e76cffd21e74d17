"""``commission`` as a method of the service: ``rasidctl commission`` run on the service's drive.

The service gives its drive to one ``rasidctl commission`` child process (the command
users run, with the service's configuration and its device or emulator settings) and
takes it back when the child ends: while it runs, no job starts and none is queued.
Its progress lines are the service's ``commission`` events, its ``--json`` object and
the configuration it chose are the result (the client writes the file: the service
writes none of a client's choosing). ``stop`` sends the child SIGINT (the run under
way makes its controlled stop, nothing is written, exit 130); ``estop`` kills it
(the drive's own watchdog stops the beam) and latches the service's fault.

docs/api.md (``commission``), docs/commissioning.md.
"""

from __future__ import annotations

import asyncio
import json
import os
import re
import shutil
import signal
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

from rasidctl.service import rpc

#: The parameters ``commission`` takes, as :func:`rasidctl.service.rpc.take` checks them.
PARAMS = {"controllers": ((str,), None), "trajectory": ((str,), "55mm"), "cycles": ((int,), None)}
#: A trajectory the service commissions on: a preset's name or ``<N>mm`` (never a file's path:
#: the child would read it as the service's user).
TRAJECTORY = re.compile(r"^(?:[A-Za-z][A-Za-z0-9_-]{0,31}|\d{1,4}(?:\.\d{1,3})?mm)$")
#: The laws' list, as ``--controllers`` takes it.
CONTROLLERS = re.compile(r"^[a-z][a-z0-9-]{0,31}(?:,[a-z][a-z0-9-]{0,31}){0,15}$")
#: Progress lines kept for ``status`` (the child's stderr beyond them is in the service's log).
KEEP_LINES = 20
#: Longest line of the child's output read [bytes] (a longer one is cut).
MAX_LINE = 64 * 1024
#: The child's ``--json`` object and the chosen file at most [bytes].
MAX_RESULT = 1 << 20


def checked_params(params: dict) -> dict:
    """``commission``'s parameters, checked (``-32602`` naming the first that is wrong)."""
    args = rpc.take(params, PARAMS)
    if not TRAJECTORY.match(args["trajectory"]):
        raise rpc.RpcError(rpc.INVALID_PARAMS, "invalid params: trajectory must be a preset's name or <N>mm "
                                               "(no file: the service reads none for a client)")
    if args["controllers"] is not None and not CONTROLLERS.match(args["controllers"]):
        raise rpc.RpcError(rpc.INVALID_PARAMS, "invalid params: controllers must be law names separated by commas")
    if args["cycles"] is not None and not 1 <= args["cycles"] <= 100:
        raise rpc.RpcError(rpc.INVALID_PARAMS, "invalid params: cycles must be 1 .. 100")
    return args


def child_argv(args: dict, config_path: str | None, device: str | None, emulator, out: Path,
               record_dir: Path | None) -> list:
    """The child's command line: the service's configuration and drive, the checked parameters
    bound to their flags (``--flag=value``: a value is never read as a flag)."""
    argv = [sys.executable, "-m", "rasidctl", "commission", "--json", f"--out={out}",
            f"--trajectory={args['trajectory']}"]
    if args["controllers"] is not None:
        argv.append(f"--controllers={args['controllers']}")
    if args["cycles"] is not None:
        argv.append(f"--cycles={args['cycles']}")
    if config_path is not None:
        argv.append(f"--config={config_path}")
    if record_dir is not None:
        argv.append(f"--record-dir={record_dir}")
    if device is not None:
        argv.append(f"--device={device}")
    else:
        argv += ["--emulator", f"--clock={emulator.clock}", *[f"--true={n}={v!r}" for n, v in emulator.true_params],
                 *[f"--sim-fault={spec}" for spec in emulator.faults]]
        if emulator.profile != "ideal":
            argv.append(f"--sim-profile={emulator.profile}")
        if emulator.seed is not None:
            argv.append(f"--sim-seed={emulator.seed}")
    return argv


@dataclass
class Commissioning:
    """One commissioning of the service's drive: its child process, its lines, its result."""

    params: dict
    state: str = "starting"  # starting | running | done | failed | stopped | killed
    started: float = field(default_factory=time.time)
    ended: float | None = None
    exit_code: int | None = None
    lines: list = field(default_factory=list)
    result: dict | None = None
    config: str | None = None
    _process: asyncio.subprocess.Process | None = None
    stop_requested: bool = False
    _interrupted: bool = False

    def describe(self) -> dict:
        """For ``status`` and the last event: everything but the child."""
        chosen = self.result.get("chosen") if isinstance(self.result, dict) else None
        return {"state": self.state, "params": self.params, "started": self.started, "ended": self.ended,
                "exit_code": self.exit_code, "chosen": chosen, "lines": self.lines[-KEEP_LINES:],
                "result": self.result, "config": self.config}

    async def run(self, argv: list, out: Path, on_line) -> None:
        """The child, to its end; ``on_line(text)`` for each progress line."""
        self._process = await asyncio.create_subprocess_exec(
            *argv, stdin=asyncio.subprocess.DEVNULL, stdout=asyncio.subprocess.PIPE,
            stderr=asyncio.subprocess.PIPE, limit=MAX_LINE, start_new_session=True)
        self.state = "running"
        stdout, _ = await asyncio.gather(self._process.stdout.read(MAX_RESULT), self._progress(on_line))
        self.exit_code = await self._process.wait()
        self.ended = time.time()
        try:
            self.result = json.loads(stdout) if stdout.strip().startswith(b"{") else None
        except ValueError:
            self.result = None
        if self.exit_code == 0 and out.is_file():
            self.config = out.read_text(encoding="utf-8", errors="replace")[:MAX_RESULT]
        if self.state == "killed":
            return
        # stopped: its controlled stop (130), or a SIGINT before the child took the signals (nothing moved yet)
        stopped = self.stop_requested and self.exit_code in (130, -signal.SIGINT)
        self.state = "done" if self.exit_code == 0 else "stopped" if stopped else "failed"

    async def _progress(self, on_line) -> None:
        """The child's stderr: its ``commission:`` lines and errors are progress; the runs' JSON log
        lines go to the service's log as they are (through ``on_line`` with ``log=True``)."""
        stream = self._process.stderr
        while True:
            try:
                raw = await stream.readline()
            except ValueError:  # a line beyond MAX_LINE: skipped
                continue
            if not raw:
                return
            text = raw.decode("utf-8", errors="replace").rstrip("\n")
            if text.startswith("commission: ") or text.startswith("rasidctl commission: "):
                self.lines.append(text)
                del self.lines[:-KEEP_LINES]
                on_line(text)
                if self.stop_requested:  # a stop asked for before the child could take it
                    self._interrupt()

    def stop(self) -> None:
        """SIGINT to the child (only: its emulators are its own to stop): the run under way makes
        its controlled stop, nothing is written. Before its first progress line the child may not
        have taken its signals yet (a SIGINT then ends it with a traceback): the signal waits for
        that line (the command prints it once its handlers are in place, before anything moves)."""
        self.stop_requested = True
        if self.lines:
            self._interrupt()

    def _interrupt(self) -> None:
        if self._process is not None and self._process.returncode is None and not self._interrupted:
            self._interrupted = True
            os.kill(self._process.pid, signal.SIGINT)

    def kill(self) -> None:
        """SIGKILL to the child (the estop): the drive's watchdog stops the beam."""
        self.state = "killed"
        if self._process is not None and self._process.returncode is None:
            os.killpg(self._process.pid, signal.SIGKILL)


async def run_on_drive(commissioning: Commissioning, config_path: str | None, device: str | None, emulator,
                       record_dir: Path | None, on_line) -> None:
    """``commissioning``'s child on the drive (the caller has released a device), its ``--out`` in a
    private folder removed after, the recordings in ``record_dir/commission-<time>/`` if given; a
    child that cannot start ends it as failed, said in its lines."""
    folder = Path(tempfile.mkdtemp(prefix="rasidctl-commission-"))
    out = folder / "machine.yaml"
    if record_dir is not None:
        record_dir = record_dir / ("commission-" + time.strftime("%Y%m%dT%H%M%SZ", time.gmtime()))
        record_dir.mkdir(exist_ok=True)
    try:
        await commissioning.run(child_argv(commissioning.params, config_path, device, emulator, out, record_dir), out,
                                on_line)
    except Exception as exc:  # noqa: BLE001 - a child that cannot start: the commissioning failed, said so
        commissioning.state, commissioning.ended = "failed", time.time()
        commissioning.lines.append(f"the commissioning could not start: {type(exc).__name__}: {exc}")
    finally:
        shutil.rmtree(folder, ignore_errors=True)
