"""``rasidctl sweep``: robustness (Table 3) and effort (r) studies."""

from __future__ import annotations

import argparse
import sys

from rasidctl.method import paper
from rasidctl.commands.options import (DESIGN_FLAGS, MAX_JOBS, add_design_options, add_trajectory_options, float_list,
                                       load_with_flags, positive_number, whole_number)
from rasidctl.output.plain import print_json
from rasidctl.sim.loop import PD_MODELS
from rasidctl.studies.effort import effort_sweep, r_grid
from rasidctl.studies.robustness import robustness_sweep
from rasidctl.method.trajectory import resolve


def _common(parser: argparse.ArgumentParser) -> None:
    add_trajectory_options(parser)
    add_design_options(parser)
    parser.add_argument(
        "--executor", metavar="SPEC", default="process",
        help="serial, process (all cores, default) or dask://HOST:PORT",
    )
    parser.add_argument("--jobs", type=whole_number(1, MAX_JOBS), metavar="N", help="worker processes (default: cores)")
    parser.add_argument("--json", action="store_true", help="print the result as one JSON object")


def add_parser(commands) -> None:
    parser = commands.add_parser("sweep", help="studies over many simulations")
    studies = parser.add_subparsers(dest="study", metavar="STUDY", parser_class=type(parser))
    studies.required = True

    robust = studies.add_parser(
        "robustness", help="Table 3: parameter ranges with max tip error < 1 mm",
        description="Scale each true plant parameter 10-200 %% with the design nominal.",
    )
    _common(robust)
    robust.add_argument("--level", type=int, choices=(1, 2), default=2, help="simulation level (default 2)")
    robust.add_argument("--step", type=positive_number, default=1.0, metavar="PCT", help="grid step in %% (default 1)")
    robust.add_argument("--threshold", type=positive_number, default=1.0, metavar="MM", help="max tip error bound")
    robust.add_argument("--plot", metavar="FILE.png", help="draw ours vs the paper's ranges")
    robust.set_defaults(run=run_robustness)

    effort = studies.add_parser(
        "effort", help="lower r until the force limit binds; best error at <= the limit",
        description="Run a log grid of the input weight r.",
    )
    _common(effort)
    effort.add_argument("--level", type=int, choices=(1, 2), default=1, help="simulation level (default 1)")
    effort.add_argument("--pd-model", choices=PD_MODELS, default="paper", help="level-2 PD model")
    effort.add_argument("--r-values", type=float_list, metavar="R1,R2,...", help="explicit r values")
    effort.set_defaults(run=run_effort)


def run_robustness(args: argparse.Namespace) -> int:
    config = load_with_flags(args, DESIGN_FLAGS)
    trajectory = resolve(args.trajectory, config, cycles=args.cycles)
    result = robustness_sweep(
        config, trajectory, step_pct=args.step, level=args.level, executor=args.executor,
        jobs=args.jobs, threshold_mm=args.threshold,
    )
    if args.plot:
        from rasidctl.output import plots

        plots.plot_robustness(result.ranges, paper.TABLE3_RANGES_PCT, args.plot, result.threshold_mm)
    if args.json:
        print_json(result.ranges, sys.stdout)
        return 0
    print(f"Robustness (level {result.level}, max tip error < {result.threshold_mm:g} mm, "
          f"grid {args.step:g} %, trajectory {trajectory.name})")
    print("| parameter | paper | rasidctl |")
    print("|---|---|---|")
    for name, ours in result.ranges.items():
        lo, hi = paper.TABLE3_RANGES_PCT[name]
        ours_text = "nominal fails" if ours is None else f"{ours[0]:g} %–{ours[1]:g} %"
        print(f"| {name} | {lo} %–{hi} % | {ours_text} |")
    return 0


def run_effort(args: argparse.Namespace) -> int:
    config = load_with_flags(args, DESIGN_FLAGS)
    trajectory = resolve(args.trajectory, config, cycles=args.cycles)
    rs = args.r_values if args.r_values else r_grid()
    if any(not r > 0 for r in rs):
        sys.stderr.write("rasidctl sweep effort: error: --r-values must all be > 0\n")
        return 2
    result = effort_sweep(config, trajectory, rs, level=args.level, pd_model=args.pd_model,
                          executor=args.executor, jobs=args.jobs)
    if args.json:
        print_json(result, sys.stdout)
        return 0
    print(f"Effort sweep (level {args.level}, trajectory {trajectory.name})")
    print("| r | max tip error [mm] | peak force [N] | ticks at limit |")
    print("|---:|---:|---:|---:|")
    for run in result["runs"]:
        if "error" in run:
            print(f"| {run['r']:.3g} | design failed | | |")
        else:
            flag = " (diverged)" if run["diverged"] else ""
            print(f"| {run['r']:.3g} | {run['max_tip_error_mm']:.4g}{flag} | {run['peak_force_N']:.4g} | {run['saturated_ticks']} |")
    best = result["best"]
    print("best within the force limit: " + (
        "none" if best is None else f"r = {best['r']:.3g}: {best['max_tip_error_mm']:.4g} mm at {best['peak_force_N']:.4g} N"))
    return 0
