"""CRC-16/CCITT-FALSE: check value, table, and agreement of the three paths."""

from hypothesis import given, strategies as st

from firmware_protocol.crc import (CRC16_CHECK, CRC16_TABLE, crc16, crc16_bitwise,
                                   crc16_table)


def test_check_value_of_123456789_is_0x29b1_for_all_implementations():
    # 0x29B1 is the catalogue check value of CRC-16/CCITT-FALSE (reveng: IBM-3740).
    assert CRC16_CHECK == 0x29B1
    for impl in (crc16, crc16_table, crc16_bitwise):
        assert impl(b"123456789") == 0x29B1


def test_empty_input_returns_the_init_value_0xffff():
    assert crc16(b"") == crc16_table(b"") == crc16_bitwise(b"") == 0xFFFF


def test_table_entries_are_the_polynomial_shifted_through_the_register():
    assert len(CRC16_TABLE) == 256
    assert CRC16_TABLE[0] == 0x0000
    assert CRC16_TABLE[1] == 0x1021           # the polynomial itself
    assert CRC16_TABLE[0x80] == 0x9188        # x^7 * x^16 mod P, by hand
    assert CRC16_TABLE[0xFF] == 0x1EF0


@given(st.binary(max_size=200))
def test_fast_and_table_crc_equal_the_bitwise_definition(data):
    ref = crc16_bitwise(data)
    assert crc16(data) == ref
    assert crc16_table(data) == ref


@given(st.binary(max_size=80), st.binary(max_size=80))
def test_crc_can_be_continued_across_chunks(a, b):
    assert crc16(b, crc16(a)) == crc16(a + b)
    assert crc16_table(b, crc16_table(a)) == crc16_bitwise(a + b)


def test_not_xmodem_leading_zero_bytes_change_the_crc():
    # CRC-16/XMODEM (init 0) cannot see leading zero bytes; init 0xFFFF can.
    assert crc16(b"\x00\x01") != crc16(b"\x01")
    assert crc16(b"\x00\x01", 0) == crc16(b"\x01", 0)
