"""Conversion of results to plain JSON-ready data.

numpy arrays become (nested) lists, numpy scalars plain Python numbers, and
complex numbers ``[re, im]`` pairs, so ``json.dumps`` works on any result.
"""

from __future__ import annotations

import json
import math
from typing import IO, Any

import numpy as np


def plain(value: Any) -> Any:
    """Recursively convert ``value`` to JSON-ready builtins."""
    if isinstance(value, dict):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return plain(value.tolist())
    if isinstance(value, (complex, np.complexfloating)):
        return [float(value.real), float(value.imag)]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value)
    return value


def _finite(value: Any) -> Any:
    """JSON has no NaN or infinity: ``None`` instead."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    return value


def strict_json(value: Any, *, compact: bool = True) -> str:
    """``value`` as one line of strict JSON: numpy values as builtins (:func:`plain`), a
    non-finite float as ``null``, anything else JSON cannot hold as its ``str``.

    ``compact`` drops the blanks after ``,`` and ``:`` (the service's wire); without it the
    text is what the commands print with ``--json`` and what a run's summary file holds.
    """
    separators = (",", ":") if compact else (", ", ": ")
    data = plain(value)
    try:
        return json.dumps(data, allow_nan=False, separators=separators, default=str)
    except ValueError:  # a NaN or an infinity somewhere (rare: done only then)
        return json.dumps(_finite(data), allow_nan=False, separators=separators, default=str)


def print_json(value: Any, stream: IO[str]) -> None:
    """Print ``value`` as one line of strict JSON (a command's ``--json``): the same text a
    run's summary file holds (:func:`strict_json` without ``compact``)."""
    stream.write(strict_json(value, compact=False) + "\n")
