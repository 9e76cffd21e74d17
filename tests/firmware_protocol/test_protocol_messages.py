"""Message registry, layout rules and encode-side validation."""

import itertools
import math

import pytest

from firmware_protocol import (REGISTRY, Camera, DecodeError, Direction, EncodeError,
                               Fault, HelloAck, ProtocolError, Sensor, Setpoint,
                               UnknownMessageType, encode_frame, message_class)
from firmware_protocol.codes import DriveState, FaultCode, FaultFlag, fault_flag
from firmware_protocol.constants import MAX_PAYLOAD


def test_type_ids_differ_pairwise_in_at_least_four_bits():
    # Extended Hamming (8,4) codewords: no <= 3-bit error in TYPE maps one known
    # message onto another (docs/protocol.md §5).
    for a, b in itertools.combinations(REGISTRY, 2):
        assert bin(a ^ b).count("1") >= 4, (hex(a), hex(b))


def test_bit7_of_the_type_id_is_the_direction():
    for type_id, cls in REGISTRY.items():
        expected = Direction.DRIVE_TO_HOST if type_id & 0x80 else Direction.HOST_TO_DRIVE
        assert cls.DIRECTION is expected
    names = {c.NAME for c in REGISTRY.values() if c.DIRECTION is Direction.HOST_TO_DRIVE}
    assert names == {"HELLO", "ENABLE", "DISABLE", "CLEAR_FAULT", "SETPOINT", "ESTOP", "PLAN"}


def test_payload_sizes_are_the_documented_ones_and_fit_the_global_maximum():
    sizes = {c.NAME: c.SIZE for c in REGISTRY.values()}
    assert sizes == {"HELLO": 8, "ENABLE": 4, "DISABLE": 0, "CLEAR_FAULT": 4,
                     "SETPOINT": 16, "ESTOP": 0, "PLAN": 64, "HELLO_ACK": 64, "SENSOR": 32,
                     "CAMERA": 12, "FAULT": 40, "STATUS": 40}
    assert max(sizes.values()) == MAX_PAYLOAD


def test_every_multi_byte_field_is_naturally_aligned():
    # Lets a firmware overlay a packed C struct without unaligned accesses.
    for cls in REGISTRY.values():
        for spec in cls.FIELDS:
            if spec.kind != "str":
                assert spec.offset % (spec.size // spec.count) == 0, (cls.NAME, spec.name)


def test_out_of_range_field_raises_encode_error_naming_the_field():
    with pytest.raises(EncodeError, match=r"SENSOR\.state = 300 does not fit uint8"):
        Sensor(1, 2, 3, 300, 0, 0, 0, 0, 0).encode()
    with pytest.raises(EncodeError, match=r"SETPOINT\.position_counts"):
        encode_frame(Setpoint(for_tick=0, position_counts=2**31), 0)
    with pytest.raises(EncodeError, match=r"SETPOINT\.for_tick = -1"):
        encode_frame(Setpoint(for_tick=-1, position_counts=0), 0)


def test_bad_sequence_number_raises_encode_error():
    with pytest.raises(EncodeError, match="sequence number 65536"):
        encode_frame(Setpoint(for_tick=0, position_counts=0), 0x10000)


def test_text_fields_must_be_short_ascii_without_nul():
    ok = Fault(tick=0, code=FaultCode.LIMIT, fault_flags=0, detail="x" * 32)
    assert Fault.decode(ok.encode()) == ok
    for bad in ("x" * 33, "température", "a\0b"):
        with pytest.raises(EncodeError, match="FAULT.detail"):
            Fault(tick=0, code=1, fault_flags=0, detail=bad).encode()


def test_float_gains_overflowing_float32_raise_encode_error():
    with pytest.raises(EncodeError, match="kp_n_per_m"):
        HelloAck(1, 0, 1, 0, 0, "", 1000, 10000, 1000, 1, 1, 1, 1, 1e39, 0.0,
                 0, 0, 0, 0).encode()


def test_float_gains_are_rounded_to_float32():
    ack = HelloAck(1, 0, 1, 0, 0, "", 1000, 10000, 1000, 1, 1, 1, 1, 0.1, 0.0,
                   0, 0, 0, 0)
    back = HelloAck.decode(ack.encode())
    assert back.kp_n_per_m != 0.1 and math.isclose(back.kp_n_per_m, 0.1, rel_tol=1e-7)


def test_non_ascii_text_on_the_wire_decodes_with_replacement_not_error():
    payload = bytearray(Fault(0, 1, 0, "ok").encode())
    payload[8:10] = b"\xff\xfe"
    assert Fault.decode(bytes(payload)).detail == "\ufffd\ufffd"


def test_strict_decode_rejects_wrong_payload_size():
    with pytest.raises(DecodeError, match="CAMERA payload must be 12 bytes, got 11"):
        Camera.decode(bytes(11))


def test_unknown_type_lookup_raises_a_lookup_error_of_the_package():
    with pytest.raises(UnknownMessageType) as info:
        message_class(0xD2)
    assert isinstance(info.value, LookupError) and isinstance(info.value, ProtocolError)


def test_all_errors_share_one_root_and_subclass_fitting_builtins():
    assert issubclass(EncodeError, ProtocolError) and issubclass(EncodeError, ValueError)
    assert issubclass(DecodeError, ProtocolError) and issubclass(DecodeError, ValueError)


def test_fault_flag_bit_is_code_minus_one():
    assert fault_flag(FaultCode.WATCHDOG) == FaultFlag.WATCHDOG == 1
    assert fault_flag(FaultCode.INTERNAL) == FaultFlag.INTERNAL == 1 << 5
    assert fault_flag(FaultCode.NONE) == 0
    for code in FaultCode:
        if code:
            assert fault_flag(code).name == code.name


def test_describe_uses_enum_names_and_tolerates_unknown_values():
    s = Sensor(1, 2, 3, DriveState.ENABLED, 0, 0, 0, 0, 0).describe()
    assert "state=ENABLED" in s
    assert "state=DriveState(9)" in Sensor(1, 2, 3, 9, 0, 0, 0, 0, 0).describe()


def test_describe_names_flag_bits_and_keeps_unknown_bits_in_hex():
    s = Sensor(1, 2, 3, 1, 0b101, FaultFlag.WATCHDOG | 0x100, 0, 0, 0).describe()
    assert "flags=SETPOINT_VALID|FORCE_SATURATED" in s
    assert "fault_flags=WATCHDOG|0x100" in s
    assert "fault_flags=0" in Sensor(1, 2, 3, 1, 0, 0, 0, 0, 0).describe()
