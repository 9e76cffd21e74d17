"""The drive's watchdog: ticks without a target, and (protocol 1.1) a silent host.

docs/protocol.md §9: while ENABLED, ``watchdog_ticks`` ticks in a row without
a target latch WATCHDOG; before the first applied setpoint a longer grace
(``max(50, 10 watchdog_ticks)``) covers the host's round trip. With the plan
negotiated the drive also trips when no host frame has arrived for
``drive.host_silence`` [s], even while the plan still covers the ticks.
"""

from __future__ import annotations

__all__ = ["Watchdog"]


class Watchdog:
    """The counts the watchdog keeps.

    Parameters
    ----------
    ticks : int
        ``watchdog_ticks``: ticks without a target that trip it once armed.
    silence_ticks : int
        Ticks without a host frame that trip it (plan sessions).
    tick_rate : int
        [Hz], for the trip's text.

    Attributes
    ----------
    missed : int
        Ticks in a row without a target (not counted while the drive is suspended).
    last_rx_n : int
        The drive's tick count when the last host frame arrived.
    last_rx_tick : int or None
        The wire tick before which the last host frame arrived (the exit report).
    """

    __slots__ = ("ticks", "grace", "silence_ticks", "tick_rate", "missed", "last_rx_n", "last_rx_tick")

    def __init__(self, ticks: int, silence_ticks: int, tick_rate: int) -> None:
        self.ticks = ticks
        self.grace = max(50, 10 * ticks)
        self.silence_ticks = silence_ticks
        self.tick_rate = tick_rate
        self.missed = 0
        self.last_rx_n = 0
        self.last_rx_tick: int | None = None

    def heard(self, n: int, tick_no: int) -> None:
        """A host frame arrived before tick count ``n`` (wire tick ``tick_no``)."""
        self.last_rx_n = n
        self.last_rx_tick = tick_no

    def miss(self, armed: bool) -> bool:
        """One more tick without a target; ``True``: it trips (``armed``: a setpoint applied
        since ENABLE, else the grace applies)."""
        self.missed += 1
        return self.missed >= (self.ticks if armed else self.grace)

    def host_silent(self, n: int) -> bool:
        """No host frame for :attr:`silence_ticks` ticks by tick count ``n``."""
        return n - self.last_rx_n >= self.silence_ticks

    def silence_ms(self, n: int) -> int:
        """How long the host has been silent at tick count ``n`` [ms]."""
        return round((n - self.last_rx_n) * 1000 / self.tick_rate)
