"""``rasidctl replay``: re-run a daemon recording's raw inputs offline through the same loop."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from rasidctl.commands.options import DESIGN_FLAGS, add_design_options, load_with_flags
from rasidctl.config import load_config, tuned_section
from rasidctl.errors import ExitCode
from rasidctl.method.laws import LAWS
from rasidctl.output.plain import print_json
from rasidctl.runtime.framelog import SUFFIX, frames_path_for
from rasidctl.runtime.records import FrameLogError
from rasidctl.runtime.recorders import is_mcap, open_frame_log


def add_parser(commands) -> None:
    parser = commands.add_parser(
        "replay", help="re-run a daemon recording's inputs through the same control loop",
        description="Feed a run's frame log (every SENSOR and CAMERA frame as received, in order, the "
        "start, stop requests and outside trips) to a new control loop and compare its setpoints with "
        "the recorded ones: with the recorded law and configuration they are equal (0 um). With another "
        "--controller or design flags it shows what that law would have commanded on the same data: open "
        "loop, the plant never saw those commands (docs/recording.md).",
    )
    parser.add_argument("recording", metavar="RECORDING",
                        help=f"the run's frame log ({SUFFIX}), its CSV with the frame log beside it, "
                             "or its MCAP recording (.mcap)")
    parser.add_argument("--controller", choices=LAWS, default=None,
                        help="another law (default: the recorded one); its tuned values apply")
    add_design_options(parser)
    parser.add_argument("--json", action="store_true", help="print the result as one JSON object")
    parser.set_defaults(run=run)


def _frame_log(text: str) -> Path:
    """The recording to replay: a frame log, an MCAP file, or the frame log beside a CSV."""
    path = Path(text)
    if path.suffix == SUFFIX or is_mcap(path):
        return path
    beside = frames_path_for(path)
    if not beside.exists():
        raise FrameLogError(f"{text}: no frame log {beside.name} beside it (recorded by rasidctl run "
                            "--record or --record-dir since the frame log exists)")
    return beside


def _config(args: argparse.Namespace, path: Path):
    """The recorded configuration (or ``--config``'s), the other law's tuned values, the design flags."""
    from rasidctl.runtime.replay import recorded_config

    if args.config is not None:
        return load_with_flags(args, DESIGN_FLAGS)
    with open_frame_log(path) as log:
        meta = log.meta
    base = recorded_config(meta, str(path))
    layers = []
    if args.controller is not None and args.controller != meta.get("controller"):
        layers.append((f"defaults (tuned.{args.controller})", tuned_section(args.controller)))
    for flag, attribute, build in DESIGN_FLAGS:
        value = getattr(args, attribute, None)
        if value is not None:
            layers.append((f"command line ({flag})", build(value)))
    if not layers:
        return None  # the recorded configuration itself
    from rasidctl.config import config_to_dict

    return load_config(overrides=[(f"{path} (recorded configuration)", config_to_dict(base)), *layers])


def _text(result: dict) -> str:
    lines = [f"replay of {result['recording']} ({result['controller']}"
             + (", OPEN LOOP: the plant never saw these commands)" if result["open_loop"] else ")")]
    lines.append(f"  {'reads, ticks':<26} {result['reads']}, {result['ticks']}")
    lines.append(f"  {'loop ended':<26} {result['exit_reason']}")
    lines.append(f"  {'setpoints compared':<26} {result['setpoints_compared']}, "
                 f"{result['setpoints_differing']} differ")
    lines.append(f"  {'max setpoint difference':<26} {result['max_setpoint_diff_um']:.6g} um, "
                 f"force {result['max_force_diff_N']:.6g} N")
    if result["first_difference"]:
        lines.append(f"  {'first difference':<26} {result['first_difference']}")
    if result.get("tip_mse_mm2") is not None:
        lines.append(f"  {'tip MSE (estimate)':<26} {result['tip_mse_mm2']:.4g} mm^2 over "
                     f"{result['scored_ticks']} ticks")
    if result["truncated"]:
        lines.append("  the frame log ends in a cut record (the run was killed): replayed up to it")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from rasidctl.runtime.replay import replay

    path = _frame_log(args.recording)
    config = _config(args, path)
    result = replay(path, args.controller, config).as_dict()
    if args.json:
        print_json(result, sys.stdout)
    else:
        print(_text(result))
    exact = result["setpoints_differing"] == 0 and not result["extra_writes"] and not result["missing_writes"]
    # a replay of the recorded law that does not reproduce the run is a failure (a bug, or another rasidctl)
    return ExitCode.OK if result["open_loop"] or exact else ExitCode.INTERNAL
