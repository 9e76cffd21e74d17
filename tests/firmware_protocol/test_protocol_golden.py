"""Golden byte vectors: the stored file is the contract for both sides.

The tests read ``firmware_protocol/golden/vectors.json`` and never regenerate
it, so any layout change shows up here as a byte mismatch.
"""

import struct

import pytest

from firmware_protocol import (REGISTRY, FrameDecoder, crc16, decode_frame,
                               encode_frame, message_class)
from firmware_protocol.crc import crc16_bitwise
from firmware_protocol.golden_vectors import (golden_path, load_golden_file,
                                              load_golden_vectors, message_from_fields)

VECTORS = load_golden_vectors()
IDS = [v.case for v in VECTORS]


def test_golden_file_is_packaged_and_covers_every_message_type():
    assert golden_path().is_file()
    names = {v.name for v in VECTORS}
    assert names == {cls.NAME for cls in REGISTRY.values()}
    assert len(IDS) == len(set(IDS)), "case labels must be unique"


def test_golden_file_states_the_crc_variant_and_its_check_value():
    crc = load_golden_file()["crc"]
    assert (crc["name"], crc["poly"], crc["init"], crc["xorout"]) == \
        ("CRC-16/CCITT-FALSE", "0x1021", "0xFFFF", "0x0000")
    assert crc["refin"] is False and crc["refout"] is False
    assert int(crc["check"], 16) == crc16(crc["check_input_ascii"].encode()) == 0x29B1


@pytest.mark.parametrize("vec", VECTORS, ids=IDS)
def test_encoding_the_stored_fields_gives_the_stored_bytes(vec):
    msg = message_from_fields(vec.name, vec.fields)
    assert encode_frame(msg, vec.seq).hex() == vec.frame.hex()


@pytest.mark.parametrize("vec", VECTORS, ids=IDS)
def test_decoding_the_stored_bytes_gives_the_stored_fields(vec):
    frame = decode_frame(vec.frame)
    assert frame.seq == vec.seq
    assert frame.message.NAME == vec.name
    assert frame.message.to_dict() == vec.fields
    # the streaming decoder agrees with the strict one
    assert FrameDecoder().feed(vec.frame) == [frame]


@pytest.mark.parametrize("vec", VECTORS, ids=IDS)
def test_stored_frame_parses_by_the_spec_alone(vec):
    """Re-derive header and CRC by hand from docs/protocol.md §3, using the
    bit-by-bit CRC, independent of the codec."""
    f = vec.frame
    assert f[0:2] == b"\xa5\x5a"
    length, type_id, seq = f[2], f[3], struct.unpack_from("<H", f, 4)[0]
    assert len(f) == 6 + length + 2
    assert message_class(type_id).NAME == vec.name
    assert length == message_class(type_id).SIZE
    assert seq == vec.seq
    assert struct.unpack_from("<H", f, len(f) - 2)[0] == crc16_bitwise(f[:-2])


def test_setpoint_vector_matches_a_hand_assembled_frame():
    # SETPOINT(for_tick=1234, position_counts=55000, force_ff_mn=12500,
    # apply_tick=0), seq 5, built field by field from the spec table (all
    # little-endian).
    body = (b"\xa5\x5a" + bytes([16, 0x55]) + (5).to_bytes(2, "little")
            + (1234).to_bytes(4, "little") + (55000).to_bytes(4, "little", signed=True)
            + (12500).to_bytes(4, "little", signed=True) + (0).to_bytes(4, "little"))
    expected = body + crc16_bitwise(body).to_bytes(2, "little")
    vec = next(v for v in VECTORS if v.case == "SETPOINT/positive")
    assert vec.frame == expected


def test_sensor_vector_field_offsets_match_the_spec_table():
    vec = next(v for v in VECTORS if v.case == "SENSOR/enabled")
    p = vec.frame[6:-2]
    values = struct.unpack("<IiiBBHIIii", p)
    assert values == tuple(
        vec.fields[k] for k in ("tick", "encoder_counts", "accel_raw", "state", "flags",
                                "fault_flags", "sp_applied_tick", "sp_for_tick",
                                "force_mn", "force_mean_mn"))
