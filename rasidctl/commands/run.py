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
import json
import sys
import time
import traceback

from rasidctl import __version__
from rasidctl.commands.emulator_options import add_emulator_options, check_device_choice, emulator_settings
from rasidctl.commands.options import (add_config_option, add_log_level_option, add_record_format_option,
                                       add_trajectory_options, load_with_flags)
from rasidctl.config import config_to_dict
from rasidctl.errors import ExitCode, RasidctlError
from rasidctl.method.laws import LAWS, build_law
from rasidctl.logs import configure, get_logger, log_run_end
from rasidctl.method.motion_check import check_motion, model_reference
from rasidctl.output.plain import plain
from rasidctl.output.summary import summary_text
from rasidctl.runtime.emulator import with_embedded_link_timeout
from rasidctl.runtime.framelog import metadata as frame_log_metadata
from rasidctl.files.writing import write_and_close
from rasidctl.method.trajectory import resolve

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
    parser.add_argument("--controller", choices=LAWS, default="vsc", help="control law (default vsc, ours)")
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
    parser.set_defaults(run=run)


def _open_recording(args: argparse.Namespace, meta: dict):
    """The recorder (its CSV and frame log created exclusively, before anything
    connects) and the claimed summary file of ``--record-dir``:
    ``(recorder, json_path, json_fd)``. ``meta`` is the frame log's metadata."""
    from rasidctl.runtime.recorders import open_claimed, open_recorder

    if args.record_dir is not None:
        stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
        return open_claimed(args.record_dir, stamp, meta, args.record_format)
    if args.record is not None:
        return open_recorder(args.record, meta), None, None
    return None, None, None


def run(args: argparse.Namespace) -> int:
    from rasidctl.runtime.daemon import RunOptions, summary_defaults
    from rasidctl.runtime.daemon import run as run_daemon
    from rasidctl.runtime.notify import notifier_from_environment

    configure(level=args.log_level)
    from rasidctl.commands.service_client import submit_to_service

    submitted = submit_to_service(args)
    if submitted is not None:
        return submitted
    check_device_choice(args)
    config = load_with_flags(args, RUN_FLAGS)
    if args.emulator:
        config = dataclasses.replace(config, runtime=dataclasses.replace(config.runtime, device=None))
    device = config.runtime.device
    emulator = emulator_settings(args, config, device)
    if args.cycles is not None and args.cycles < 1:
        sys.stderr.write("rasidctl run: error: --cycles must be >= 1\n")
        return ExitCode.USAGE
    sim_profile = emulator["sim_profile"]
    if device is None:
        config = with_embedded_link_timeout(config)
    trajectory = resolve(args.trajectory, config, cycles=args.cycles)
    law = build_law(config, args.controller, trajectory)
    motion = model_reference(config, law.commanded, law.reference)  # a shaper: the shaped command
    check_motion(config, motion)  # relative to the start; absolute once the drive reports its position
    meta = frame_log_metadata(__version__, law.name, args.trajectory, args.cycles, config_to_dict(config))
    recorder, json_path, json_fd = _open_recording(args, meta)
    notifier = notifier_from_environment()
    if notifier.enabled or notifier.problem:
        get_logger().info("systemd notify", **notifier.describe())
    options = RunOptions(
        config=config, law=law, trajectory_name=trajectory.name, device=device, clock=emulator["clock"],
        true_params=emulator["true_params"], sim_faults=emulator["sim_faults"], sim_profile=sim_profile,
        sim_seed=emulator["sim_seed"],
        recorder=recorder,
        motion=motion,
        live_status=sys.stderr.isatty() and not args.json, notifier=notifier,
    )
    try:
        result = run_daemon(options)
        code, summary = result.code, summary_defaults(result.summary)
    except RasidctlError as exc:  # a deliberate refusal that escaped the run: its exit code
        code = exc.code
        summary = summary_defaults({"exit_reason": f"error: {exc}", "exit_code": code})
        sys.stderr.write(f"rasidctl run: error: {exc}\n")
    except Exception as exc:  # noqa: BLE001 - a bug: one line, the details in the log, still a summary
        code = ExitCode.INTERNAL
        summary = summary_defaults({"exit_reason": f"internal error: {type(exc).__name__}: {exc}", "exit_code": code})
        get_logger().error("internal error", traceback=traceback.format_exc())
        sys.stderr.write(f"rasidctl run: internal error (a bug, please report it): {type(exc).__name__}: {exc}\n")
    finally:
        if recorder is not None:
            recorder.close()  # normally closed already; never raises
    if device is None:
        summary["sim_profile"] = sim_profile
    if recorder is not None:
        summary.setdefault("telemetry", recorder.report())
        summary["record"] = str(recorder.path)
    if json_fd is not None:
        failed = write_and_close(json_fd, (json.dumps(plain(summary)) + "\n").encode())
        if failed:
            get_logger().warning("summary not written", path=str(json_path), detail=failed)
    log_run_end(get_logger(), summary)
    if args.json:
        json.dump(plain(summary), sys.stdout)
        sys.stdout.write("\n")
    else:
        print(summary_text(summary))
    return code
