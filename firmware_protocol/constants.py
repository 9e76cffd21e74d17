"""Frame layout constants (docs/protocol.md §3).

::

    offset  0      1      2      3      4      5      6 ... 6+LEN-1   6+LEN  7+LEN
          +------+------+------+------+------+------+--------------+------+------+
          | 0xA5 | 0x5A | LEN  | TYPE |   SEQ (LE)  |   PAYLOAD    |  CRC (LE)   |
          +------+------+------+------+------+------+--------------+------+------+
          |<---------------------- CRC-16/CCITT-FALSE covers ------>|

    LEN   uint8   payload length in bytes, 0 ... MAX_PAYLOAD
    TYPE  uint8   message type id (see messages.py)
    SEQ   uint16  per-direction frame counter, wraps 0xFFFF -> 0
    CRC   uint16  CRC-16/CCITT-FALSE over bytes 0 ... 5+LEN, little-endian
"""

from __future__ import annotations

__all__ = [
    "SYNC",
    "SYNC0",
    "SYNC1",
    "HEADER_SIZE",
    "CRC_SIZE",
    "OVERHEAD",
    "MAX_PAYLOAD",
    "MAX_FRAME_SIZE",
    "SEQ_MODULUS",
    "TICK_MODULUS",
    "INVALID_TYPE_IDS",
]

SYNC0 = 0xA5
SYNC1 = 0x5A
SYNC = bytes((SYNC0, SYNC1))
"""Two sync bytes that open every frame. ``A5 5A`` has no self-overlap (no
proper prefix equals a suffix), so a scan never has to back up."""

HEADER_SIZE = 6
"""Sync (2) + LEN (1) + TYPE (1) + SEQ (2)."""

CRC_SIZE = 2
OVERHEAD = HEADER_SIZE + CRC_SIZE
"""Bytes added to every payload: 8."""

MAX_PAYLOAD = 64
"""Largest payload of any frame, known type or not (HELLO_ACK is exactly 64).
A header announcing more is rejected at once."""

MAX_FRAME_SIZE = MAX_PAYLOAD + OVERHEAD
"""72 bytes. Also the bound on what a receiver must buffer."""

SEQ_MODULUS = 1 << 16
"""Sequence numbers are uint16 and wrap."""

TICK_MODULUS = 1 << 32
"""Device tick counters are uint32 and wrap (after 49.7 days at 1 kHz)."""

INVALID_TYPE_IDS = frozenset((0x00, 0xFF))
"""Type ids never assigned: a header carrying one is rejected at once
(idle-line and erased-buffer patterns)."""
