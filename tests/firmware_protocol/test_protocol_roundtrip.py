"""Round-trip properties of every message, payload and frame (hypothesis).

Strategies are derived from each message's declared wire layout, so a new
message is covered without touching this file.
"""

import dataclasses

import pytest
from hypothesis import given, settings, strategies as st

from firmware_protocol import (REGISTRY, FrameDecoder, FrameEncoder, Message,
                               decode_frame, encode_frame)
from firmware_protocol.constants import OVERHEAD

CLASSES = [REGISTRY[t] for t in sorted(REGISTRY)]
_ASCII_NO_NUL = st.characters(min_codepoint=1, max_codepoint=127)


def field_strategy(spec):
    if spec.kind == "int":
        return st.integers(int(spec.lo), int(spec.hi))
    if spec.kind == "array":
        return st.tuples(*[st.integers(int(spec.lo), int(spec.hi))] * spec.count)
    if spec.kind == "float":
        return st.floats(width=32, allow_nan=False)
    return st.text(_ASCII_NO_NUL, max_size=spec.size)


def message_strategy(cls):
    return st.builds(cls, **{s.name: field_strategy(s) for s in cls.FIELDS})


ANY_MESSAGE = st.one_of([message_strategy(c) for c in CLASSES])
SEQ = st.integers(0, 0xFFFF)


@pytest.mark.parametrize("cls", CLASSES, ids=lambda c: c.NAME)
@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_payload_round_trips_for_every_message_type(cls, data):
    msg = data.draw(message_strategy(cls))
    payload = msg.encode()
    assert len(payload) == cls.SIZE
    assert cls.decode(payload) == msg


@settings(max_examples=300, deadline=None)
@given(ANY_MESSAGE, SEQ)
def test_frame_round_trips_through_strict_and_streaming_decoders(msg, seq):
    frame = encode_frame(msg, seq)
    assert len(frame) == msg.SIZE + OVERHEAD
    assert decode_frame(frame) == (seq, msg)
    assert FrameDecoder().feed(frame) == [(seq, msg)]


@settings(max_examples=100, deadline=None)
@given(st.lists(ANY_MESSAGE, min_size=1, max_size=30), SEQ)
def test_a_sequence_of_frames_round_trips_with_consecutive_seq_numbers(msgs, start):
    tx = FrameEncoder(start_seq=start)
    wire = b"".join(tx.encode(m) for m in msgs)
    rx = FrameDecoder()
    frames = rx.feed(wire)
    assert [f.message for f in frames] == msgs
    assert [f.seq for f in frames] == [(start + i) & 0xFFFF for i in range(len(msgs))]
    stats = rx.stats()
    assert stats.seq_gaps == stats.frames_lost == stats.bytes_invalid == 0
    assert stats.bytes_valid == stats.bytes_in == len(wire) == tx.bytes_out


@settings(max_examples=100, deadline=None)
@given(ANY_MESSAGE, SEQ)
def test_decoded_messages_are_immutable_hashable_and_describe_themselves(msg, seq):
    (frame,) = FrameDecoder().feed(encode_frame(msg, seq))
    assert hash(frame) == hash((seq, msg))
    if msg.FIELDS:
        with pytest.raises(dataclasses.FrozenInstanceError):
            setattr(frame.message, msg.FIELDS[0].name, 0)
    assert not hasattr(frame.message, "__dict__")   # slotted: cheap to keep
    assert frame.message.describe().startswith(msg.NAME + "(")
    assert isinstance(msg, Message)


@settings(max_examples=200, deadline=None)
@given(st.sampled_from(CLASSES), st.binary(min_size=0, max_size=64))
def test_any_payload_of_the_right_size_decodes_without_error(cls, raw):
    # Drive -> host fields are raw integers: an unknown enum value from a newer
    # minor version must not make the decoder fail.
    payload = (raw * 64)[: cls.SIZE] if raw else bytes(cls.SIZE)
    msg = cls.decode(payload)
    assert type(msg) is cls


@pytest.mark.parametrize("cls", [c for c in CLASSES if all(s.kind == "int" for s in c.FIELDS)],
                         ids=lambda c: c.NAME)
@settings(max_examples=40, deadline=None)
@given(data=st.data())
def test_encode_values_frames_exactly_what_encode_frames(cls, data):
    msg = data.draw(message_strategy(cls))
    start = data.draw(st.integers(0, 0xFFFF))
    fast, slow = FrameEncoder(start_seq=start), FrameEncoder(start_seq=start)
    assert fast.encode_values(cls, msg.wire_values()) == slow.encode(msg)
    assert (fast.counter.value, fast.frames_out, fast.bytes_out) == (slow.counter.value, slow.frames_out,
                                                                    slow.bytes_out)


def test_encode_values_out_of_range_names_the_field_and_keeps_the_sequence():
    from firmware_protocol import EncodeError, Setpoint

    encoder = FrameEncoder(start_seq=7)
    with pytest.raises(EncodeError, match="position_counts"):
        encoder.encode_values(Setpoint, (1, 2**31, 0, 5))
    assert encoder.counter.value == 7 and encoder.frames_out == 0
