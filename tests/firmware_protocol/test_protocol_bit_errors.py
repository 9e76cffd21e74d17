"""Bit errors in a valid frame are detected -- exhaustively for 1 and 2 bits.

For every message type the golden frame is corrupted in every single bit and
every pair of bits. Each corrupted frame is fed to a decoder followed by a
clean sentinel frame and idle bytes; the decoder must deliver exactly the
sentinel, and must
not have accepted the corrupted bytes even as an unknown type. This checks
detection (CRC-16 Hamming distance 4 plus exact LEN-per-TYPE validation plus
type ids 4 bits apart) *and* that the decoder resynchronises right after.
"""

import itertools
import random

import pytest

from firmware_protocol import MAX_FRAME_SIZE, Disable, FrameDecoder, encode_frame
from firmware_protocol.golden_vectors import load_golden_vectors

FIRST_VECTOR_OF_EACH_TYPE = list({v.name: v for v in reversed(load_golden_vectors())}.values())
SENTINEL_FRAME = encode_frame(Disable(), 0x1234)
# A corrupted LEN can make the decoder wait for up to one maximal frame before
# it can reject the candidate; these idle bytes (no sync in them) let it.
IDLE = bytes(MAX_FRAME_SIZE)


def _undetected(frame: bytes, flip_sets) -> list:
    """Bit-flip sets after which the decoder did not deliver exactly the sentinel."""
    dec = FrameDecoder()
    bad = []
    for flips in flip_sets:
        corrupted = bytearray(frame)
        for bit in flips:
            corrupted[bit >> 3] ^= 1 << (bit & 7)
        before = dec.unknown_types
        out = dec.feed(bytes(corrupted) + SENTINEL_FRAME + IDLE)
        if len(out) != 1 or out[0].seq != 0x1234 or dec.unknown_types != before \
                or dec.buffered:
            bad.append(flips)
            dec = FrameDecoder()
    return bad


@pytest.mark.parametrize("vec", FIRST_VECTOR_OF_EACH_TYPE, ids=lambda v: v.name)
def test_every_single_bit_error_is_detected(vec):
    bits = range(len(vec.frame) * 8)
    assert _undetected(vec.frame, ((b,) for b in bits)) == []


@pytest.mark.parametrize("vec", FIRST_VECTOR_OF_EACH_TYPE, ids=lambda v: v.name)
def test_every_double_bit_error_is_detected(vec):
    pairs = itertools.combinations(range(len(vec.frame) * 8), 2)
    assert _undetected(vec.frame, pairs) == []


def test_sampled_triple_bit_errors_in_a_sensor_frame_are_detected():
    # Hamming distance 4 covers 3-bit errors as well; 20 000 random triples.
    vec = next(v for v in FIRST_VECTOR_OF_EACH_TYPE if v.name == "SENSOR")
    rng = random.Random(4)
    triples = [rng.sample(range(len(vec.frame) * 8), 3) for _ in range(20_000)]
    assert _undetected(vec.frame, triples) == []


def test_the_harness_notices_an_undetected_error():
    # Guard against a vacuous harness: flipping no bit at all must be reported
    # as "not detected" (the intact frame is delivered before the sentinel).
    vec = FIRST_VECTOR_OF_EACH_TYPE[0]
    assert _undetected(vec.frame, [()]) == [()]
