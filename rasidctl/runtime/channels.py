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
``/rasidctl/tick``                ``rasidctl.Tick``     one per tick: the recording row
                                                        (:data:`rasidctl.runtime.telemetry.HEADER`)
                                                        with ``phase`` by name, plus
                                                        ``tip_error_mm`` = (x2 − x_d)·10³ and
                                                        ``force_limit`` [N]; live: ``job`` too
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


#: The tick message's fields, in the recording's column order (``phase`` a name here).
TICK_FIELDS = {
    "t": _number("s since the run's first enabled tick"),
    "tick": _integer("the drive's tick counter (wraps at 2^32)"),
    "phase": {"type": "string", "enum": list(PHASE_NAMES), "description": "the run's phase"},
    "scored": _integer("1 on the ticks the summary scores"),
    "x_d": _number("m, tip reference"),
    "v_d": _number("m/s, tip reference velocity"),
    "x1": _number("m, estimated base position"),
    "x2": _number("m, estimated tip position"),
    "v1": _number("m/s, estimated base velocity"),
    "v2": _number("m/s, estimated tip velocity"),
    "force": _number("N, force the drive applied at the tick (as reported)"),
    "force_mean": _number("N, mean force over the tick before"),
    "encoder": _number("m, base position measured (null: rejected)"),
    "accel_raw": _integer("LSB, tip accelerometer"),
    "sensor_flags": _integer("the SENSOR frame's flags"),
    "cmd_tick": _integer("the tick the command sent at this tick acts"),
    "cmd_x_d": _number("m, the tip reference the law was given"),
    "cmd_force": _number("N, the law's force (clamped)"),
    "cmd_setpoint": _number("m, the PD target sent"),
    "delay_ticks": _integer("ticks from sample to the command's action"),
    "reply_latency_us": _number("us from the SENSOR frame's arrival to the setpoint's write"),
    "nis_encoder": _number("normalised innovation squared of the encoder's last update"),
    "nis_accel": _number("normalised innovation squared of the accelerometer's last update"),
    "nis_camera": _number("normalised innovation squared of the last camera frame fused"),
    "tip_error_mm": _number("mm, estimated tip minus reference"),
    "force_limit": _number("N, the amplifier's force limit"),
}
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
            "kind": {"type": "string", "description": "phase, fault, trip, signal, stopping, end, job"},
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


def tick_message(row: tuple, force_limit: float | None = None) -> dict:
    """A recording row (:data:`rasidctl.runtime.telemetry.HEADER`) as a tick message.

    ``t`` is rounded to the microsecond, as the CSV writes it, so a file read
    back gives the CSV's numbers exactly.
    """
    (t, tick, phase, scored, x_d, v_d, x1, x2, v1, v2, force, force_mean, encoder, accel, flags,
     cmd_tick, cmd_x_d, cmd_force, cmd_setpoint, delay, latency, nis_e, nis_a, nis_c) = row
    n = json_number
    return {"t": float(f"{t:.6f}"), "tick": tick, "phase": PHASE_NAMES[phase], "scored": scored,
            "x_d": n(x_d), "v_d": n(v_d), "x1": n(x1), "x2": n(x2), "v1": n(v1), "v2": n(v2), "force": n(force),
            "force_mean": n(force_mean), "encoder": n(encoder), "accel_raw": accel, "sensor_flags": flags,
            "cmd_tick": cmd_tick, "cmd_x_d": n(cmd_x_d), "cmd_force": n(cmd_force),
            "cmd_setpoint": n(cmd_setpoint), "delay_ticks": delay, "reply_latency_us": n(latency),
            "nis_encoder": n(nis_e), "nis_accel": n(nis_a), "nis_camera": n(nis_c),
            "tip_error_mm": n((x2 - x_d) * 1e3), "force_limit": force_limit}


_TICK_TEMPLATE = ('{"t":%r,"tick":%d,"phase":"%s","scored":%d,"x_d":%r,"v_d":%r,"x1":%r,"x2":%r,"v1":%r,'
                  '"v2":%r,"force":%r,"force_mean":%r,"encoder":%r,"accel_raw":%d,"sensor_flags":%d,'
                  '"cmd_tick":%d,"cmd_x_d":%r,"cmd_force":%r,"cmd_setpoint":%r,"delay_ticks":%d,'
                  '"reply_latency_us":%r,"nis_encoder":%r,"nis_accel":%r,"nis_camera":%r,"tip_error_mm":%r,'
                  '"force_limit":%s}')
_FLOATS = (4, 5, 6, 7, 8, 9, 10, 11, 12, 16, 17, 18, 20, 21, 22, 23)
_INTS = (1, 3, 13, 14, 15, 19)


def encode_tick(row: tuple, force_limit: float | None = None) -> bytes:
    """:func:`encode` of :func:`tick_message`, byte for byte, in one format: 12.6 µs
    against 19.5 µs a tick here (the writer thread's largest item). A row with a
    non-finite value, or a value of another type, takes the general way."""
    floats = [row[i] for i in _FLOATS]
    if (all(type(v) is float and v - v == 0.0 for v in floats) and type(row[0]) is float
            and all(type(row[i]) is int for i in _INTS)):
        tip_error = (row[7] - row[4]) * 1e3
        if tip_error - tip_error == 0.0:
            (t, tick, phase, scored, x_d, v_d, x1, x2, v1, v2, force, force_mean, encoder, accel, flags,
             cmd_tick, cmd_x_d, cmd_force, cmd_setpoint, delay, latency, nis_e, nis_a, nis_c) = row
            return (_TICK_TEMPLATE % (
                float(f"{t:.6f}"), tick, PHASE_NAMES[phase], scored, x_d, v_d, x1, x2, v1, v2, force, force_mean,
                encoder, accel, flags, cmd_tick, cmd_x_d, cmd_force, cmd_setpoint, delay, latency, nis_e, nis_a,
                nis_c, tip_error, "null" if force_limit is None else repr(float(force_limit)))).encode()
    return encode(tick_message(row, force_limit))


def log_message(time_ns: int, level: int, kind: str, message: str, tick: int | None = None) -> dict:
    """An event as a ``foxglove.Log`` message (with ``kind`` and ``tick`` besides)."""
    return {"timestamp": {"sec": time_ns // 1_000_000_000, "nsec": time_ns % 1_000_000_000},
            "level": level, "message": message, "name": "rasidctl", "file": "", "line": 0,
            "kind": kind, "tick": tick}


def encode(message: dict) -> bytes:
    """A message as compact JSON (no NaN: :func:`tick_message` has made them ``null``)."""
    return json.dumps(message, separators=(",", ":"), allow_nan=False).encode()
