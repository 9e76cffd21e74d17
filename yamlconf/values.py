"""Value parsers of a configuration schema: raw YAML value → checked value.

Each parser takes the value a YAML document holds and returns it converted,
or raises :class:`Invalid` whose message is what was expected (``"a number
> 0 [kg]"``); :class:`yamlconf.schema.Layers` turns that into a
:class:`~yamlconf.errors.DocumentError` naming the source and the key path
(``my.yaml: plant.m1: expected a number > 0 [kg], got -8``).

These are the parsers of no particular domain (numbers with bounds and a
unit, whole numbers, booleans, choices, fixed-length lists, optional values,
file-system paths); a program adds its own (``rasidctl.config.values``:
weight matrices, z-plane poles, travel limits). Work per value is bounded
by the reader's bounds (:mod:`yamlconf.reader`): no number is longer than 64
characters and no list longer than the document's node bound.
"""

from __future__ import annotations

import math
import os
from typing import Any, Callable

__all__ = ["Invalid", "Parser", "boolean", "choice", "integer", "number", "optional", "path_text", "real",
           "vector", "NAME_MAX_BYTES", "PATH_MAX_BYTES"]


class Invalid(Exception):
    """A value does not match its field; the message is the expectation."""


Parser = Callable[[Any], Any]


def _unit(unit: str) -> str:
    return f" [{unit}]" if unit else ""


def real(value: Any) -> float:
    """A finite real number (a YAML int or float, not a bool)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise Invalid("a number")
    number_ = float(value)
    if not math.isfinite(number_):
        raise Invalid("a finite number")
    return number_


def number(*, gt: float | None = None, ge: float | None = None, le: float | None = None,
           unit: str = "") -> Parser:
    """A finite real number with optional bounds ``gt`` (>), ``ge`` (>=), ``le`` (<=);
    ``unit`` is named in the message."""
    bounds = []
    if gt is not None:
        bounds.append(f"> {gt:g}")
    if ge is not None:
        bounds.append(f">= {ge:g}")
    if le is not None:
        bounds.append(f"<= {le:g}")
    suffix = _unit(unit)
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
    """A whole number (a YAML int, not a bool) with optional bounds ``ge``, ``le``."""
    bounds = [f">= {ge}"] if ge is not None else []
    bounds += [f"<= {le}"] if le is not None else []
    suffix = _unit(unit)
    expected = "a whole number" + (" " + " and ".join(bounds) if bounds else "") + suffix

    def parse(value: Any) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise Invalid(expected)
        if ge is not None and value < ge:
            raise Invalid(f"a whole number >= {ge}{suffix}")
        if le is not None and value > le:
            raise Invalid(f"a whole number <= {le}{suffix}")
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


def boolean(value: Any) -> bool:
    """``true`` or ``false`` (a YAML boolean, not 0/1 or a string)."""
    if not isinstance(value, bool):
        raise Invalid("true or false")
    return value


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


#: Longest path the kernel accepts [bytes, without the final NUL] and longest
#: path component (Linux PATH_MAX - 1 and NAME_MAX).
PATH_MAX_BYTES = 4095
NAME_MAX_BYTES = 255


def path_text(value: Any) -> str:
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
