"""``rasidctl run``: the 1 kHz controller daemon.

With no ``--device`` (and no ``runtime.device`` in the configuration) it
starts the built-in emulator on a pty, drives it and scores the run on the
emulator's ground truth.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys

from rasidctl import exitcodes
from rasidctl.commands.options import add_config_option, add_true_option, load_with_flags, true_plant
from rasidctl.commands.simulate import add_trajectory_options
from rasidctl.laws import LAWS, build_law
from rasidctl.logs import configure
from rasidctl.plain import plain
from rasidctl.trajectory import resolve

RUN_FLAGS = [("--device", "device", lambda v: {"runtime": {"device": v}})]
#: Link-loss timeout with the embedded realtime emulator [s] (docs/emulator.md).
EMBEDDED_LINK_TIMEOUT = 0.25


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
    parser.add_argument("--record", metavar="FILE.csv", help="record every tick to a CSV file")
    parser.add_argument("--json", action="store_true", help="print the summary as one JSON object on stdout")
    emulator = parser.add_argument_group("embedded emulator (no --device)")
    emulator.add_argument("--clock", choices=("realtime", "lockstep"), default="realtime",
                          help="emulator clock: realtime (default) or lockstep (deterministic)")
    add_true_option(emulator)
    emulator.add_argument("--sim-fault", action="append", metavar="SPEC", default=[],
                          help="inject an emulator fault, e.g. corrupt:rate=0.001 (see docs/emulator.md)")
    parser.set_defaults(run=run)


def _summary_text(summary: dict) -> str:
    lines = [f"exit: {summary.get('exit_reason')} (code {summary.get('exit_code')})"]
    for key, label, unit in (
        ("max_tip_error_mm", "max tip error", "mm"), ("rms_tip_error_mm", "RMS tip error", "mm"),
        ("tip_mse_mm2", "tip MSE", "mm^2"), ("peak_force_N", "peak |force|", "N"),
        ("ticks", "ticks", ""), ("missed_ticks", "missed ticks", ""), ("delay_ticks", "loop delay", "ticks"),
        ("reply_latency_us_p50", "reply latency p50", "us"), ("reply_latency_us_p99", "reply latency p99", "us"),
    ):
        if summary.get(key) is not None:
            value = summary[key]
            text = f"{value:.4g}" if isinstance(value, float) else str(value)
            lines.append(f"  {label:<22} {text} {unit}".rstrip())
    if summary.get("scored_on"):
        lines.append(f"  scored on the {summary['scored_on']}")
    for fault in summary.get("faults", []):
        lines.append(f"  drive fault: {fault}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from rasidctl.runtime.daemon import RunOptions, run as run_daemon, summary_defaults

    configure()
    config = load_with_flags(args, RUN_FLAGS)
    device = config.runtime.device
    if device is not None and (args.true or args.sim_fault or args.clock != "realtime"):
        sys.stderr.write("rasidctl run: error: --clock, --true and --sim-fault apply to the emulator only, "
                         "not with --device\n")
        return exitcodes.USAGE
    if args.cycles is not None and args.cycles < 1:
        sys.stderr.write("rasidctl run: error: --cycles must be >= 1\n")
        return exitcodes.USAGE
    true_params = []
    if args.true:
        plant = true_plant(args, config)  # validates names and values
        true_params = [(name, getattr(plant, name)) for name, _ in args.true]
    if device is None and args.clock == "realtime" and config.runtime.link_timeout < EMBEDDED_LINK_TIMEOUT:
        # the emulator is another process on this (possibly shared, freezing)
        # machine: its own stalls of tens of ms are not a lost link
        config = dataclasses.replace(
            config, runtime=dataclasses.replace(config.runtime, link_timeout=EMBEDDED_LINK_TIMEOUT)
        )
    trajectory = resolve(args.trajectory, config, cycles=args.cycles)
    law = build_law(config, args.controller, trajectory)
    options = RunOptions(
        config=config, law=law, trajectory_name=trajectory.name, device=device, clock=args.clock,
        true_params=true_params, sim_faults=args.sim_fault, record=args.record,
        live_status=sys.stderr.isatty() and not args.json,
    )
    result = run_daemon(options)
    summary = summary_defaults(result.summary)
    if args.json:
        json.dump(plain(summary), sys.stdout)
        sys.stdout.write("\n")
    else:
        print(_summary_text(summary))
    return result.code
