"""``rasidctl run``: the 1 kHz controller daemon.

With no ``--device`` (and no ``runtime.device`` in the configuration), or
with ``--emulator``, it starts the built-in emulator on a pty, drives it and
scores the run on the emulator's ground truth.

Under systemd it notifies the service manager (``NOTIFY_SOCKET``,
``WATCHDOG_USEC``; :mod:`rasidctl.runtime.notify`); ``--record-dir`` keeps
one recording and one JSON summary per run, named by the run's UTC start
time (``deploy/rasidctl.service`` points it at the unit's StateDirectory).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time

from rasidctl.commands.emulator_options import add_emulator_options, check_device_choice, emulator_settings
from rasidctl.commands.options import (add_config_option, add_log_level_option, add_record_format_option,
                                       add_trajectory_options, load_with_flags)
from rasidctl.logs import configure, get_logger
from rasidctl.method.laws import LAWS
from rasidctl.output.plain import print_json
from rasidctl.output.summary import summary_text

RUN_FLAGS = [("--device", "device", lambda v: {"runtime": {"device": v}})]


def add_parser(commands) -> None:
    parser = commands.add_parser(
        "run",
        help="run the controller against the drive (or the built-in emulator)",
        description="Run the 1 kHz controller daemon: handshake, enable, follow the trajectory, stop, "
        "disable. With no --device it starts the emulator on a pty and scores the run on its ground truth.",
    )
    add_config_option(parser)
    parser.add_argument("--device", metavar="PATH", help="tty of the drive, e.g. /dev/rasid")
    add_trajectory_options(parser)
    parser.add_argument("--controller", choices=LAWS, default=None,
                        help="control law (default: the configuration's control.law, else vsc, ours)")
    record = parser.add_mutually_exclusive_group()
    record.add_argument("--record", metavar="FILE.csv|FILE.mcap",
                        help="record every tick to a CSV file (and its frame log beside it), or to one MCAP "
                             "file for Foxglove and PlotJuggler if the name ends in .mcap (docs/telemetry.md)")
    record.add_argument("--record-dir", metavar="DIR",
                        help="record every tick to DIR/run-<UTC start>.csv (or .mcap: --record-format) and the "
                             "summary to the .json beside it")
    add_record_format_option(parser)
    parser.add_argument("--json", action="store_true", help="print the summary as one JSON object on stdout")
    add_log_level_option(parser)
    parser.add_argument("--socket", metavar="PATH",
                        help="submit the job to a running 'rasidctl serve' on this socket and wait for it "
                             "(default: standalone, unless a service answers on the default socket)")
    add_emulator_options(parser, "embedded emulator (no --device)")
    parser.set_defaults(run=run, law_from_config=True)


def run(args: argparse.Namespace) -> int:
    from rasidctl.commands.service_client import submit_to_service
    from rasidctl.runtime.connection import Device
    from rasidctl.runtime.job import RunHooks, execute, open_recording, plan_job
    from rasidctl.runtime.notify import notifier_from_environment

    configure(level=args.log_level)
    submitted = submit_to_service(args)
    if submitted is not None:
        return submitted
    check_device_choice(args)
    config = load_with_flags(args, RUN_FLAGS)
    if args.emulator:
        config = dataclasses.replace(config, runtime=dataclasses.replace(config.runtime, device=None))
    device = config.runtime.device
    emulated = emulator_settings(args, config, device)  # (every emulator flag checked; refused with a device)
    connection = Device(device) if device is not None else emulated
    planned = plan_job(config, args.trajectory, args.controller, cycles=args.cycles, embedded=device is None)
    stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
    recording = open_recording(planned, args.record, args.record_dir, args.record_format, stamp)
    notifier = notifier_from_environment()
    if notifier.enabled or notifier.problem:
        get_logger().info("systemd notify", **notifier.describe())
    hooks = RunHooks(notifier=notifier, live_status=sys.stderr.isatty() and not args.json)
    outcome = execute(planned, connection, recording, hooks)
    _say_an_error(outcome.summary.get("exit_reason") or "")
    if args.json:
        print_json(outcome.summary, sys.stdout)
    else:
        print(summary_text(outcome.summary))
    return outcome.code


def _say_an_error(reason: str) -> None:
    """A refusal or a bug that ended the run, on stderr as well as in the summary (the
    summary's ``exit_reason`` is ``error: …`` or ``internal error: …`` then)."""
    if reason.startswith("internal error: "):
        sys.stderr.write(f"rasidctl run: internal error (a bug, please report it): {reason[16:]}\n")
    elif reason.startswith("error: "):
        sys.stderr.write(f"rasidctl run: {reason}\n")
