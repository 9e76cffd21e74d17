"""Lockstep: the host frames waiting for a tick, and which of them advances it.

The lockstep clock (:class:`sim_device.clocks.LockstepRunner`) releases the
frames of tick ``n`` and waits for the host's *advancing* frame: a SETPOINT
whose ``for_tick`` is the newest SENSOR tick released, any other command, or
any frame while the drive is not ENABLED. The next tick gets the host's
frames up to and including that one.

One command never advances: a HELLO that repeats the open session while the
drive is not ENABLED. It is a handshake retry that crossed its HELLO_ACK (a
host retries every 100 ms, and a loaded machine can read the ACK later than
that), and for a DISABLED drive it changes nothing but one more HELLO_ACK.
Whether it is sent at all depends on the wall clock, so were it the answer,
the host's real answer (the ENABLE) would move one tick later on a loaded
machine only. It goes to the drive with the next tick's frames. (A HELLO
while ENABLED stops the drive, and one with another session opens a new
one: both advance.)

Two queues implement this:

* :class:`HostQueue` -- no host -> drive faults configured: the frames the
  drive decoded are the host's frames (the fault-free path; unchanged, so a
  fault-free run gives the same ground truth as before).
* :class:`FaultedHostQueue` -- with ``dir=rx`` faults (corrupt / drop /
  duplicate): the injector knows what it did, so the clock decides on the
  frames the host *sent* (a second decoder reads the bytes before the
  corruption, before drops and duplicates), and the drive gets the frames
  that survived the faults. A SETPOINT the injector dropped or corrupted
  therefore still counts as the host's answer: the run advances at once and
  the drive sees the missing setpoint (``missed_setpoints``,
  ``late_setpoints``, STATUS ``rx_crc_errors``) instead of waiting out
  ``lockstep_timeout``. Frames that survived are handed over up to the
  advancing frame by sequence number (a duplicate goes with its original).
  Which frames a tick gets depends only on the byte stream, never on how
  reads chunked it, so faulted runs are deterministic too.
"""

from __future__ import annotations

from collections import deque

from firmware_protocol import Direction, FrameDecoder, Hello, Plan, Setpoint

__all__ = ["HostQueue", "FaultedHostQueue", "make_host_queue"]


def _advancing(frames, start: int, awaited: int, enabled: bool, session: int | None) -> int:
    """Index of the first advancing frame at or after ``start``, else -1.

    ``session`` is the drive's open session (a HELLO repeating it while not
    ``enabled`` is a retry, never the answer: see the module docstring)."""
    for i in range(start, len(frames)):
        msg = frames[i].message
        kind = type(msg)
        if kind is Plan and enabled:  # far-ahead targets, sent after the tick's SETPOINT: never the answer
            continue
        if kind is Hello and not enabled and msg.session == session:
            continue
        if kind is not Setpoint or not enabled or msg.for_tick == awaited:
            return i
    return -1


class HostQueue:
    """Decoded host frames in arrival order (no host -> drive faults).

    Parameters
    ----------
    decode : callable
        ``decode(bytes) -> list of Frame`` (the runner's decoder).
    """

    def __init__(self, decode) -> None:
        self.decode = decode
        self.pending: deque = deque()
        self.scanned = 0

    def feed(self, data: bytes) -> None:
        """Bytes read from the host."""
        self.pending.extend(self.decode(data))

    def __bool__(self) -> bool:
        return bool(self.pending)

    def pop(self):
        """The oldest frame (before the session: one at a time)."""
        self.scanned = 0
        return self.pending.popleft()

    def take_advancing(self, awaited: int, enabled: bool, session: int | None = None) -> list | None:
        """Frames up to and including the first advancing one; None if none yet.

        ``awaited`` is the newest SENSOR tick released, ``enabled`` whether the
        drive is ENABLED, ``session`` its open session. Call again after
        :meth:`feed` (frames already scanned are not scanned twice).
        """
        pending = self.pending
        found = _advancing(pending, self.scanned, awaited, enabled, session)
        if found < 0:
            self.scanned = len(pending)
            return None
        self.scanned = 0
        return [pending.popleft() for _ in range(found + 1)]

    def take_all(self) -> list:
        """Everything received (the lockstep timeout)."""
        out = list(self.pending)
        self.pending.clear()
        self.scanned = 0
        return out


class FaultedHostQueue(HostQueue):
    """Host frames with ``dir=rx`` faults: decide on the frames sent, hand over the survivors.

    Parameters
    ----------
    decoder : FrameDecoder
        The drive's decoder (its counters are what STATUS reports).
    injector : FaultInjector
        Applies the rx faults.
    now : callable
        ``now() -> int``: the run tick (the faults' time windows).
    """

    def __init__(self, decoder: FrameDecoder, injector, now) -> None:
        super().__init__(None)
        self.decoder = decoder
        self.injector = injector
        self.now = now
        self.sent = FrameDecoder(direction=Direction.HOST_TO_DRIVE)   # what the host sent
        self.intended: deque = deque()

    def feed(self, data: bytes) -> None:
        inj = self.injector
        n = self.now()
        self.intended.extend(self.sent.feed(data))
        frames = self.decoder.feed(inj.apply_rx_bytes(data, n))
        if frames:
            frames = inj.apply_rx_frames(frames, n)
        self.pending.extend(frames)

    def __bool__(self) -> bool:
        return bool(self.intended) or bool(self.pending)

    def pop(self):
        """Before the session no rx fault is active: both streams are the same."""
        frame = self.pending.popleft() if self.pending else None
        if self.intended:
            self._drop_intended_through(frame.seq if frame is not None else self.intended[0].seq)
        self.scanned = 0
        return frame

    def _drop_intended_through(self, seq: int) -> None:
        intended = self.intended
        while intended and (seq - intended[0].seq) & 0xFFFF < 0x8000:
            intended.popleft()

    def take_advancing(self, awaited: int, enabled: bool, session: int | None = None) -> list | None:
        intended = self.intended
        found = _advancing(intended, self.scanned, awaited, enabled, session)
        if found < 0:
            self.scanned = len(intended)
            return None
        seq = intended[found].seq
        for _ in range(found + 1):
            intended.popleft()
        self.scanned = 0
        out = []
        pending = self.pending
        while pending and (seq - pending[0].seq) & 0xFFFF < 0x8000:   # sent up to it
            out.append(pending.popleft())
        return out

    def take_all(self) -> list:
        self.intended.clear()
        return super().take_all()


def make_host_queue(runner) -> HostQueue:
    """The queue for ``runner``: faulted if any host -> drive fault is configured."""
    if runner.injector.rx_active:
        return FaultedHostQueue(runner.decoder, runner.injector, lambda: runner.drive.n)
    return HostQueue(runner._decode)
