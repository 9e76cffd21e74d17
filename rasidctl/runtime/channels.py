"""The telemetry channels: topics, JSON schemas and messages, shared by MCAP files and the live stream.

One definition serves the MCAP recording (:mod:`rasidctl.runtime.mcap_recorder`),
its reader (:mod:`rasidctl.runtime.mcap_read`) and the Foxglove bridge
(:mod:`rasidctl.service.foxglove_bridge`), so a Foxglove layout
(``deploy/foxglove-layout.json``) works on a file and live alike.

Channels (all ``message_encoding="json"``, schemas ``"jsonschema"``; SI
units unless a name says otherwise):

================================  ====================  =====================================
topic                             schema                holds
================================  ====================  =====================================
``/rasidctl/tick``                ``rasidctl.Tick``     one per tick: the tick row
                                                        (:data:`rasidctl.tick.row.COLUMNS`)
                                                        with ``phase`` by name, plus
                                                        :data:`DERIVED`; live: ``job`` too
``/rasidctl/events``              ``foxglove.Log``      phase changes, faults, trips, stops,
                                                        the run's end (Foxglove's Log panel)
``/rasidctl/camera``              ``rasidctl.Camera``   each CAMERA frame as received (file only)
``/rasidctl/drive_status``        ``rasidctl.DriveStatus``  each STATUS frame: the drive's
                                                        link counters (file only)
``/rasidctl/frames``              ``rasidctl.FrameRecord``  the frame log's records, for
                                                        ``rasidctl replay`` (file only)
``/rasidctl/truth``               ``rasidctl.Truth``    the emulator's ground truth per tick
                                                        (file only, written at the end)
================================  ====================  =====================================

A value that is NaN in the recording (a rejected encoder reading, a tick
the host never saw) is ``null`` in JSON, which has no NaN.
"""

from __future__ import annotations

import json
import math

from rasidctl.runtime.phases import Phase
from rasidctl.tick.row import COLUMNS, HEADER, INTEGER, NUMBER, PHASE, TIME, Column

TICK = "/rasidctl/tick"
EVENTS = "/rasidctl/events"
CAMERA = "/rasidctl/camera"
DRIVE_STATUS = "/rasidctl/drive_status"
FRAMES = "/rasidctl/frames"
TRUTH = "/rasidctl/truth"

#: Phase code (the recording's ``phase`` column) → name.
PHASE_NAMES = tuple(phase.value for phase in Phase)
#: Phase name → code.
PHASE_CODES = {name: i for i, name in enumerate(PHASE_NAMES)}

#: foxglove.Log levels.
DEBUG, INFO, WARNING, ERROR, FATAL = 1, 2, 3, 4, 5

_NUMBER = {"type": ["number", "null"]}
_INTEGER = {"type": "integer"}


def _number(description: str) -> dict:
    return {**_NUMBER, "description": description}


def _integer(description: str) -> dict:
    return {**_INTEGER, "description": description}


#: Fields the tick message adds to the row's: the tip error (``(x2 − x_d)·10³``) and the force limit.
DERIVED = (Column("tip_error_mm", NUMBER, "mm", "estimated tip minus reference"),
           Column("force_limit", NUMBER, "N", "the amplifier's force limit"))


def _field_schema(column: Column) -> dict:
    if column.kind == PHASE:
        return {"type": "string", "enum": list(PHASE_NAMES), "description": column.description}
    return (_integer if column.kind == INTEGER else _number)(column.description)


#: The tick message's fields, in the row's column order (``phase`` by name), then :data:`DERIVED`.
TICK_FIELDS = {column.name: _field_schema(column) for column in COLUMNS + DERIVED}
#: ... and the live stream's extra member.
LIVE_FIELDS = {"job": _integer("the service's job id")}

SCHEMAS = {
    TICK: ("rasidctl.Tick", {"title": "rasidctl.Tick", "type": "object",
                             "properties": {**TICK_FIELDS, **LIVE_FIELDS}}),
    EVENTS: ("foxglove.Log", {
        "title": "foxglove.Log", "type": "object",
        "properties": {
            "timestamp": {"type": "object", "properties": {"sec": _INTEGER, "nsec": _INTEGER}},
            "level": _integer("1 DEBUG, 2 INFO, 3 WARNING, 4 ERROR, 5 FATAL"),
            "message": {"type": "string"},
            "name": {"type": "string"},
            "file": {"type": "string"},
            "line": _INTEGER,
            "kind": {"type": "string", "description": "phase, fault, trip, signal, stopping, end, job, learning"},
            "tick": {"type": ["integer", "null"], "description": "the drive's tick, where one applies"},
        }}),
    CAMERA: ("rasidctl.Camera", {"title": "rasidctl.Camera", "type": "object", "properties": {
        "capture_tick": _integer("the drive's tick at image capture"),
        "received_tick": {"type": ["integer", "null"], "description": "the last SENSOR tick before arrival"},
        "tip": _number("m, tip position measured"),
        "quality": _integer("0 = no detection, 1-255 confidence"),
        "frame_index": _integer("the camera's frame counter"),
    }}),
    DRIVE_STATUS: ("rasidctl.DriveStatus", {"title": "rasidctl.DriveStatus", "type": "object", "properties": {
        name: _integer(text) for name, text in (
            ("tick", "the drive's tick when sent"), ("rx_frames", "valid frames received"),
            ("rx_bytes_invalid", "bytes discarded by the drive's receiver"),
            ("rx_crc_errors", "frames with a bad CRC"), ("rx_unknown_types", "frames of unknown type"),
            ("rx_seq_gaps", "gaps in the host's sequence numbers"),
            ("late_setpoints", "setpoints discarded as late or stale"),
            ("missed_setpoints", "ENABLED ticks without a new setpoint"),
            ("watchdog_trips", "WATCHDOG faults since boot"), ("rejected_commands", "commands refused"),
            ("faults_total", "faults latched since boot"), ("plan_fill", "ticks the drive's plan covers"))}}),
    FRAMES: ("rasidctl.FrameRecord", {"title": "rasidctl.FrameRecord", "type": "object", "properties": {
        "kind": {"type": "string", "description": "the frame log's record kind (docs/recording.md)"},
        "data": {"type": "string", "contentEncoding": "base64", "description": "the record's payload"},
    }}),
    TRUTH: ("rasidctl.Truth", {"title": "rasidctl.Truth", "type": "object", "properties": {
        "tick": _integer("the drive's tick"),
        "x1": _number("m, true base position"), "x2": _number("m, true tip position"),
        "force": _number("N, true force"),
        "t": _number("s, the run's reference time of the tick (null: before the run)"),
        "x_d": _number("m, the reference at the tick"), "v_d": _number("m/s"),
        "phase": {"type": ["string", "null"], "description": "the reference's phase"},
        "scored": {"type": ["integer", "null"]},
    }}),
}
#: Topics a live stream carries (the others need the whole run or the raw link).
LIVE_TOPICS = (TICK, EVENTS)


