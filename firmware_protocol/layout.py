"""Field layout machinery: one declaration per field, everything else derived.

A message field is declared once, with :func:`wire`, on a frozen dataclass::

    tick: int = wire("I", "tick", "device tick of the sample")

From those declarations :func:`build_layout` derives the :mod:`struct` format,
the payload size, per-field offsets and value ranges (used to name the field in
an :class:`~firmware_protocol.errors.EncodeError`), and the byte diagrams and
tables in docstrings and in docs/protocol.md. There is no second copy of a
layout anywhere.

Format codes (always little-endian, no implicit padding): ``B b H h I i``
(unsigned / signed 8, 16, 32-bit integers), ``f`` (IEEE-754 binary32) and
``Ns`` (ASCII text in N bytes, NUL-padded), and ``N`` + an integer code for
an array of N integers (``27h``: ``int16[27]``, a tuple in Python; only
PLAN has one). Leading or trailing ``x`` in a field's code are reserved
bytes, sent as 0 and ignored on receipt.
"""

from __future__ import annotations

import re
import struct
from dataclasses import MISSING, Field, field
from typing import Any, NamedTuple

__all__ = ["wire", "FieldSpec", "build_layout", "layout_rows",
           "byte_diagram", "layout_table", "valid_text"]

_INT_CODES = {
    "B": ("uint8", 0, 0xFF),
    "b": ("int8", -0x80, 0x7F),
    "H": ("uint16", 0, 0xFFFF),
    "h": ("int16", -0x8000, 0x7FFF),
    "I": ("uint32", 0, 0xFFFFFFFF),
    "i": ("int32", -0x80000000, 0x7FFFFFFF),
}
_FMT_RE = re.compile(r"^(x*)(\d*)([BbHhIifs])(x*)$")


def wire(fmt: str, unit: str, doc: str, *, default: Any = MISSING,
         valid: tuple[float, float] | str | None = None, kw_only: bool = False) -> Field:
    """Declare a message field and its wire encoding.

    Parameters
    ----------
    fmt : str
        One :mod:`struct` code (see module docstring), optionally with leading
        or trailing ``x`` pad bytes, e.g. ``"I"``, ``"xH"``, ``"8s"``.
    unit : str
        Unit of the value on the wire (``"count"``, ``"mN"``, ``"tick"``,
        ``"-"`` for codes), shown in the spec tables.
    doc : str
        One-line meaning of the field.
    default : optional
        Default value for the dataclass field.
    valid : (lo, hi) or str, optional
        The field's documented valid range, narrower than its wire type:
        an inclusive ``(lo, hi)`` checked by
        :func:`firmware_protocol.validity.out_of_range`, or a sentence for a
        rule that depends on other values (e.g. the announced force limit),
        which the receiver checks itself. Shown in the spec tables.
    kw_only : bool
        A field added in a reserved byte by a minor version (HELLO_ACK's
        ``plan_blocks``): keyword-only with its default, so code written for
        the lower minor still builds the message; its wire position is where
        it is declared.

    Returns
    -------
    dataclasses.Field
        To be assigned in a dataclass body.
    """
    if not _FMT_RE.match(fmt):
        raise ValueError(f"bad wire format {fmt!r}")
    if isinstance(valid, tuple) and not (len(valid) == 2 and valid[0] <= valid[1]):
        raise ValueError(f"bad valid range {valid!r}")
    metadata = {"fmt": fmt, "unit": unit, "doc": doc, "valid": valid}
    if default is MISSING:
        return field(metadata=metadata, kw_only=kw_only)
    return field(default=default, metadata=metadata, kw_only=kw_only)


class FieldSpec(NamedTuple):
    """Derived description of one payload field."""

    name: str
    offset: int
    """Byte offset of the value inside the payload."""
    size: int
    code: str
    """struct code of the value without pads, e.g. ``"I"`` or ``"8s"``."""
    wire_type: str
    """C-like name: ``uint32``, ``float32``, ``char[8]``."""
    kind: str
    """``"int"``, ``"float"``, ``"str"`` or ``"array"`` (of integers)."""
    lo: float
    hi: float
    """Inclusive value range (ints, array elements); length bound (str: 0 ... size)."""
    pad_before: int
    pad_after: int
    unit: str
    doc: str
    valid: tuple | str | None = None
    """Documented valid range: inclusive ``(lo, hi)``, a rule in words, or none."""
    count: int = 1
    """Number of values (an array's length; 1 otherwise)."""
    kw_only: bool = False
    """Keyword-only in the dataclass (a field a minor version added in a reserved byte)."""


