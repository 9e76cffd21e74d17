"""``rasidctl reproduce``: every result of the paper with this project, and ours, in one report."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from rasidctl.commands.options import MAX_JOBS, whole_number


def add_parser(commands) -> None:
    parser = commands.add_parser(
        "reproduce",
        help="regenerate the paper's tables and figures, and ours, into one report",
        description="Run the design, the offline simulations (levels 1-3, effort, Table 3), the control laws, "
        "the delay study and the daemon against the emulator; write DIR/report.md, DIR/results.json and "
        "DIR/figures/*.png. Progress on stderr.",
    )
    parser.add_argument("--out", default="report", metavar="DIR", help="output directory (default: ./report)")
    parser.add_argument("--quick", action="store_true",
                        help="coarser Table 3 grid, fewer delay points, one realtime run, a smaller bake-off "
                             "(about 2 minutes on 2 cores)")
    parser.add_argument("--report", default="report.md", metavar="NAME",
                        help="file name of the report inside DIR (default report.md)")
    parser.add_argument("--jobs", type=whole_number(1, MAX_JOBS), metavar="N",
                        help="parallel simulation processes (default: cores); daemon runs go one at a time")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from rasidctl.reproduce import reproduce
    from rasidctl.reproduce.fmt import ok

    data = reproduce(args.out, quick=args.quick, jobs=args.jobs, report_name=args.report)
    failed = [law["controller"] for law in data["hil"]["laws"] for r in law["runs"] if not ok(r)]
    if failed:
        sys.stderr.write(f"rasidctl reproduce: warning: {len(failed)} lockstep daemon run(s) failed; "
                         f"logs in {Path(args.out) / 'logs'}\n")
    print(f"{Path(args.out) / args.report}: {data['meta']['mode']} report in {data['meta']['wall_time_s']:g} s")
    return 0
