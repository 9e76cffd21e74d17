"""Value parsers of the configuration schema (used by :mod:`rasidctl.config`).

Each parser takes a raw YAML value and returns the converted value or raises
:class:`Invalid` with a phrase saying what was expected; the schema turns
that into a :class:`~rasidctl.errors.ConfigError` naming source and key.
"""

from __future__ import annotations

import math
import os
from typing import Any, Callable

import numpy as np

from rasidctl.config.files import brief

# --------------------------------------------------------------------------
# Value parsers.  Each takes the raw YAML value and returns the converted one
# or raises Invalid with a phrase describing what was expected.
# --------------------------------------------------------------------------


class Invalid(Exception):
    """A value does not match its field; the message is the expectation."""


Parser = Callable[[Any], Any]


def describe(value: Any) -> str:
    """The value quoted for an error message: one line, at most ~80 characters,
    in work bounded whatever the value (:func:`rasidctl.config.files.brief`)."""
    return brief(value)


def real(value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise Invalid("a number")
    number = float(value)
    if not math.isfinite(number):
        raise Invalid("a finite number")
    return number


def number(
    *, gt: float | None = None, ge: float | None = None, le: float | None = None, unit: str = ""
) -> Parser:
    """A finite real number with optional bounds (``gt``, ``ge``, ``le``)."""
    bounds = []
    if gt is not None:
        bounds.append(f"> {gt:g}")
    if ge is not None:
        bounds.append(f">= {ge:g}")
    if le is not None:
        bounds.append(f"<= {le:g}")
    suffix = f" [{unit}]" if unit else ""
    expected = "a number" + (" " + " and ".join(bounds) if bounds else "") + suffix

    def parse(value: Any) -> float:
        try:
            number_ = real(value)
        except Invalid as exc:
            raise Invalid(expected if str(exc) == "a number" else str(exc)) from None
        # a number out of range is told the bound it crossed
        if gt is not None and not number_ > gt:
            raise Invalid(f"a number > {gt:g}{suffix}")
        if ge is not None and not number_ >= ge:
            raise Invalid(f"a number >= {ge:g}{suffix}")
        if le is not None and not number_ <= le:
            raise Invalid(f"a number <= {le:g}{suffix}")
        return number_

    return parse


def integer(*, ge: int | None = None, le: int | None = None, unit: str = "") -> Parser:
    """A whole number (YAML int, not bool) with optional bounds ``ge``, ``le``."""
    bounds = [f">= {ge}"] if ge is not None else []
    bounds += [f"<= {le}"] if le is not None else []
    expected = "a whole number" + (" " + " and ".join(bounds) if bounds else "")
    expected += f" [{unit}]" if unit else ""

    def parse(value: Any) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise Invalid(expected)
        if ge is not None and value < ge:
            raise Invalid(f"a whole number >= {ge}" + (f" [{unit}]" if unit else ""))
        if le is not None and value > le:
            raise Invalid(f"a whole number <= {le}" + (f" [{unit}]" if unit else ""))
        return int(value)

    return parse


def choice(*options: str) -> Parser:
    """One of a fixed set of strings."""
    expected = "one of " + ", ".join(options)

    def parse(value: Any) -> str:
        if not isinstance(value, str) or value not in options:
            raise Invalid(expected)
        return value

    return parse


def vector(length: int, element: Parser, what: str) -> Parser:
    """A list of exactly ``length`` elements, each parsed by ``element``."""

    def parse(value: Any) -> tuple:
        if not isinstance(value, (list, tuple)) or len(value) != length:
            raise Invalid(f"a list of {length} {what}")
        out = []
        for index, item in enumerate(value):
            try:
                out.append(element(item))
            except Invalid as exc:
                raise Invalid(f"element {index}: expected {exc}") from None
        return tuple(out)

    return parse


def optional(inner: Parser) -> Parser:
    """``null`` or a value accepted by ``inner``."""

    def parse(value: Any) -> Any:
        return None if value is None else inner(value)

    return parse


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


def boolean(value: Any) -> bool:
    """``true`` or ``false`` (a YAML boolean, not 0/1 or a string)."""
    if not isinstance(value, bool):
        raise Invalid("true or false")
    return value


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


#: Longest path the kernel accepts [bytes, without the final NUL] and longest
#: path component (Linux PATH_MAX - 1 and NAME_MAX).
PATH_MAX_BYTES = 4095
NAME_MAX_BYTES = 255


def nonempty_string(value: Any) -> str:
    """A file-system path: non-empty text, no NUL, no control characters, at
    most :data:`PATH_MAX_BYTES` bytes in UTF-8 and :data:`NAME_MAX_BYTES` per
    component — a path the operating system can be asked about."""
    expected = (f"a non-empty path without NUL or control characters, at most {PATH_MAX_BYTES} bytes "
                f"({NAME_MAX_BYTES} per component)")
    if not isinstance(value, str) or not value.strip():
        raise Invalid(expected)
    if any(ord(c) < 0x20 or ord(c) == 0x7F for c in value):
        raise Invalid(expected)
    try:
        encoded = os.fsencode(value)
    except UnicodeError:
        raise Invalid(expected) from None
    if len(encoded) > PATH_MAX_BYTES or any(len(part) > NAME_MAX_BYTES for part in encoded.split(b"/")):
        raise Invalid(expected)
    return value
