"""The frame log's records: each kind encodes and decodes to the same record, and a record that is not
what its kind says is refused in one line."""

from __future__ import annotations

import pytest
from firmware_protocol import Frame, Plan
from firmware_protocol.golden_vectors import build_cases

from rasidctl.runtime.records import (KINDS, DriveAnnounced, EndedFromOutside, FrameLogError, PlanWritten, Read,
                                      RecordEncoder, SetpointsWritten, Started, StopRequested, decode)
from rasidctl.runtime.records import HEAD


def _messages():
    """One message of each type, from the protocol's golden vectors."""
    return {type(m).__name__: m for _name, _seq, m in build_cases()}


def _examples():
    m = _messages()
    sensor = m["Sensor"]
    return [
        DriveAnnounced(m["HelloAck"]),
        Started(sensor, None),
        Started(sensor, sensor),
        Read(12.5, [Frame(3, sensor), Frame(4, m["Camera"])]),
        SetpointsWritten(1, ((10, 20, 30, 16), (10, 21, 0, 19))),
        PlanWritten(0, (Plan.values_of(100, [5, 6, 7]), Plan.values_of(128, [], flags=1))),
        StopRequested("SIGTERM"),
        EndedFromOutside("link lost", 20, "no SENSOR frame for 60 ms"),
    ]


@pytest.mark.parametrize("record", _examples(), ids=lambda r: type(r).__name__)
def test_every_kind_decodes_to_the_record_it_was_encoded_from(record):
    data = RecordEncoder().encode(record)
    kind, length = HEAD.unpack_from(data)
    assert length == len(data) - HEAD.size and KINDS[kind.decode()] is type(record)
    assert decode(kind.decode(), data[HEAD.size:], "test") == record


def test_every_record_class_has_one_kind_letter():
    assert len(KINDS) == len(set(KINDS.values())) == 7 and all(len(k) == 1 for k in KINDS)


@pytest.mark.parametrize("kind, payload, words", [
    ("A", b"", "0 frames, not 1 HELLO_ACK"),
    ("S", b"", "0 frames, not 1 or 2 SENSOR"),
    ("R", b"\x00" * 4, "without its time"),
    ("P", b"", "without its count"),
    ("X", b'{"cause": 1}', "malformed trip record"),
    ("X", b"[" * 10_000, "malformed trip record"),
    ("Z", b"", "unknown record kind"),
])
def test_a_record_that_is_not_what_its_kind_says_is_refused(kind, payload, words):
    with pytest.raises(FrameLogError, match=words):
        decode(kind, payload, "x.frames: record 3")


def test_a_write_record_of_the_wrong_frames_is_refused():
    status = RecordEncoder().encode(Read(0.0, [Frame(1, _messages()["Status"])]))[HEAD.size + 8:]
    with pytest.raises(FrameLogError, match="not SETPOINT"):
        decode("P", b"\x01" + status, "x.frames: record 3")
