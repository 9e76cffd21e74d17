"""``rasidctl plot``: paper-style figures from a CSV recording."""

from __future__ import annotations

import argparse

import numpy as np

from yamlconf import shorten
from rasidctl.runtime.recorders import read_recording

#: Longest figure title drawn [characters].
MAX_TITLE_CHARS = 200


def plain_title(text: str) -> str:
    """``text`` as a title matplotlib draws literally: one line, at most
    :data:`MAX_TITLE_CHARS`, ``$`` escaped (mathtext would parse, and may
    refuse, what lies between two of them, e.g. in a file name)."""
    return shorten(text, MAX_TITLE_CHARS).replace("$", r"\$")


def add_parser(commands) -> None:
    parser = commands.add_parser(
        "plot", help="draw tracking, error and force from a recording",
        description="Draw a recording written by 'simulate --csv' or 'run --record'.",
    )
    parser.add_argument("recording", metavar="FILE.csv|FILE.mcap")
    parser.add_argument("-o", "--output", required=True, metavar="FILE.png")
    parser.add_argument("--title", default=None)
    parser.set_defaults(run=run)


def score(data: dict) -> tuple[dict | None, str, int]:
    """The tip scores of a recording exactly as the run's summary computes them.

    The scored ticks are the rows with ``scored == 1`` (a daemon recording:
    the trajectory's ticks, as the summary scores them), else every row (a
    simulation). The tip is the ground truth when the recording has it
    (``true_x2``, a daemon run on the emulator), else its ``x2``. One
    definition of the scores: :func:`rasidctl.scores.tip_scores`.

    Returns
    -------
    scores, source, ticks
        ``scores`` is ``None`` when no scored tick has a value.
    """
    from rasidctl.scores import tip_scores

    rows = data["scored"] == 1 if "scored" in data else np.ones(len(data["t"]), dtype=bool)
    truth = "true_x2" in data
    tip = data["true_x2"] if truth else data["x2"]
    error = (tip - data["x_d"])[rows]
    error = error[~np.isnan(error)]  # a tick with no value (NaN) is not scored
    source = "true tip" if truth else ("estimated tip" if "cmd_tick" in data else "tip")
    return (tip_scores(error) if error.size else None), source, int(error.size)


def run(args: argparse.Namespace) -> int:
    from rasidctl.output import plots

    output = plots.check_figure_path(args.output)  # before reading or drawing anything
    data = read_recording(args.recording)
    scores, source, ticks = score(data)
    scored = (f"max tip error {scores['max_tip_error_mm']:.12g} mm, tip MSE {scores['tip_mse_mm2']:.12g} mm^2 "
              f"({source}, {ticks} ticks)") if scores else "no scored tick"
    if args.title:
        title = args.title
    elif scores:
        title = f"{args.recording}: max tip error {scores['max_tip_error_mm']:.3g} mm ({source})"
    else:
        title = f"{args.recording}: no scored tick"
    plots.plot_tracking(data["t"], data["x_d"], data["x1"], data["x2"], data["force"], output, plain_title(title))
    print(f"wrote {shorten(str(output))}: {scored}")
    return 0
