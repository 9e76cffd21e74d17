"""Streaming decoder: splits, batches, garbage, truncation, bounds, counters."""

import random

from hypothesis import given, settings, strategies as st

from firmware_protocol import (MAX_FRAME_SIZE, Camera, Direction, Disable, Enable,
                               FrameDecoder, FrameEncoder, Sensor, Setpoint, Status,
                               encode_frame)
from firmware_protocol.constants import SYNC
from firmware_protocol.crc import crc16
from firmware_protocol.golden_vectors import load_golden_vectors

VECTORS = load_golden_vectors()
ALL_GOLDEN = b"".join(v.frame for v in VECTORS)
EXPECTED = [(v.seq, v.fields) for v in VECTORS]


def _as_pairs(frames):
    return [(f.seq, f.message.to_dict()) for f in frames]


def _raw_frame(type_id: int, payload: bytes, seq: int = 0) -> bytes:
    body = SYNC + bytes((len(payload), type_id)) + seq.to_bytes(2, "little") + payload
    return body + crc16(body).to_bytes(2, "little")


def test_all_golden_frames_in_one_chunk_decode_in_order():
    dec = FrameDecoder()
    assert _as_pairs(dec.feed(ALL_GOLDEN)) == EXPECTED
    assert dec.buffered == 0 and dec.bytes_invalid == 0


def test_stream_split_at_every_byte_boundary_decodes_the_same():
    for cut in range(len(ALL_GOLDEN) + 1):
        dec = FrameDecoder()
        frames = dec.feed(ALL_GOLDEN[:cut]) + dec.feed(ALL_GOLDEN[cut:])
        assert _as_pairs(frames) == EXPECTED, cut


def test_stream_fed_one_byte_at_a_time_decodes_the_same():
    dec = FrameDecoder()
    frames = []
    for i in range(len(ALL_GOLDEN)):
        frames += dec.feed(ALL_GOLDEN[i:i + 1])
    assert _as_pairs(frames) == EXPECTED


@settings(max_examples=200, deadline=None)
@given(st.lists(st.integers(1, 100), min_size=1, max_size=60))
def test_stream_split_into_random_chunks_decodes_the_same(sizes):
    dec = FrameDecoder()
    frames, i, k = [], 0, 0
    while i < len(ALL_GOLDEN):
        n = sizes[k % len(sizes)]
        frames += dec.feed(memoryview(ALL_GOLDEN)[i:i + n])
        i, k = i + n, k + 1
    assert _as_pairs(frames) == EXPECTED


def test_a_very_large_chunk_decodes_and_the_buffer_stays_bounded():
    tx = FrameEncoder()
    msgs = [Sensor(k, k, -k, 1, 0, 0, k, k, 0) for k in range(5000)]
    wire = b"".join(tx.encode(m) for m in msgs)
    dec = FrameDecoder()
    frames = dec.feed(wire + wire[:30])
    assert [f.message for f in frames] == msgs
    assert dec.buffered == 30 < MAX_FRAME_SIZE


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=120), st.binary(max_size=120), st.binary(max_size=120))
def test_garbage_before_between_and_after_frames_is_skipped(pre, mid, post):
    # Any garbage, even one holding sync bytes, loses no intact frame after it.
    a = encode_frame(Setpoint(for_tick=7, position_counts=-3), 1)
    b = encode_frame(Camera(capture_tick=9, tip_um=54999, quality=200, frame_index=3), 2)
    dec = FrameDecoder()
    frames = dec.feed(pre + a + mid + b + post) + dec.feed(bytes(MAX_FRAME_SIZE))
    # The intact frames come out, in order (random garbage passing a CRC by
    # chance would show up as an extra frame, at ~2^-16 per sync pair).
    assert [f.seq for f in frames if f.seq in (1, 2)] == [1, 2]
    assert frames[[f.seq for f in frames].index(1)].message == Setpoint(7, -3)
    stats = dec.stats()
    assert stats.bytes_in == stats.bytes_valid + stats.bytes_invalid + stats.buffered
    assert stats.buffered == 0


def test_garbage_counts_as_invalid_bytes_and_sync_lookalikes_as_header_errors():
    frame = encode_frame(Enable(session=5), 3)
    junk = b"\x00\x11" + SYNC + b"\xff\xff" + b"\x42" * 10   # 16 bytes
    dec = FrameDecoder()
    assert [f.message for f in dec.feed(junk + frame + junk)] == [Enable(session=5)]
    dec.feed(bytes(MAX_FRAME_SIZE))
    s = dec.stats()
    assert s.header_errors == 2          # two sync pairs with TYPE 0xFF
    assert s.bytes_invalid == 2 * len(junk) + MAX_FRAME_SIZE
    assert s.bytes_valid == len(frame)


def test_truncated_frame_at_end_of_stream_is_held_not_delivered():
    frames = [encode_frame(Disable(), 0), encode_frame(Status(*range(11)), 1)]
    dec = FrameDecoder()
    out = dec.feed(frames[0] + frames[1][:-1])
    assert [f.seq for f in out] == [0]
    assert dec.buffered == len(frames[1]) - 1
    # the last byte completes it
    assert [f.seq for f in dec.feed(frames[1][-1:])] == [1]
    assert dec.buffered == 0