def schema_bytes(topic: str) -> bytes:
    """The channel's JSON schema as bytes."""
    return json.dumps(SCHEMAS[topic][1], separators=(",", ":")).encode()


def json_number(v):
    """A float as JSON takes it: NaN and ±inf are ``null``."""
    return v if v == v and v not in (math.inf, -math.inf) else None


def _tick_codecs_source() -> str:
    """The source of :func:`tick_message` and :func:`encode_tick`, written out from :data:`COLUMNS`
    (no loop, no index per tick: the writer thread and the live stream encode every row)."""
    names = ", ".join(HEADER)
    message, template, values, checks = [], [], [], []
    for column in COLUMNS:
        name, kind = column.name, column.kind
        if kind == TIME:
            message.append(f'"{name}": float(f"{{{name}:.6f}}")')
            template.append(f'"{name}":%r')
            values.append(f'float(f"{{{name}:.6f}}")')
            checks.append(f"type({name}) is float")
        elif kind == PHASE:
            message.append(f'"{name}": PHASE_NAMES[{name}]')
            template.append(f'"{name}":"%s"')
            values.append(f"PHASE_NAMES[{name}]")
        elif kind == INTEGER:
            message.append(f'"{name}": {name}')
            template.append(f'"{name}":%d')
            values.append(name)
            checks.append(f"type({name}) is int")
        else:
            message.append(f'"{name}": n({name})')
            template.append(f'"{name}":%r')
            values.append(name)
            checks.append(f"type({name}) is float and {name} - {name} == 0.0")
    template = "{" + ",".join(template) + ',"tip_error_mm":%r,"force_limit":%s}'
    return "\n".join([
        "def tick_message(row, force_limit=None):",
        f"    {names}, = row",
        "    n = json_number",
        "    return {" + ", ".join(message) + ', "tip_error_mm": n((x2 - x_d) * 1e3), "force_limit": force_limit}',
        "def encode_tick(row, force_limit=None):",
        f"    {names}, = row",
        "    if " + " and ".join(checks) + ":",
        "        tip_error = (x2 - x_d) * 1e3",
        "        if tip_error - tip_error == 0.0:",
        f"            return ({template!r} % (",
        "                " + ", ".join(values) + ', tip_error, "null" if force_limit is None else repr(float(force_limit)))).encode()',
        "    return encode(tick_message(row, force_limit))",
    ]) + "\n"


def log_message(time_ns: int, level: int, kind: str, message: str, tick: int | None = None) -> dict:
    """An event as a ``foxglove.Log`` message (with ``kind`` and ``tick`` besides)."""
    return {"timestamp": {"sec": time_ns // 1_000_000_000, "nsec": time_ns % 1_000_000_000},
            "level": level, "message": message, "name": "rasidctl", "file": "", "line": 0,
            "kind": kind, "tick": tick}


def encode(message: dict) -> bytes:
    """A message as compact JSON (no NaN: :func:`tick_message` has made them ``null``)."""
    return json.dumps(message, separators=(",", ":"), allow_nan=False).encode()


_codecs: dict = {"PHASE_NAMES": PHASE_NAMES, "json_number": json_number, "encode": encode}
exec(compile(_tick_codecs_source(), "<rasidctl.runtime.channels tick codecs>", "exec"), _codecs)  # noqa: S102
tick_message = _codecs["tick_message"]
tick_message.__doc__ = """A tick row (:class:`rasidctl.tick.row.TickRow`) as a tick message: every column (``phase`` by
name, NaN as ``null``, ``t`` rounded to the microsecond as the CSV writes it, so a file read back gives the
CSV's numbers exactly) and :data:`DERIVED`."""
encode_tick = _codecs["encode_tick"]
encode_tick.__doc__ = """:func:`encode` of :func:`tick_message`, byte for byte, in one format: 12.6 µs against
19.5 µs a tick (the writer thread's largest item). A row with a non-finite value, or a value of another type,
takes the general way."""
