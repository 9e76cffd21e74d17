"""Paper-style figures (matplotlib, headless Agg backend).

``matplotlib`` is an optional dependency (``pip install 'rasidctl[plot]'``);
asking for a figure without it is a clear error, not an ImportError.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

import numpy as np

from yamlconf import shorten
from rasidctl.errors import InputError

#: File formats a figure may be written in: those matplotlib writes with its
#: own backends or Pillow, without LaTeX (pgf) or optional codecs (avif).
FIGURE_FORMATS = ("png", "pdf", "svg", "svgz", "eps", "ps", "jpg", "jpeg", "tif", "tiff")


class PlotError(InputError):
    """A figure cannot be drawn (matplotlib missing, unwritable path)."""


def check_figure_path(path: str | Path) -> Path:
    """Refuse a figure path before anything is drawn: the name must end in one
    of :data:`FIGURE_FORMATS`, and an existing path must be a regular file
    (not a directory, FIFO or device, which matplotlib would write beside or
    block on)."""
    path = Path(path)
    shown = shorten(str(path))
    suffix = path.suffix.lower().lstrip(".")
    if suffix not in FIGURE_FORMATS:
        got = f"'.{shorten(suffix, 20)}'" if suffix else "no extension"
        raise PlotError(f"{shown}: a figure file name must end in one of "
                        f"{', '.join('.' + f for f in FIGURE_FORMATS)} (got {got})")
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        return path
    except (OSError, ValueError) as exc:
        raise PlotError(f"cannot write {shown}: {getattr(exc, 'strerror', None) or exc}") from None
    if not stat.S_ISREG(mode):
        kind = "a directory" if stat.S_ISDIR(mode) else "not a regular file"
        raise PlotError(f"cannot write {shown}: it is {kind}, expected a figure file")
    return path


def pyplot():
    """``matplotlib.pyplot`` on the headless Agg backend; :class:`PlotError`
    (one line naming the extra to install) without matplotlib."""
    try:
        import matplotlib
    except ImportError:
        raise PlotError("figures need matplotlib: pip install 'rasidctl[plot]'") from None
    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path: str | Path) -> Path:
    """Write ``fig`` in the format its extension names (:func:`check_figure_path`)
    and close it; :class:`PlotError` naming the path on failure."""
    try:
        path = check_figure_path(path)
        fig.savefig(path, dpi=110, format=path.suffix.lower().lstrip("."))
    except OSError as exc:
        raise PlotError(f"cannot write {shorten(str(path))}: {exc.strerror or exc}") from None
    finally:
        import matplotlib.pyplot as plt

        plt.close(fig)
    return path


def plot_trajectory(t, x_d, v_d, a_d, path: str | Path, title: str = "Desired trajectory (cf. paper Fig. 3)") -> Path:
    """Position, velocity and acceleration of the reference against time."""
    plt = pyplot()
    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(7, 6))
    for ax, values, label in zip(axes, (1e3 * x_d, v_d, a_d), ("x_d [mm]", "v_d [m/s]", "a_d [m/s²]")):
        ax.plot(t, values, lw=1.2)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].set_title(title)
    axes[-1].set_xlabel("t [s]")
    fig.tight_layout()
    return save_figure(fig, path)


def plot_tracking(t, x_d, x1, x2, force, path: str | Path, title: str) -> Path:
    """Tip and base against the reference, tip error, and force (cf. Figs. 4–7)."""
    plt = pyplot()
    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(7, 7))
    axes[0].plot(t, 1e3 * x_d, "k--", lw=1.0, label="desired x_d")
    axes[0].plot(t, 1e3 * x2, lw=1.2, label="tip x2")
    axes[0].plot(t, 1e3 * x1, lw=0.8, alpha=0.7, label="base x1")
    axes[0].set_ylabel("position [mm]")
    axes[0].legend(loc="upper right", fontsize=8)
    axes[1].plot(t, 1e3 * (x2 - x_d), lw=1.0)
    axes[1].set_ylabel("tip error [mm]")
    axes[2].plot(t, force, lw=0.8)
    axes[2].set_ylabel("force [N]")
    axes[2].set_xlabel("t [s]")
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[0].set_title(title)
    fig.tight_layout()
    return save_figure(fig, path)


def plot_robustness(ranges: dict, paper_ranges: dict, path: str | Path, threshold_mm: float) -> Path:
    """Table 3 as horizontal bars: paper's range vs ours per parameter."""
    plt = pyplot()
    names = list(ranges)
    fig, ax = plt.subplots(figsize=(7, 4))
    y = np.arange(len(names))
    for i, name in enumerate(names):
        if name in paper_ranges:
            lo, hi = paper_ranges[name]
            ax.barh(y[i] + 0.18, hi - lo, left=lo, height=0.34, color="0.7", label="paper" if i == 0 else None)
        if ranges[name] is not None:
            lo, hi = ranges[name]
            ax.barh(y[i] - 0.18, hi - lo, left=lo, height=0.34, color="C0", label="rasidctl" if i == 0 else None)
    ax.axvline(100.0, color="k", lw=0.8)
    ax.set_yticks(y, names)
    ax.set_xlabel(f"% of nominal with max tip error < {threshold_mm:g} mm")
    ax.set_xlim(0, 210)
    ax.legend(loc="lower right", fontsize=8)
    ax.set_title("Robustness to plant parameters (cf. paper Table 3)")
    fig.tight_layout()
    return save_figure(fig, path)
