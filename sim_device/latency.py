"""USB latency model: when each drive -> host frame reaches the host.

Times are *virtual ticks* (float): tick ``n`` starts at virtual time ``n``
(the realtime clock maps virtual time to the wall clock, the lockstep clock
releases whole ticks). A frame queued at tick ``n`` is released at
``n + latency_ticks + jitter``; releases stay in order (a USB pipe does not
reorder), except frames given an extra delay by fault injection, which are
overtaken by later ones.
"""

from __future__ import annotations

import heapq
import random
from collections import deque

__all__ = ["TxPipe"]


class TxPipe:
    """Ordered release queue for outgoing frames.

    Parameters
    ----------
    latency_ticks : float
        Nominal latency [ticks] (2.0 at 1 kHz for the default 2 ms).
    jitter_ticks : float
        Half-width of the jitter [ticks] (0 = none).
    dist : {"uniform", "normal"}
        Jitter distribution (normal: std = jitter / 2, truncated at +/- jitter).
    rng : random.Random
        Jitter source.

    Notes
    -----
    Entries are ``(release, seq, frame_bytes, kind, sensor_tick, intact)``;
    ``sensor_tick`` is the tick of a SENSOR frame (else ``None``), used by the
    lockstep clock to know which SENSOR the host can answer.
    """

    def __init__(self, latency_ticks: float, jitter_ticks: float = 0.0,
                 dist: str = "uniform", rng: random.Random | None = None) -> None:
        self.latency = latency_ticks
        self.jitter = jitter_ticks
        self.normal = dist == "normal"
        self.rng = rng or random.Random(0)
        self.fifo: deque = deque()
        self.delayed: list = []
        self.last_release = -1e300
        self.seq = 0
        self.queued = 0

    def _jitter(self) -> float:
        j = self.jitter
        if not j:
            return 0.0
        if self.normal:
            while True:
                x = self.rng.gauss(0.0, 0.5 * j)
                if -j <= x <= j:
                    return x
        return self.rng.uniform(-j, j)

    def push(self, now: float, frame: bytes, kind: str, sensor_tick: int | None = None,
             intact: bool = True, extra_delay: float = 0.0, immediate: bool = False) -> None:
        """Queue a frame produced at virtual time ``now``.

        Parameters
        ----------
        extra_delay : float
            Injected delay [ticks]; such a frame leaves the ordered stream.
        immediate : bool
            Release at ``now`` (HELLO_ACK), still behind frames already due.
        """
        self.seq += 1
        self.queued += 1
        if extra_delay > 0:
            rel = now + self.latency + extra_delay
            heapq.heappush(self.delayed, (rel, self.seq, frame, kind, sensor_tick, intact))
            return
        rel = now if immediate else now + self.latency + self._jitter()
        if rel < self.last_release:
            rel = self.last_release
        self.last_release = rel
        self.fifo.append((rel, self.seq, frame, kind, sensor_tick, intact))

    def next_release(self) -> float | None:
        """Virtual time of the next release, or None if nothing is queued."""
        t = None
        if self.fifo:
            t = self.fifo[0][0]
        if self.delayed and (t is None or self.delayed[0][0] < t):
            t = self.delayed[0][0]
        return t

    def due(self, now: float) -> list:
        """Pop every entry with ``release <= now``, in release order."""
        out = []
        fifo, delayed = self.fifo, self.delayed
        while True:
            a = fifo[0] if fifo and fifo[0][0] <= now else None
            b = delayed[0] if delayed and delayed[0][0] <= now else None
            if a is None and b is None:
                return out
            if b is None or (a is not None and a[0] <= b[0]):
                out.append(fifo.popleft())
            else:
                out.append(heapq.heappop(delayed))

    def __len__(self) -> int:
        return len(self.fifo) + len(self.delayed)
