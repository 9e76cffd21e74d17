"""What the steps of a report share: configuration, settings, progress, traces."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from rasidctl.config import Config
from rasidctl.reproduce.progress import Progress
from rasidctl.reproduce.settings import Settings
from rasidctl.method.trajectory import Trajectory

#: Scores of a simulation kept in the report's data (see rasidctl.scores).
METRIC_KEYS = (
    "max_tip_error_mm", "rms_tip_error_mm", "tip_mse_mm2", "peak_force_N", "saturated_ticks",
    "overshoot_pct", "base_oscillation_mm", "switches", "diverged",
)


@dataclass
class Context:
    """The state of one ``reproduce`` run.

    Attributes
    ----------
    traces : dict
        Time series for the figures, by name (not written to the JSON):
        each a dict of arrays (``t``, ``x_d``, ``x1``, ``x2``, ``force``) and
        a ``title``.
    """

    config: Config
    settings: Settings
    progress: Progress
    trajectory: Trajectory
    traces: dict = field(default_factory=dict)


def finite(value):
    """A number as JSON-safe data: ``inf``/``nan`` become ``None`` (a diverged run)."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def clean(value):
    """Recursively replace non-finite floats by ``None`` (strict JSON)."""
    if isinstance(value, dict):
        return {k: clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [clean(v) for v in value]
    return finite(value)


def summary(metrics: dict) -> dict:
    """The report's subset of a simulation's metrics (plus its estimation RMS at level 3)."""
    out = {key: metrics[key] for key in METRIC_KEYS if key in metrics}
    if "estimation_rms" in metrics:
        out["estimation_rms"] = dict(metrics["estimation_rms"])
    return clean(out)


def trace(result, title: str) -> dict:
    """The arrays of a :class:`rasidctl.sim.loop.SimResult` that the figures draw."""
    return {"t": result.t, "x_d": result.x_d, "x1": result.state[:, 0], "x2": result.state[:, 1],
            "force": result.force, "title": title}
