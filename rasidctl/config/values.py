"""rasidctl's own value parsers, beside the generic ones of :mod:`yamlconf.values`.

Each parser takes a raw YAML value and returns the converted value or raises
:class:`~yamlconf.values.Invalid` with a phrase saying what was expected; the
schema engine (:mod:`yamlconf.schema`) turns that into an error naming source
and key. These know the controller's domain: weight matrices of the surface
design, z-plane poles, travel limits, SCHED_FIFO priorities, CPU lists.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from yamlconf.values import Invalid, Parser, number, real, vector

#: Largest magnitude of a weight-matrix element (Q of the surface design).
MAX_WEIGHT = 1e12


def weight_matrix(order: int) -> Parser:
    """A symmetric positive semi-definite, non-zero weight matrix.

    Accepts the diagonal as a list of ``order`` numbers, or the full matrix as
    a list of ``order`` rows; every element within ``±MAX_WEIGHT``.
    Returned as a tuple of row tuples.
    """
    expected = (
        f"a list of {order} non-negative numbers (the diagonal) or a symmetric "
        f"positive semi-definite {order}x{order} matrix, not all zero, elements at most {MAX_WEIGHT:g}"
    )
    element = number(ge=-MAX_WEIGHT, le=MAX_WEIGHT)

    def parse(value: Any) -> tuple:
        if not isinstance(value, (list, tuple)) or len(value) != order:
            raise Invalid(expected)
        try:
            if all(isinstance(row, (list, tuple)) for row in value):
                rows = [vector(order, element, "numbers")(row) for row in value]
                matrix = np.array(rows, dtype=float)
            else:
                matrix = np.diag([element(item) for item in value])
        except Invalid:
            raise Invalid(expected) from None
        if not np.allclose(matrix, matrix.T, rtol=0.0, atol=1e-12 * max(1.0, np.abs(matrix).max())):
            raise Invalid(expected + " (it is not symmetric)")
        eig = np.linalg.eigvalsh(matrix)
        if eig.min() < -1e-12 * max(1.0, abs(eig).max()):
            raise Invalid(expected + f" (smallest eigenvalue {eig.min():.3g})")
        if not np.any(matrix):
            raise Invalid(expected + " (it is all zero)")
        return tuple(tuple(float(x) for x in row) for row in matrix)

    return parse


def z_poles(count: int) -> Parser:
    """``count`` z-plane poles inside the unit circle, real or as [re, im]."""
    expected = (
        f"a list of {count} poles inside the unit circle, each a number or "
        "[re, im]; complex poles in conjugate pairs"
    )

    def parse(value: Any) -> tuple:
        if not isinstance(value, (list, tuple)) or len(value) != count:
            raise Invalid(expected)
        poles = []
        try:
            for item in value:
                if isinstance(item, (list, tuple)):
                    re, im = vector(2, real, "numbers")(item)
                    poles.append(complex(re, im))
                else:
                    poles.append(complex(real(item), 0.0))
        except Invalid:
            raise Invalid(expected) from None
        if any(abs(p) >= 1.0 for p in poles):
            raise Invalid(expected + " (a pole has |z| >= 1)")
        if sorted((p.real, p.imag) for p in poles) != sorted((p.real, -p.imag) for p in poles):
            raise Invalid(expected + " (complex poles must come in conjugate pairs)")
        return tuple(poles)

    return parse


def travel(value: Any) -> tuple:
    lo, hi = vector(2, number(), "numbers")(value)
    if not lo < 0.0 < hi:
        raise Invalid("[min, max] with min < 0 < max [m, relative to the start position]")
    return (lo, hi)


def priority(value: Any) -> int:
    """A SCHED_FIFO priority: a whole number from 1 to 99."""
    if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= 99:
        raise Invalid("a whole number from 1 to 99 (SCHED_FIFO priority)")
    return int(value)


def cpu_list(value: Any) -> tuple:
    """A non-empty list of distinct CPU numbers (whole numbers >= 0)."""
    expected = "a non-empty list of distinct CPU numbers (whole numbers >= 0), e.g. [1]"
    if not isinstance(value, (list, tuple)) or not value:
        raise Invalid(expected)
    if any(isinstance(c, bool) or not isinstance(c, int) or c < 0 for c in value) or len(set(value)) != len(value):
        raise Invalid(expected)
    return tuple(int(c) for c in value)