def build_layout(dc_fields: tuple[Field, ...]) -> tuple[str, tuple[FieldSpec, ...]]:
    """Struct format (without byte-order prefix) and field specs of a message.

    Parameters
    ----------
    dc_fields : tuple of dataclasses.Field
        ``dataclasses.fields(cls)``; every field must come from :func:`wire`.

    Returns
    -------
    fmt : str
        Concatenated struct codes, e.g. ``"IiiBBHIIi"``.
    specs : tuple of FieldSpec
    """
    specs = []
    fmt = ""
    offset = 0
    for f in dc_fields:
        if "fmt" not in f.metadata:
            raise TypeError(f"field {f.name!r} is not declared with wire()")
        code_fmt = f.metadata["fmt"]
        pre, count, code, post = _FMT_RE.match(code_fmt).groups()
        offset += len(pre)
        if code == "s":
            size = int(count or 1)
            core = f"{size}s"
            wire_type, kind, lo, hi = f"char[{size}]", "str", 0, size
        elif code == "f":
            if count:
                raise ValueError(f"repeat count not allowed: {code_fmt!r}")
            core, size, wire_type, kind = "f", 4, "float32", "float"
            lo, hi = -3.4028234663852886e38, 3.4028234663852886e38
        else:
            wire_type, lo, hi = _INT_CODES[code]
            n = int(count) if count else 1
            if count and n < 2:
                raise ValueError(f"an array has at least 2 elements: {code_fmt!r}")
            core = f"{n}{code}" if count else code
            size = n * struct.calcsize("<" + code)
            kind = "array" if count else "int"
            if count:
                wire_type = f"{wire_type}[{n}]"
        specs.append(FieldSpec(f.name, offset, size, core, wire_type, kind,
                               lo, hi, len(pre), len(post),
                               f.metadata["unit"], f.metadata["doc"],
                               f.metadata.get("valid"), int(count) if count and code != "s" else 1,
                               bool(f.kw_only)))
        offset += size + len(post)
        fmt += code_fmt
    return fmt, tuple(specs)


def valid_text(spec: FieldSpec) -> str:
    """The documented valid range of a field as spec-table text (``"any"`` if none)."""
    valid = spec.valid
    if valid is None:
        return "any"
    if isinstance(valid, str):
        return valid
    lo, hi = valid
    return f"{lo:g} … {hi:g}"


def layout_rows(specs: tuple[FieldSpec, ...]) -> list[tuple[int, int, str, str, str, str, str]]:
    """(offset, size, type, name, unit, doc, valid) for every field and reserved run."""
    rows = []
    for s in specs:
        if s.pad_before:
            rows.append((s.offset - s.pad_before, s.pad_before,
                         f"uint8[{s.pad_before}]" if s.pad_before > 1 else "uint8",
                         "(reserved)", "-", "send 0, ignore on receipt", "0"))
        rows.append((s.offset, s.size, s.wire_type, s.name, s.unit, s.doc, valid_text(s)))
        if s.pad_after:
            start = s.offset + s.size
            rows.append((start, s.pad_after,
                         f"uint8[{s.pad_after}]" if s.pad_after > 1 else "uint8",
                         "(reserved)", "-", "send 0, ignore on receipt", "0"))
    return rows


_CELL = 16  # characters per byte cell in a diagram, including its right border


def byte_diagram(specs: tuple[FieldSpec, ...]) -> str:
    """RFC-style payload diagram, four bytes per row.

    Example (CAMERA)::

            +0              +1              +2              +3
           +---------------+---------------+---------------+---------------+
         0 |                       capture_tick uint32                     |
           +---------------+---------------+---------------+---------------+
         4 |                          tip_um int32                         |
           +---------------+---------------+---------------+---------------+
         8 |quality uint8  |  (reserved)   |      frame_index uint16       |
           +---------------+---------------+---------------+---------------+
    """
    rows = layout_rows(specs)
    size = (rows[-1][0] + rows[-1][1]) if rows else 0
    if size == 0:
        return "(no payload)"
    head = "      " + "".join(f"+{i:<{_CELL - 1}d}" for i in range(4)).rstrip()
    sep = "     +" + ("-" * (_CELL - 1) + "+") * 4
    lines = [head, sep]
    for row_start in range(0, size, 4):
        row_end = min(row_start + 4, size)
        cells = []
        for off, n, wtype, name, _unit, _doc, _valid in rows:
            a, b = max(off, row_start), min(off + n, row_end)
            if a >= b:
                continue
            width = (b - a) * _CELL - 1
            if name == "(reserved)":
                label = name
            elif a == off:
                label = f"{name} {wtype}"
                if len(label) > width:
                    label = name
            else:
                label = f"({name} cont.)"
                if len(label) > width:
                    label = "..."
            label = label[:width]
            cells.append(label.center(width) + "|")
        sep_row = "     +" + ("-" * (_CELL - 1) + "+") * (row_end - row_start)
        lines.append(f"{row_start:>4d} |" + "".join(cells))
        lines.append(sep_row)
    return "\n".join(lines)


def layout_table(specs: tuple[FieldSpec, ...]) -> str:
    """Markdown table of a payload: offset, size, type, field, unit, meaning, valid range."""
    out = ["| offset | size | type | field | unit | meaning | valid |",
           "|---:|---:|---|---|---|---|---|"]
    for off, n, wtype, name, unit, doc, valid in layout_rows(specs):
        field_name = name if name == "(reserved)" else f"`{name}`"
        out.append(f"| {off} | {n} | {wtype} | {field_name} | {unit} | {doc} | {valid} |")
    return "\n".join(out)