def test_truncated_frame_followed_by_a_good_frame_resynchronises():
    good = encode_frame(Sensor(1, 2, 3, 1, 0, 0, 0, 0, 0), 9)
    dec = FrameDecoder()
    out = dec.feed(good[:20] + good + bytes(MAX_FRAME_SIZE))
    assert [f.seq for f in out] == [9]
    assert dec.crc_errors == 1


def test_reset_drops_a_partial_frame_and_counts_it_invalid():
    dec = FrameDecoder()
    dec.feed(encode_frame(Disable(), 0)[:5])
    dec.reset()
    assert dec.buffered == 0 and dec.bytes_invalid == 5
    assert dec.feed(encode_frame(Disable(), 0))[0].message == Disable()


def test_a_lone_first_sync_byte_at_a_chunk_end_is_kept():
    frame = encode_frame(Disable(), 0)
    dec = FrameDecoder()
    assert dec.feed(b"\x01\x02" + frame[:1]) == []
    assert dec.buffered == 1
    assert len(dec.feed(frame[1:])) == 1


def test_frame_after_a_false_long_candidate_arrives_within_one_max_frame():
    # A sync + header of an unknown type announcing 64 bytes precedes a real
    # frame: the real frame must come out once MAX_FRAME_SIZE bytes counted
    # from its own start have arrived -- not later, and it must not be lost.
    fake = SYNC + bytes((64, 0xD2))           # 0xD2: spare id, LEN 64 allowed
    real = encode_frame(Setpoint(for_tick=1, position_counts=2), 3)
    stream = fake + real + bytes(200)
    start = len(fake)
    dec = FrameDecoder()
    delivered_at = None
    for i in range(len(stream)):
        if dec.feed(stream[i:i + 1]):
            delivered_at = i + 1
            break
    assert delivered_at is not None
    assert delivered_at - start <= MAX_FRAME_SIZE
    assert dec.crc_errors == 1


def test_valid_frame_of_unknown_type_is_counted_and_skipped():
    unknown = _raw_frame(0xD2, b"future", seq=4)
    good = encode_frame(Disable(), 5)
    dec = FrameDecoder()
    assert [f.seq for f in dec.feed(unknown + good)] == [5]
    assert dec.unknown_types == 1 and dec.bytes_invalid == 0
    assert dec.sequence.gaps == 0            # its sequence number still counts


def test_known_type_with_wrong_length_is_rejected_at_the_header():
    wrong = _raw_frame(Sensor.TYPE_ID, bytes(27))          # SENSOR must be 28
    dec = FrameDecoder()
    assert dec.feed(wrong + bytes(MAX_FRAME_SIZE)) == []
    assert dec.header_errors == 1 and dec.crc_errors == 0


def test_length_above_the_global_maximum_is_rejected_at_the_header():
    dec = FrameDecoder()
    dec.feed(SYNC + bytes((65, 0xD2)) + bytes(100))
    assert dec.header_errors == 1 and dec.buffered < MAX_FRAME_SIZE


def test_direction_filter_rejects_frames_of_the_other_direction():
    host_frame = encode_frame(Setpoint(for_tick=1, position_counts=1), 0)
    drive_frame = encode_frame(Camera(1, 2, 3, 4), 0)
    host_rx = FrameDecoder(direction=Direction.DRIVE_TO_HOST)
    assert [f.message for f in host_rx.feed(host_frame + drive_frame)] == [Camera(1, 2, 3, 4)]
    assert host_rx.header_errors == 1
    drive_rx = FrameDecoder(direction=Direction.HOST_TO_DRIVE)
    assert len(drive_rx.feed(host_frame + drive_frame)) == 1


def test_sequence_gaps_and_duplicates_are_counted_by_the_decoder():
    frames = [encode_frame(Disable(), s) for s in (10, 11, 14, 14, 15)]
    dec = FrameDecoder()
    assert len(dec.feed(b"".join(frames))) == 5      # duplicates are delivered
    s = dec.stats()
    assert (s.seq_gaps, s.frames_lost, s.seq_duplicates) == (1, 2, 1)


@settings(max_examples=500, deadline=None)
@given(st.lists(st.binary(max_size=300), max_size=8))
def test_feed_never_raises_and_keeps_its_invariants_on_arbitrary_bytes(chunks):
    dec = FrameDecoder()
    for chunk in chunks:
        out = dec.feed(chunk)
        assert isinstance(out, list)
        assert dec.buffered < MAX_FRAME_SIZE
    s = dec.stats()
    assert s.bytes_in == sum(map(len, chunks)) == s.bytes_valid + s.bytes_invalid + s.buffered


def test_random_noise_with_planted_sync_headers_never_raises():
    rng = random.Random(1)
    dec = FrameDecoder()
    for _ in range(300):
        junk = bytearray(rng.randbytes(rng.randint(0, 200)))
        for _ in range(rng.randint(0, 4)):
            i = rng.randint(0, max(len(junk) - 4, 0))
            junk[i:i + 4] = SYNC + bytes((rng.choice([0, 4, 12, 28, 40, 64]),
                                          rng.randrange(256)))
        dec.feed(bytes(junk))
        assert dec.buffered < MAX_FRAME_SIZE
