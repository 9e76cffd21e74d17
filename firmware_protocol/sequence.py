"""Sequence numbers and wrapping counters.

Every frame carries a 16-bit sequence number; each direction has its own
counter, incremented by one per frame sent (every type), wrapping
``0xFFFF -> 0``. The receiver's :class:`SequenceTracker` classifies each
arriving number against the highest seen so far, with a 64-frame window to
tell a duplicate from a late arrival::

    d = (seq - highest) mod 2^16
    d == 0                      DUPLICATE
    1 <= d < 2^15               ahead: IN_ORDER if d == 1, else GAP (d - 1 lost)
    back = 2^16 - d < 64        behind, inside the window:
                                  LATE if it was counted lost (lost -= 1),
                                  else DUPLICATE
    otherwise                   RESYNC (the peer restarted its counter)

Serial links do not reorder, so LATE and RESYNC are rare: LATE appears with
fault injection, RESYNC when the peer reboots without a new handshake.
"""

from __future__ import annotations

from enum import IntEnum

from .constants import SEQ_MODULUS, TICK_MODULUS

__all__ = ["SeqEvent", "SequenceTracker", "SequenceCounter", "wrap_delta", "tick_delta"]

_HALF = SEQ_MODULUS // 2
_MASK = SEQ_MODULUS - 1


def wrap_delta(a: int, b: int, modulus: int) -> int:
    """Signed difference ``a - b`` of two wrapping counters.

    Parameters
    ----------
    a, b : int
        Counter values, 0 ... modulus - 1.
    modulus : int
        ``2**bits`` of the counter.

    Returns
    -------
    int
        The ``d`` with ``d == a - b (mod modulus)`` and
        ``-modulus/2 <= d < modulus/2``.
    """
    half = modulus >> 1
    return ((a - b + half) % modulus) - half


def tick_delta(a: int, b: int) -> int:
    """Signed number of device ticks from ``b`` to ``a`` (uint32 wrap-around).

    >>> tick_delta(5, 0xFFFFFFFE)
    7
    """
    return wrap_delta(a, b, TICK_MODULUS)


class SeqEvent(IntEnum):
    """Outcome of :meth:`SequenceTracker.observe`."""

    FIRST = 0
    """First frame since creation or :meth:`SequenceTracker.reset`."""
    IN_ORDER = 1
    GAP = 2
    """Frames were lost before this one; see ``last_lost``."""
    DUPLICATE = 3
    LATE = 4
    """A frame previously counted as lost arrived after later ones."""
    RESYNC = 5
    """Too far behind to be a late frame: the sender restarted its counter."""


class SequenceCounter:
    """Sender side: the next sequence number, wrapping.

    Parameters
    ----------
    start : int, optional
        First number to hand out (default 0).
    """

    __slots__ = ("value",)

    def __init__(self, start: int = 0) -> None:
        self.value = start & _MASK

    def next(self) -> int:
        """Return the current number and advance by one."""
        value = self.value
        self.value = (value + 1) & _MASK
        return value


class SequenceTracker:
    """Receiver side: classify arriving sequence numbers, count gaps and dups.

    Parameters
    ----------
    window : int, optional
        How many frames behind the highest one are remembered (1 ... 64,
        default 64).

    Attributes
    ----------
    received : int
        Numbers observed.
    gaps : int
        GAP events (a run of lost frames counts once).
    lost : int
        Frames presumed lost: the sum of gap lengths minus LATE arrivals.
    duplicates, late, resyncs : int
        Counts of those events.
    last_lost : int
        Frames missing before the most recent GAP.
    highest : int or None
        Highest number seen, ``None`` before the first.
    """

    __slots__ = ("window", "received", "gaps", "lost", "duplicates", "late",
                 "resyncs", "last_lost", "highest", "_missing", "_mask")

    def __init__(self, window: int = 64) -> None:
        if not 1 <= window <= 64:
            raise ValueError("window must be 1 ... 64")
        self.window = window
        self._mask = (1 << window) - 1
        self.received = self.gaps = self.lost = 0
        self.duplicates = self.late = self.resyncs = 0
        self.last_lost = 0
        self.highest: int | None = None
        self._missing = 0  # bit i: frame (highest - i) was counted as lost

    def reset(self) -> None:
        """Forget the last number (keep the counters): next one is FIRST.

        Call it when a new session starts (HELLO / HELLO_ACK).
        """
        self.highest = None
        self._missing = 0

    def observe(self, seq: int) -> SeqEvent:
        """Account for one received sequence number.

        Parameters
        ----------
        seq : int
            The frame's SEQ field, 0 ... 65535.

        Returns
        -------
        SeqEvent
        """
        self.received += 1
        highest = self.highest
        if highest is None:
            self.highest = seq
            self._missing = 0
            return SeqEvent.FIRST
        d = (seq - highest) & _MASK
        if d == 1:
            self.highest = seq
            self._missing = (self._missing << 1) & self._mask
            return SeqEvent.IN_ORDER
        if d == 0:
            self.duplicates += 1
            return SeqEvent.DUPLICATE
        if d < _HALF:
            # frames highest+1 ... seq-1 are missing: bits 1 ... d-1
            self.highest = seq
            self._missing = ((self._missing << d) | ((1 << d) - 2)) & self._mask
            self.gaps += 1
            self.lost += d - 1
            self.last_lost = d - 1
            return SeqEvent.GAP
        back = SEQ_MODULUS - d
        if back < self.window:
            bit = 1 << back
            if self._missing & bit:
                self._missing &= ~bit
                self.late += 1
                self.lost -= 1
                return SeqEvent.LATE
            self.duplicates += 1
            return SeqEvent.DUPLICATE
        self.resyncs += 1
        self.highest = seq
        self._missing = 0
        return SeqEvent.RESYNC
