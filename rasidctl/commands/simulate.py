"""``rasidctl simulate``: the paper's offline simulations (levels 1 and 2)."""

from __future__ import annotations

import argparse
import sys

from rasidctl.commands.options import (DESIGN_FLAGS, add_design_options, add_trajectory_options, add_true_option,
                                       load_with_flags, true_plant)
from rasidctl.method.laws import LAWS
from rasidctl.output.plain import print_json
from rasidctl.output.recording import write_csv
from rasidctl.sim.loop import PD_MODELS, simulate_config
from rasidctl.method.trajectory import resolve

METRIC_LABELS = (
    ("max_tip_error_mm", "max tip error", "mm"),
    ("rms_tip_error_mm", "RMS tip error", "mm"),
    ("tip_mse_mm2", "tip MSE", "mm^2"),
    ("peak_force_N", "peak |force|", "N"),
    ("saturated_ticks", "ticks at the force limit", ""),
    ("overshoot_pct", "overshoot", "%"),
    ("base_oscillation_mm", "base oscillation", "mm"),
    ("switches", "gain switches", ""),
)


def add_parser(commands) -> None:
    parser = commands.add_parser(
        "simulate",
        help="offline simulation: level 1 (1 kHz), 2 (+ 10 kHz PD loop), 3 (+ sensors and estimator)",
        description="Simulate the VSC law against the model plant, with perfect state feedback "
        "(levels 1, 2) or on the multirate Kalman estimate from simulated sensors (level 3).",
    )
    parser.add_argument(
        "--level", type=int, choices=(1, 2, 3), default=1,
        help="1: 1 kHz perfect feedback; 2: + the 10 kHz PD loop; 3: + sensors and the Kalman estimator",
    )
    parser.add_argument(
        "--pd-model", choices=PD_MODELS, default="paper",
        help="level 2: 'paper' interpolates the force (as the paper), 'rasid' the setpoint (as the drive)",
    )
    parser.add_argument(
        "--controller", choices=LAWS, default="vsc-paper",
        help="control law (default vsc-paper: exactly the paper's; vsc is ours, see rasidctl/method/laws.py)",
    )
    add_trajectory_options(parser)
    add_design_options(parser)
    add_true_option(parser)
    parser.add_argument("--json", action="store_true", help="print the metrics as one JSON object")
    parser.add_argument("--csv", metavar="FILE", help="write every tick to a CSV recording")
    parser.add_argument("--plot", metavar="FILE.png", help="draw tip/base tracking, error and force")
    parser.add_argument("--plot-trajectory", metavar="FILE.png", help="draw the reference (Fig. 3)")
    parser.set_defaults(run=run)


def human_metrics(metrics: dict, title: str) -> str:
    lines = [title]
    for key, label, unit in METRIC_LABELS:
        value = metrics[key]
        text = f"{value:.4g}" if isinstance(value, float) else str(value)
        lines.append(f"  {label:<26} {text} {unit}".rstrip())
    if "estimation_rms" in metrics:
        rms = metrics["estimation_rms"]
        lines.append(
            f"  {'estimation RMS':<26} x1 {rms['x1_um']:.3g} um, x2 {rms['x2_um']:.3g} um, "
            f"v1 {rms['v1_mm_s']:.3g} mm/s, v2 {rms['v2_mm_s']:.3g} mm/s"
        )
        est = metrics["estimator"]
        lines.append(
            f"  {'camera frames':<26} {est['camera_fused']} fused, {est['camera_replayed']} by replay, "
            f"{est['camera_gated']} gated, {est['camera_missing']} missing; "
            f"outliers: encoder {est['encoder_outliers']}, accelerometer {est['accel_outliers']}"
        )
    if metrics.get("diverged"):
        lines.append("  DIVERGED: the tip left the ±10 m band; the run was stopped")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    if args.cycles is not None and args.cycles < 1:
        sys.stderr.write("rasidctl simulate: error: --cycles must be >= 1\n")
        return 2
    from rasidctl.output.plots import check_figure_path

    for figure in (args.plot, args.plot_trajectory):
        if figure:
            check_figure_path(figure)  # before the simulation, not after it
    config = load_with_flags(args, DESIGN_FLAGS)
    plant = true_plant(args)
    trajectory = resolve(args.trajectory, config, cycles=args.cycles)
    result = simulate_config(
        config, args.level, trajectory, true_params=plant, pd_model=args.pd_model, controller=args.controller
    )
    if args.csv:
        write_csv(args.csv, result.t, result.x_d, result.v_d, result.state, result.force, result.setpoint)
    if args.plot or args.plot_trajectory:
        from rasidctl.output import plots

        if args.plot:
            m = result.metrics
            plots.plot_tracking(
                result.t, result.x_d, result.state[:, 0], result.state[:, 1], result.force, args.plot,
                f"VSC, {result.label}, {trajectory.name}: max tip error {m['max_tip_error_mm']:.3g} mm",
            )
        if args.plot_trajectory:
            t, x_d, v_d, a_d = trajectory.sampled(config.rates.control_hz)
            plots.plot_trajectory(t, x_d, v_d, a_d, args.plot_trajectory)
    if args.json:
        print_json({"level": args.level, "controller": args.controller, "trajectory": trajectory.name,
                         **result.metrics}, sys.stdout)
    else:
        print(human_metrics(result.metrics, f"Simulation {result.label}, trajectory {trajectory.name} "
                                            f"({trajectory.duration:.3f} s)"))
    return 0
