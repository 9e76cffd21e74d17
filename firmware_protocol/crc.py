"""CRC-16/CCITT-FALSE, the frame check sequence of the protocol.

Parameters (Rocksoft/Williams model, as in the reveng catalogue, where this
variant is listed as CRC-16/IBM-3740 with the alias CRC-16/CCITT-FALSE)::

    width   16
    poly    0x1021        x^16 + x^12 + x^5 + 1
    init    0xFFFF
    refin   false         bytes enter MSB first
    refout  false
    xorout  0x0000
    check   0x29B1        CRC of the ASCII bytes "123456789"
    residue 0x0000

Three implementations with identical results are provided:

* :func:`crc16` -- the production path, :func:`binascii.crc_hqx` (C code in
  the standard library; it is this CRC with the init value passed in);
* :func:`crc16_table` -- the byte-wise table-driven algorithm a DSP firmware
  would use, in pure Python, built on :data:`CRC16_TABLE`;
* :func:`crc16_bitwise` -- the bit-by-bit definition, the reference the other
  two are tested against.

The polynomial 0x1021 is (x + 1) times a primitive degree-15 polynomial, so
for any frame this protocol can carry (at most 70 covered bytes = 560 bits,
far below the 32 751-bit limit) it detects every error of 1, 2 or 3 bits,
every odd number of bit errors and every burst of up to 16 bits
(Hamming distance 4).
"""

from __future__ import annotations

import binascii

__all__ = [
    "CRC16_POLY",
    "CRC16_INIT",
    "CRC16_CHECK",
    "CRC16_TABLE",
    "crc16",
    "crc16_table",
    "crc16_bitwise",
]

CRC16_POLY = 0x1021
"""Generator polynomial, normal (MSB-first) representation."""

CRC16_INIT = 0xFFFF
"""Initial register value."""

CRC16_CHECK = 0x29B1
"""CRC of ``b"123456789"``; the standard check value of the variant."""


def crc16_bitwise(data: bytes, crc: int = CRC16_INIT) -> int:
    """CRC-16/CCITT-FALSE by its definition, one bit at a time.

    Parameters
    ----------
    data : bytes-like
        Bytes to cover, in wire order.
    crc : int, optional
        Register value to start from (default ``0xFFFF``); pass a previous
        result to continue over more data.

    Returns
    -------
    int
        The 16-bit CRC, 0 ... 0xFFFF.
    """
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            if crc & 0x8000:
                crc = ((crc << 1) ^ CRC16_POLY) & 0xFFFF
            else:
                crc = (crc << 1) & 0xFFFF
    return crc


def _make_table() -> tuple[int, ...]:
    return tuple(crc16_bitwise(bytes([n]), 0) for n in range(256))


CRC16_TABLE: tuple[int, ...] = _make_table()
"""256-entry lookup table: ``CRC16_TABLE[n]`` is the CRC (init 0) of byte ``n``
shifted through the register; ``CRC16_TABLE[1] == 0x1021``."""


def crc16_table(data: bytes, crc: int = CRC16_INIT) -> int:
    """CRC-16/CCITT-FALSE, byte-wise table algorithm (the firmware algorithm).

    One table look-up per byte::

        crc = (crc << 8) ^ TABLE[((crc >> 8) ^ byte) & 0xFF]     (mod 2^16)

    Parameters and return value as :func:`crc16_bitwise`.
    """
    table = CRC16_TABLE
    for byte in data:
        crc = ((crc << 8) & 0xFF00) ^ table[(crc >> 8) ^ byte]
    return crc


def crc16(data: bytes, crc: int = CRC16_INIT) -> int:
    """CRC-16/CCITT-FALSE, fast path (:func:`binascii.crc_hqx`).

    Parameters and return value as :func:`crc16_bitwise`. ``crc_hqx`` is the
    unreflected CRC with polynomial 0x1021 and no final xor, i.e. XMODEM when
    started from 0 and CCITT-FALSE when started from 0xFFFF.
    """
    return binascii.crc_hqx(data, crc)
