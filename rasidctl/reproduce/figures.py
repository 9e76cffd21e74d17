"""The report's PNG figures (matplotlib, headless Agg backend).

Figures 3–6 and Table 3 are drawn by :mod:`rasidctl.output.plots` (the same
figures as ``simulate --plot`` and ``sweep robustness --plot``); Figure 8's
equivalent and the delay study are drawn here.  Every function returns the
path it wrote.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rasidctl.method import paper
from rasidctl.output import plots
from rasidctl.output.plots import pyplot, save_figure

#: File names of the figures, by key (all under ``DIR/figures/``).
FIGURES = {
    "fig3": "fig3_trajectory.png",
    "fig4_level1_initial": "fig4_level1_initial.png",
    "fig4_level2_best": "fig4_level2_best.png",
    "fig5_level3_estimated": "fig5_level3_estimated.png",
    "fig6_level2_base_velocity_penalised": "fig6_level2_base_velocity_penalised.png",
    "table3": "table3_robustness.png",
    "fig8": "fig8_hil_comparison.png",
    "delay": "delay_tracking_error.png",
    "bakeoff": "bakeoff_tip_mse.png",
}

_LAW_LABELS = {"pd-paper": "PD (the paper's baseline)", "vsc-paper": "VSC, the paper's law", "lqr": "LQR", "vsc": "VSC, ours"}
_LAW_COLOURS = {"pd-paper": "0.45", "vsc-paper": "C3", "lqr": "C2", "vsc": "C0"}


def check_matplotlib() -> None:
    """Raise :class:`rasidctl.output.plots.PlotError` now if figures cannot be drawn."""
    pyplot()


def _mse(run: dict) -> float:
    value = run.get("tip_mse_mm2")
    return float("nan") if value is None or run.get("exit_code") not in (0, None) else float(value)


def plot_hil(hil: dict, offline_traces: dict, path: Path) -> Path:
    """Figure 8's equivalent: tip MSE of each law in the loop, and offline tip errors."""
    plt = pyplot()
    fig, (bars, lines) = plt.subplots(1, 2, figsize=(11, 5.0), gridspec_kw={"width_ratios": [1, 1.3]})
    masses = hil["masses"]
    width = 0.8 / len(hil["laws"])
    x = np.arange(len(masses))
    for i, law in enumerate(hil["laws"]):
        name = law["controller"]
        values = [_mse(run) for run in law["runs"]]
        bars.bar(x + (i - (len(hil["laws"]) - 1) / 2) * width, values, width, label=_LAW_LABELS[name],
                 color=_LAW_COLOURS[name])
    nominal = masses[0]
    bars.set_xticks(x, ["nominal" if m == nominal else f"m2 +{100 * (m / nominal - 1):.1f} %" for m in masses])
    bars.set_yscale("log")
    bars.set_ylabel("tip MSE [mm²] (emulator ground truth)")
    bars.set_title("Daemon against the emulator (lockstep)")
    bars.grid(alpha=0.3, axis="y", which="both")
    bars.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=2)
    for name, data in offline_traces.items():
        lines.plot(data["t"], 1e3 * np.asarray(data["error"]), lw=0.9, label=_LAW_LABELS[name],
                   color=_LAW_COLOURS[name])
    lines.set_xlabel("t [s]")
    lines.set_ylabel("tip error x2 − x_d [mm]")
    lines.set_title("Tip error, nominal tip (offline level 3, drive PD)")
    lines.grid(alpha=0.3)
    lines.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=4)
    fig.suptitle("PD vs LQR vs VSC (cf. paper Fig. 8)")
    fig.tight_layout()
    return save_figure(fig, path)


def _curve_label(curve: dict) -> str:
    name = curve["controller"]
    if name == "pd-paper":
        return _LAW_LABELS[name]
    return f"{_LAW_LABELS[name]}, " + ("whole ticks predicted over" if curve["compensate"] else "delay ignored")


def _draw_curves(ax, sweep: dict, threshold: float, styles: bool) -> None:
    for curve in sweep["curves"]:
        errors = [np.nan if r["max_tip_error_mm"] is None else r["max_tip_error_mm"] for r in curve["runs"]]
        style = "-" if curve["compensate"] or curve["controller"] == "pd-paper" or not styles else "--"
        ax.plot(sweep["delays_ms"], errors, style, marker="o", ms=4, color=_LAW_COLOURS[curve["controller"]],
                label=_curve_label(curve))
    ax.axhline(threshold, color="k", lw=0.8, ls=":")
    ax.set_yscale("log")
    ax.grid(alpha=0.3, which="both")


