"""``rasidctl serve``: the long-running motion service (``docs/api.md``, ``docs/operations.md``).

It opens the drive (``--device``) or starts the built-in emulator
(``--emulator``, the default with no device configured), handshakes, keeps the
drive disabled between jobs and answers the local API on ``--socket``. A
``Type=notify`` service: READY=1 once the API listens, the watchdog from its
supervision, STATUS= with the job or the fault. Nothing moves until a client
asks (``run`` / ``queue``); a restart replays nothing.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import subprocess
import sys
import threading

from rasidctl.commands.emulator_options import add_emulator_options, check_device_choice, emulator_settings
from rasidctl.commands.options import add_config_option, add_log_level_option, add_record_format_option
from rasidctl.config import load_config
from rasidctl.errors import InputError
from rasidctl.logs import configure, get_logger
from rasidctl.service.server import DEFAULT_SOCKET


def add_parser(commands) -> None:
    parser = commands.add_parser(
        "serve",
        help="the long-running motion service: owns the drive, runs jobs from its local API",
        description="Connect to the drive (or the built-in emulator), keep it disabled between jobs, and "
        "serve newline-delimited JSON-RPC 2.0 on a Unix socket (docs/api.md): run, queue, stop, estop, status, "
        "history, clear_fault, subscribe, reload. Nothing moves without a run request.",
    )
    add_config_option(parser)
    parser.add_argument("--device", metavar="PATH", help="tty of the drive (default: runtime.device, else the emulator)")
    parser.add_argument("--socket", metavar="PATH", default=DEFAULT_SOCKET,
                        help=f"the API's Unix socket (default {DEFAULT_SOCKET}, mode 0660)")
    parser.add_argument("--record-dir", metavar="DIR",
                        help="record every job to DIR/run-job<N>-<UTC start>.csv, .frames and .json (or .mcap "
                             "and .json: --record-format, or a job's record_format)")
    add_record_format_option(parser)
    parser.add_argument("--foxglove", metavar="[HOST:]PORT", default=None,
                        help="also serve the telemetry live to Foxglove on ws://HOST:PORT (a PORT alone: "
                             "loopback), from a bridge process of its own (docs/telemetry.md; default off)")
    add_log_level_option(parser)
    # tests: the API's idle-connection timeout [s] (default 300)
    parser.add_argument("--api-idle-timeout", type=float, default=300.0, help=argparse.SUPPRESS)
    add_emulator_options(parser, "embedded emulator")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from rasidctl.runtime.notify import notifier_from_environment
    from rasidctl.service.foxglove_bridge import parse_listen
    from rasidctl.service.server import ApiServer, prepare_socket_path
    from rasidctl.service.service import MotionService

    configure(level=args.log_level)
    check_device_choice(args)
    config = load_config(args.config)  # a bad file exits 2 here, before anything opens
    device = None if args.emulator else (args.device or config.runtime.device)
    emulator = emulator_settings(args, config, device)
    if args.record_dir is not None and not os.path.isdir(args.record_dir):
        raise InputError(f"--record-dir {args.record_dir}: not a directory")
    if args.foxglove is not None:
        parse_listen(args.foxglove)  # a malformed address exits 2 before anything opens
    prepare_socket_path(args.socket)  # refused before the drive is touched
    notifier = notifier_from_environment()
    if notifier.enabled or notifier.problem:
        get_logger().info("systemd notify", **notifier.describe())
    service = MotionService(args.config, device, emulator if device is None else None, args.record_dir, notifier,
                            record_format=args.record_format)

    bridge = BridgeProcess(args.socket, args.foxglove, args.log_level) if args.foxglove is not None else None

    async def serve_api(owner):
        server = await ApiServer(owner, args.socket, idle_timeout=args.api_idle_timeout).start()
        if bridge is not None:
            bridge.start()  # once the socket listens: the bridge subscribes to it
        return server

    try:
        code = asyncio.run(service.run(serve_api))
    finally:
        if bridge is not None:
            bridge.stop()
    notifier.stopping("exit: service stopped")
    notifier.barrier()
    return int(code)


class BridgeProcess:
    """``rasidctl foxglove-bridge`` as a child of the service: started once the API
    listens, stopped (SIGTERM, then SIGKILL after 5 s) when the service ends."""

    def __init__(self, socket_path: str, listen: str, log_level: str) -> None:
        self.command = [sys.executable, "-m", "rasidctl", "foxglove-bridge", "--socket", socket_path,
                        "--listen", listen, "--log-level", log_level, "--exit-with-parent"]
        self.process: subprocess.Popen | None = None
        self.stopping = False

    def start(self) -> None:
        try:
            self.process = subprocess.Popen(self.command, stdin=subprocess.DEVNULL, close_fds=True)
        except OSError as exc:
            get_logger().error("foxglove bridge not started", detail=exc.strerror or str(exc))
            return
        get_logger().info("foxglove bridge started", pid=self.process.pid)
        threading.Thread(target=self._watch, name="foxglove-bridge", daemon=True).start()

    def _watch(self) -> None:
        """Say when the bridge ends on its own (a port in use, a bug): the service goes on."""
        code = self.process.wait()
        if not self.stopping:
            get_logger().error("foxglove bridge exited; the service goes on without its live stream",
                               exit_code=code)

    def stop(self) -> None:
        self.stopping = True
        process = self.process
        if process is None or process.poll() is not None:
            return
        process.terminate()
        try:
            process.wait(5.0)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
