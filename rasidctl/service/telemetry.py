"""Live telemetry and events for the service's subscribers, never in the tick's way.

The tick's only cost is one ``deque.append`` of the row it builds anyway
(the tick row, :class:`rasidctl.tick.row.TickRow`) into a
ring of :data:`RING_ROWS`, and on a scored tick one ``array.append`` of the
estimated tip error (the job is scored on the estimate, as ``replay`` scores); a 10 ms timer of the event loop takes the rows
out, decimates them per subscriber (``telemetry_hz``, default 100 Hz),
encodes them and writes them. A subscriber whose socket buffer holds more
than :data:`MAX_BUFFERED_BYTES` loses the message, counted (``dropped``),
and a closed one is forgotten: a slow or dead viewer never delays a tick or
another viewer.
"""

from __future__ import annotations

import collections

from rasidctl.runtime.channels import encode_tick, tick_message
from rasidctl.runtime.estimate_scores import EstimateScores
from rasidctl.runtime.phases import Phase
from rasidctl.service import rpc
from rasidctl.tick.row import TickRow

#: Rows kept between two flushes (2 s at 1 kHz; older rows are overwritten).
RING_ROWS = 2000
#: Flush period [s].
FLUSH_PERIOD = 0.01
#: A subscriber's socket buffer beyond which its messages are dropped [bytes].
MAX_BUFFERED_BYTES = 256 * 1024
#: Most subscribers at once.
MAX_SUBSCRIBERS = 16
#: Telemetry rates a subscriber may ask for [Hz] (divisors of the 1 kHz tick).
RATES = (1, 2, 5, 10, 20, 25, 50, 100, 125, 200, 250, 500, 1000)

_PHASES = [phase.value for phase in Phase]


class Subscriber:
    """One subscribed connection: its writer, its decimation, its counts."""

    def __init__(self, writer, every: int, events: bool, telemetry: bool) -> None:
        self.writer, self.every, self.events, self.telemetry = writer, every, events, telemetry
        self.sent = 0
        self.dropped = 0

    def send(self, data: bytes) -> bool:
        transport = self.writer.transport
        if transport is None or transport.is_closing():
            return False
        if transport.get_write_buffer_size() > MAX_BUFFERED_BYTES:
            self.dropped += 1
            return True
        transport.write(data)
        self.sent += 1
        return True


class TelemetryHub:
    """The ring the tick appends to, and the subscribers it is sent to."""

    def __init__(self) -> None:
        self.ring: collections.deque = collections.deque(maxlen=RING_ROWS)
        self.subscribers: dict[int, Subscriber] = {}
        self.last_row: TickRow | None = None
        self.job: int | None = None
        self.force_limit: float | None = None
        self.scores = EstimateScores()  # the running job's estimated tip errors
        self._phase: int | None = None
        self._timer = None
        self._loop = None

    def tap(self, job_id: int, force_limit: float | None = None):
        """``tap(put) -> record`` for :class:`rasidctl.runtime.job.RunHooks`:
        the recorder's ``put`` (or none) plus one append to the ring."""
        self.job = job_id
        self.force_limit = force_limit
        self._phase = None
        append = self.ring.append
        scores = self.scores = EstimateScores()  # the job's scored ticks: the estimated tip against the reference
        add_score = scores.add

        def wrap(put):
            def record(row: TickRow) -> None:
                if put is not None:
                    put(row)
                append(row)
                add_score(row)
            return record
        return wrap

    def start(self, loop) -> None:
        self._loop = loop
        self._timer = loop.call_later(FLUSH_PERIOD, self._flush)

    def close(self) -> None:
        if self._timer is not None:
            self._timer.cancel()

    def subscribe(self, key: int, writer, hz: int, events: bool, telemetry: bool) -> Subscriber:
        if key not in self.subscribers and len(self.subscribers) >= MAX_SUBSCRIBERS:
            raise rpc.RpcError(rpc.REFUSED, f"refused: {MAX_SUBSCRIBERS} subscribers already")
        sub = self.subscribers[key] = Subscriber(writer, 1000 // hz, events, telemetry)
        return sub

    def unsubscribe(self, key: int) -> None:
        self.subscribers.pop(key, None)

    def event(self, kind: str, data: dict) -> None:
        """An event to every subscriber that asked for events (outside the tick)."""
        if not self.subscribers:
            return
        message = rpc.notification("event", {"kind": kind, **data})
        for key, sub in list(self.subscribers.items()):
            if sub.events and not sub.send(message):
                self.subscribers.pop(key, None)

    def _flush(self) -> None:
        self._timer = self._loop.call_later(FLUSH_PERIOD, self._flush)
        self.flush()

    def flush(self) -> None:
        """Send what the ring holds now (the timer's work; and at a job's end, so
        that its last rows go out under its id)."""
        ring = self.ring
        if not ring:
            return
        rows = list(ring)
        ring.clear()
        self.last_row = rows[-1]
        for row in rows:
            if row.phase != self._phase:
                self._phase = row.phase
                self.event("phase", {"job": self.job, "phase": _PHASES[row.phase], "tick": row.tick})
        if not self.subscribers:
            return
        encoded: dict[int, bytes] = {}  # each row encoded once, whoever wants it
        for key, sub in list(self.subscribers.items()):
            if not sub.telemetry:
                continue
            every = sub.every
            for index, row in enumerate(rows):
                if row.tick % every:
                    continue
                data = encoded.get(index)
                if data is None:
                    data = encoded[index] = self._notification(row)
                if not sub.send(data):
                    self.subscribers.pop(key, None)
                    break

    def _notification(self, row: TickRow) -> bytes:
        """The telemetry notification of a row: the tick message with the job's id in front,
        formatted at once (:func:`rasidctl.runtime.channels.encode_tick`), byte for byte what
        ``rpc.notification`` makes of the message, in 13 µs against 22 µs here."""
        if type(self.job) is int:
            return (b'{"jsonrpc":"2.0","method":"telemetry","params":{"job":%d,' % self.job
                    + encode_tick(row, self.force_limit)[1:] + b'}\n')
        return rpc.notification("telemetry", {"job": self.job, **tick_message(row, self.force_limit)})

    def latest(self) -> dict | None:
        row = self.ring[-1] if self.ring else self.last_row
        return tick_message(row, self.force_limit) if row is not None else None

    def describe(self) -> list:
        return [{"telemetry_hz": 1000 // sub.every if sub.telemetry else None, "events": sub.events,
                 "sent": sub.sent, "dropped": sub.dropped} for sub in self.subscribers.values()]
