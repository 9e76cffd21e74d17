"""PLAN (protocol 1.1): its codec, its limits and the negotiation of the plan depth."""

from __future__ import annotations

import pytest
from firmware_protocol import (PLAN_ENTRIES, EncodeError, FrameDecoder, Direction, HelloAck, Plan,
                               PlanFlag, decode_frame, encode_frame, plan_depth)
from firmware_protocol.golden_vectors import load_golden_vectors


def test_a_plan_frame_carries_28_targets_that_round_trip_through_the_wire():
    targets = [50_000 + 37 * j for j in range(PLAN_ENTRIES)]
    plan = Plan.of_targets(123_456, targets)
    frame = encode_frame(plan, 9)
    assert len(frame) == 72  # = MAX_FRAME_SIZE: the frame is no larger than HELLO_ACK
    decoded = decode_frame(frame).message
    assert decoded == plan and decoded.targets() == targets


def test_a_short_plan_sends_zero_deltas_and_decodes_to_its_own_entries_only():
    plan = Plan.of_targets(7, [-10, 32_757, -32_777])
    assert plan.count == 3 and plan.deltas[2:] == (0,) * (PLAN_ENTRIES - 3)
    assert decode_frame(encode_frame(plan, 0)).message.targets() == [-10, 32_757, -32_777]


def test_a_truncate_is_a_replace_with_no_entries():
    plan = Plan.of_targets(2300, [], flags=PlanFlag.REPLACE)
    assert plan.count == 0 and plan.targets() == [] and plan.flags == PlanFlag.REPLACE


def test_more_than_28_targets_or_a_delta_beyond_int16_is_an_encode_error_naming_it():
    with pytest.raises(EncodeError, match="at most 28"):
        Plan.of_targets(0, list(range(PLAN_ENTRIES + 1)))
    with pytest.raises(EncodeError, match=r"PLAN\.deltas\[0\] = 32768 does not fit int16"):
        encode_frame(Plan.of_targets(0, [0, 32_768]), 0)
    with pytest.raises(EncodeError, match="tuple of 27"):
        Plan(0, 0, 1, 0, (0,) * 3).encode()


def test_a_corrupt_count_above_28_decodes_and_yields_at_most_28_targets():
    # the decoder delivers any count (the drive rejects it); targets() never reads past the array
    plan = Plan(0, 5, 200, 0, (1,) * (PLAN_ENTRIES - 1))
    assert len(Plan.decode(plan.encode()).targets()) == PLAN_ENTRIES


def test_the_stored_plan_vectors_decode_to_their_fields():
    plans = [v for v in load_golden_vectors() if v.name == "PLAN"]
    assert {v.case for v in plans} == {"PLAN/full", "PLAN/short-negative", "PLAN/truncate"}
    for v in plans:
        assert decode_frame(v.frame).message.to_dict() == v.fields


def _ack(minor: int, blocks: int) -> HelloAck:
    ack = next(v for v in load_golden_vectors() if v.case == "HELLO_ACK/accepted")
    return HelloAck(**{**ack.fields, "version_minor": minor, "plan_blocks": blocks})


def test_the_plan_depth_is_negotiated_down_to_the_lower_minor():
    assert plan_depth(_ack(1, 32)) == 512
    assert plan_depth(_ack(0, 32)) == 0           # a 1.0 drive: its reserved byte is not read
    assert plan_depth(_ack(1, 32), (1, 0)) == 0   # a 1.0 host
    assert plan_depth(_ack(3, 0)) == 0            # a drive without a plan


def test_a_1_0_hello_ack_decodes_with_no_plan():
    v10 = next(v for v in load_golden_vectors() if v.case == "HELLO_ACK/v1.0-no-plan")
    assert v10.frame[6 + 3] == 0  # byte 3 of the payload: reserved in 1.0
    assert plan_depth(decode_frame(v10.frame).message) == 0


def test_a_drive_decoder_delivers_plan_frames_and_a_host_decoder_refuses_them():
    frame = encode_frame(Plan.of_targets(1, [1, 2]), 3)
    assert [type(f.message) for f in FrameDecoder(direction=Direction.HOST_TO_DRIVE).feed(frame)] == [Plan]
    host = FrameDecoder(direction=Direction.DRIVE_TO_HOST)
    assert host.feed(frame) == [] and host.stats().header_errors == 1