def plot_delay(delay: dict, path: Path) -> Path:
    """Max tip error against loop delay (log scale), and against un-modelled delay."""
    plt = pyplot()
    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 5.2))
    threshold = delay["threshold_mm"]
    _draw_curves(left, delay["loop"], threshold, styles=True)
    left.set_xlabel("closed-loop delay [ms]")
    left.set_ylabel("max tip error [mm]")
    left.set_title("Loop delay (level 3, drive PD)")
    left.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=2)
    _draw_curves(right, delay["unmodelled"], threshold, styles=False)
    right.set_xlabel("un-modelled delay [ms]")
    right.set_title("Delay that nothing predicts over")
    right.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=2)
    fig.suptitle(f"Tracking error vs delay (dotted: {threshold:g} mm)")
    fig.tight_layout()
    return save_figure(fig, path)


def plot_bakeoff(bakeoff: dict, path: Path) -> Path:
    """Tip MSE of every law in every column of the bake-off (log scale; a trip: no bar, an ×)."""
    plt = pyplot()
    profiles, plants, laws = bakeoff["profiles"], bakeoff["plants"], bakeoff["controllers"]
    fig, axes = plt.subplots(1, len(profiles), figsize=(7.5 * len(profiles), 5.2), sharey=True, squeeze=False)
    width = 0.8 / len(laws)
    x = np.arange(len(plants))
    runs = {(r["cell"]["controller"], r["cell"]["profile"], r["cell"]["plant"]): r for r in bakeoff["runs"]
            if r["cell"]["misset"] is None}
    values = {(law, profile): [_mse(runs.get((law, profile, p), {"exit_code": None})) for p in plants]
              for law in laws for profile in profiles}
    finite = [v for vs in values.values() for v in vs if np.isfinite(v)]
    floor = 0.5 * min(finite) if finite else 1.0  # where a tripped run's × goes
    for ax, profile in zip(axes[0], profiles):
        for i, law in enumerate(laws):
            offset = x + (i - (len(laws) - 1) / 2) * width
            colour = "C0" if law == "vsc" else f"C{1 + i % 9}"
            here = values[(law, profile)]
            ax.bar(offset, here, width, label=law, color=colour, edgecolor="k" if law == "vsc" else None)
            failed = [o for o, v in zip(offset, here) if not np.isfinite(v)]
            ax.plot(failed, [floor] * len(failed), "x", color=colour, ms=6)
        ax.set_xticks(x, [plant.replace(", ", ",\n") for plant in plants], fontsize=7)
        ax.set_yscale("log")
        ax.set_title(f"{profile} drive")
        ax.grid(alpha=0.3, axis="y", which="both")
    axes[0][0].set_ylabel("tip MSE [mm²] (emulator ground truth; ×: tripped)")
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, fontsize=8, ncol=min(len(laws), 9), loc="lower center")
    fig.suptitle("The bake-off: every law in the loop (lockstep)")
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    return save_figure(fig, path)


def draw_all(ctx, data: dict, figure_dir: Path) -> dict:
    """Every figure of the report into ``figure_dir``; ``{key: file name}``."""
    figure_dir.mkdir(parents=True, exist_ok=True)
    config = ctx.config
    t, x_d, v_d, a_d = ctx.trajectory.sampled(config.rates.control_hz)
    plots.plot_trajectory(t, x_d, v_d, a_d, figure_dir / FIGURES["fig3"])
    for key in ("fig4_level1_initial", "fig4_level2_best", "fig5_level3_estimated",
                "fig6_level2_base_velocity_penalised"):
        tr = ctx.traces[key]
        plots.plot_tracking(tr["t"], tr["x_d"], tr["x1"], tr["x2"], tr["force"], figure_dir / FIGURES[key],
                            tr["title"])
    table3 = ctx.traces["table3"]
    plots.plot_robustness(table3.ranges, paper.TABLE3_RANGES_PCT, figure_dir / FIGURES["table3"],
                          table3.threshold_mm)
    plot_hil(data["hil"], ctx.traces["laws_offline"], figure_dir / FIGURES["fig8"])
    plot_delay(data["delay"], figure_dir / FIGURES["delay"])
    plot_bakeoff(data["bakeoff"], figure_dir / FIGURES["bakeoff"])
    return dict(FIGURES)
