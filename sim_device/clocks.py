"""Clocks: who decides when the next device tick runs.

Both clocks run the same :class:`sim_device.drive.Drive`; they differ only in
pacing.

Realtime (``--clock realtime``)
-------------------------------
Tick ``n`` starts at the absolute deadline ``t0 + n T`` on
``time.perf_counter``: the loop sleeps (``select`` on the pty, so host
bytes are read and decoded while waiting) until ``spin`` (200 us) before
the deadline and then spins. Frames leave through the latency pipe at their
release times. Host frames that arrived before a tick start (plus
``rx_latency``) are handed to the drive at that tick.

Freeze policy: a tick that starts more than ``freeze_threshold`` (2 ms)
after its deadline is an *emulator freeze* (the VM stops both CPUs for tens
of ms now and then). The drive does not replay the missed ticks in a burst:
it re-anchors ``t0`` so that emulated time simply pauses -- the plant, the
tick counter and the latency pipe all stand still during the freeze -- counts
the freeze and its length, and restarts the watchdog count
(:meth:`Drive.note_freeze`), because a pause of the emulator is not the
host's fault. Lateness below the threshold is caught up tick by tick
(at most ~2 ticks back to back) and recorded in a 1-us histogram; the exit
report has p50/p99/max, ticks late by more than one period and freezes.

Lockstep (``--clock lockstep``)
-------------------------------
Deterministic for CI. Ticks start when the first HELLO is accepted (tick
``start_tick``, run index 0); before that the drive just answers HELLOs.
After tick ``n`` the drive releases the frames due (latency = whole ticks,
``round(latency * tick_rate)``, no jitter) and then waits for the host:

* if no new intact SENSOR was released in this tick (the first ``d`` ticks,
  a dropped or corrupted SENSOR, a stall), it advances at once and hands
  the drive no host frames (an injected stall first waits its length in
  wall time, so host-side wall-clock timeouts see it);
* else it advances on the first *advancing* host frame: a SETPOINT whose
  ``for_tick`` equals the newest SENSOR tick released in this tick, any
  other command (HELLO, ENABLE, DISABLE, CLEAR_FAULT, ESTOP), or any frame
  at all while the drive is not ENABLED -- but never a HELLO repeating the
  open session while not ENABLED, a handshake retry whose timing is the
  wall clock's (:mod:`sim_device.hostqueue`). The next tick gets the frames
  up to and including that one, in order; later frames wait for the next
  decision.
* or after ``lockstep_timeout`` of wall time with no advancing frame; then
  every frame received so far is handed over.

With host -> drive faults (``dir=rx``) the decision is made on the frames
the host *sent* and the drive gets the frames that survived
(:mod:`sim_device.hostqueue`): a SETPOINT the injector dropped or corrupted
is the host's answer all the same, so the tick advances at once and the
drive counts the loss, instead of waiting out the timeout.

Which frames a tick sees thus depends only on the order of the host's
frames, not on how the bytes were chunked or scheduled, so a host that
answers every SENSOR (within the timeout) gets identical ground truth on
every run with the same seed.

After the host (both clocks)
----------------------------
When the host closes the pty, a scripted disconnect fires or a signal
comes while the drive is powered, :meth:`Runner._finish` keeps ticking
(realtime: paced; lockstep: free-running) until the drive's safe stop is
over, ``clock.linger`` more, at most :data:`FINISH_MAX` s.
"""

from __future__ import annotations

import gc
import math
import random
import time
from collections import deque

from firmware_protocol import Direction, DriveState, FaultCode, FrameDecoder, Sensor

from .config import SimConfig
from .drive import Drive
from .errors import HostDisconnected
from .faults import FaultInjector
from .hostqueue import make_host_queue
from .latency import TxPipe
from .link import FrameWriter, NullLink

__all__ = ["Runner", "RealtimeRunner", "LockstepRunner", "make_runner", "LatencyStats"]

ENABLED = int(DriveState.ENABLED)


#: Longest run after the host is gone or a signal came [s of emulated time]
#: (the stop itself is bounded far below: docs/emulator.md §2 "Safe stop").
FINISH_MAX = 10.0


class ScriptedDisconnect(Exception):
    """Internal: a ``disconnect:at=`` fault fired."""


class LatencyStats:
    """Tick-start lateness histogram (1 us bins up to 100 ms)."""

    BINS = 100_000

    def __init__(self) -> None:
        self.hist = [0] * (self.BINS + 1)
        self.count = 0
        self.max_us = 0.0
        self.late_ticks = 0      # later than one period
        self.freezes = 0
        self.frozen_s = 0.0
        self.max_freeze_s = 0.0

    def record(self, late_s: float, period: float) -> None:
        us = late_s * 1e6
        i = int(us) if us > 0 else 0
        self.hist[i if i < self.BINS else self.BINS] += 1
        self.count += 1
        if us > self.max_us:
            self.max_us = us
        if late_s > period:
            self.late_ticks += 1

    def freeze(self, late_s: float) -> None:
        self.freezes += 1
        self.frozen_s += late_s
        if late_s > self.max_freeze_s:
            self.max_freeze_s = late_s

    def percentile(self, q: float) -> float:
        """Lateness percentile [us] (bin lower edge)."""
        if not self.count:
            return 0.0
        target = q / 100.0 * self.count
        acc = 0
        for i, c in enumerate(self.hist):
            acc += c
            if acc >= target:
                return float(i)
        return float(self.BINS)

    def summary(self) -> dict:
        return {"ticks": self.count, "p50_us": self.percentile(50),
                "p99_us": self.percentile(99), "p999_us": self.percentile(99.9),
                "max_us": round(self.max_us, 1), "late_ticks": self.late_ticks,
                "freezes": self.freezes, "frozen_ms": round(self.frozen_s * 1e3, 3),
                "max_freeze_ms": round(self.max_freeze_s * 1e3, 3)}


class Runner:
    """What both clocks share: drive, decoder, framing, faults, pipe, truth.

    Parameters
    ----------
    cfg : SimConfig
    link : PtyLink or compatible
        ``read()``, ``write()``, ``flush()``, ``wait_readable(timeout)``.
    truth : TruthWriter, optional
    """

    mode = "?"

    def __init__(self, cfg: SimConfig, link, truth=None) -> None:
        self.cfg = cfg
        master = random.Random(cfg.seed)
        self.drive = Drive(cfg, rng=random.Random(master.getrandbits(64)),
                           status_source=self._rx_counters)
        self.decoder = FrameDecoder(direction=Direction.HOST_TO_DRIVE)
        self.writer = FrameWriter()
        self.rate = cfg.drive.tick_rate
        self.period = 1.0 / self.rate
        self.injector = FaultInjector(cfg.faults, self.rate,
                                      random.Random(master.getrandbits(64)))
        if self.injector.nodetect_specs:
            self.drive.nodetect = self.injector.nodetect
        self.pipe = self._make_pipe(random.Random(master.getrandbits(64)))
        self.link = link
        self.truth = truth
        self.out: list = []
        self.stop_requested = False
        self.abort = False        # a second signal: exit without finishing the stop
        self.exit_reason = ""
        self.finish: dict | None = None   # the run after the host or the signal (exit report)
        self.orphan = False       # the host is gone: frames are not even framed
        self.ignored_bytes = 0    # host bytes read and ignored while finishing after a signal
        self.t0 = 0.0             # realtime: wall time of run tick 0 (re-anchored on freezes)
        self.stall_end: int | None = None
        self.stall_ticks = 0
        self.stall_wall = 0.0   # lockstep: wall time a stall that just began still takes [s]
        self.pause_end: int | None = None  # lockstep hostpause: host frames held until this run tick
        self.pause_ticks = 0
        self.lateness = LatencyStats()
        self.lockstep_timeouts = 0
        self.t_start = time.perf_counter()
        self.cpu_start = time.process_time()

    def _make_pipe(self, rng: random.Random) -> TxPipe:
        u = self.cfg.usb
        return TxPipe(u.latency * self.rate, u.jitter * self.rate, u.jitter_dist, rng)

    def _rx_counters(self) -> tuple:
        d = self.decoder
        return (d.frames, d.bytes_invalid, d.crc_errors, d.unknown_types, d.sequence.gaps)

    # -- receive ---------------------------------------------------------

    def _decode(self, data: bytes) -> list:
        inj = self.injector
        if inj.rx_active:
            data = inj.apply_rx_bytes(data, self.drive.n)
        frames = self.decoder.feed(data)
        if inj.rx_active and frames:
            frames = inj.apply_rx_frames(frames, self.drive.n)
        return frames

    def _deliver(self, msg) -> None:
        """Hand one host message to the drive; send a HELLO_ACK at once."""
        ack = self.drive.receive(msg)
        if ack is not None:
            if ack.accepted:
                self.decoder.sequence.reset()
                self.injector.start_session(self.drive.n)
            self._push(type(ack), ack.wire_values(), self.drive.n, immediate=True)

    # -- transmit --------------------------------------------------------

    def _push(self, cls, values, now: float, immediate: bool = False) -> None:
        frame = self.writer.encode(cls, values)
        st = values[0] if cls is Sensor else None
        inj = self.injector
        if inj.tx_active:
            for data, extra, intact in inj.apply_tx(cls.NAME, frame, self.drive.n):
                self.pipe.push(now, data, cls.NAME, st, intact, extra, immediate)
        else:
            self.pipe.push(now, frame, cls.NAME, st, True, 0, immediate)

    def _release(self, now: float) -> list:
        """Write every frame due at virtual time ``now``; return the entries."""
        due = self.pipe.due(now)
        if due:
            write = self.link.write
            for entry in due:
                write(entry[2])
        return due

    # -- one tick ------------------------------------------------------------

    def _run_tick(self) -> None:
        drive = self.drive
        n = drive.n
        inj = self.injector
        if inj.events and inj.session_n is not None:
            for ev in inj.due_events(n):
                if ev.kind == "stall":
                    self.stall_end = n + max(1, inj.ticks(ev.ms / 1000.0))
                    self.stall_wall = ev.ms / 1000.0
                    drive.suspended = True
                    inj._count("stalls")
                elif ev.kind == "hostpause":
                    self.pause_end = n + max(1, inj.ticks(ev.ms / 1000.0))
                    inj._count("hostpauses")
                elif ev.kind == "disconnect":
                    inj._count("disconnect")
                    raise ScriptedDisconnect()
                elif ev.kind == "fault":
                    inj._count(f"fault_{FaultCode(ev.code).name}")
                    drive.inject_fault(ev.code)
        if self.stall_end is not None:
            if n >= self.stall_end:
                self.stall_end = None
                drive.suspended = False
                drive.end_stall()
            else:
                self.stall_ticks += 1
        out = self.out
        drive.tick(out)
        if self.truth is not None:
            self.truth.write(drive.row)
        if out:
            if not self.orphan:
                push = self._push
                for cls, values in out:
                    push(cls, values, n)
            out.clear()

    # -- lifecycle -------------------------------------------------------------

    def run(self) -> str:
        """Run until stopped, then let a powered drive finish its safe stop;
        return the exit reason."""
        gc.collect()
        gc.freeze()
        gc.disable()
        try:
            try:
                self._loop()
                self.exit_reason = self.exit_reason or "signal"
                if self.drive.powered and not self.abort:
                    self.drive.shutdown()      # SIGTERM / SIGINT: the drive powers down
                    self._finish()
            except HostDisconnected:
                self.exit_reason = "host disconnect"
                self._host_gone()
            except ScriptedDisconnect:
                self.exit_reason = "scripted disconnect"
                self._host_gone()
        finally:
            gc.enable()
        return self.exit_reason

    def request_stop(self, reason: str) -> None:
        """A signal: the first ends the run (a powered drive first completes its
        safe stop), a second one ends the stop too."""
        if self.stop_requested:
            self.abort = True
        else:
            self.stop_requested = True
            self.exit_reason = reason

    def _host_gone(self) -> None:
        """The host closed the pty, or a scripted disconnect closed it for the host:
        close the pty, and let a powered drive finish its stop on its own."""
        self._orphan()
        if self.drive.powered and not self.abort:
            self.drive.host_gone()
            self._finish()

    def _orphan(self) -> None:
        """No host any more: close the pty, frames go nowhere."""
        self.link.close()
        self.link = NullLink(self.link)
        self.orphan = True

    def _finish(self) -> None:
        """Keep ticking without the host until the drive is off and at rest.

        Realtime: paced as before; lockstep: free-running (nobody to wait
        for). Host frames are read and ignored (the drive obeys nobody now);
        drive frames still go out while the pty is open (SIGTERM with a host
        attached). Ends ``clock.linger``
        after the drive powered off (the truth file shows what the base does
        then), or after :data:`FINISH_MAX` s of emulated time at most.
        """
        drive = self.drive
        rate = self.rate
        start = drive.n
        limit = start + int(FINISH_MAX * rate)
        linger = int(round(self.cfg.clock.linger * rate))
        off_at = None
        self.finish = {"cause": self.exit_reason, "start_tick": drive.tick_no, "ticks": 0,
                       "complete": False}
        realtime = self.mode == "realtime"
        T = self.period
        clock = time.perf_counter
        threshold = self.cfg.clock.freeze_threshold
        self.stall_wall = 0.0
        while not self.abort:
            if off_at is None and not drive.powered:
                off_at = drive.n
            if off_at is not None and drive.n >= off_at + linger:
                self.finish["complete"] = True
                break
            if drive.n >= limit:
                break
            if realtime:
                deadline = self.t0 + drive.n * T
                now = clock()
                if now < deadline:
                    time.sleep(deadline - now)
                elif now - deadline > threshold:
                    self.t0 += now - deadline      # a freeze: emulated time pauses
                    self.lateness.freeze(now - deadline)
            try:
                self._run_tick()
            except ScriptedDisconnect:              # during a stop after a signal
                self._orphan()
            try:
                self._release((clock() - self.t0) / T if realtime else drive.n - 0.5)
                self.link.flush()
                if not self.orphan:
                    self.ignored_bytes += len(self.link.read())   # drained, not obeyed
            except HostDisconnected:
                self._orphan()
            if drive.n % 1000 == 0:
                gc.collect(1)
        self.finish["ticks"] = drive.n - start
        self.finish["state"] = DriveState(drive.state).name
        self.finish["ignored_host_bytes"] = self.ignored_bytes

    def _loop(self) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def report(self) -> dict:
        """Exit statistics (one JSON line on stderr)."""
        wall = time.perf_counter() - self.t_start
        cpu = time.process_time() - self.cpu_start
        rep = {"event": "rasid-sim exit", "reason": self.exit_reason, "clock": self.mode,
               "wall_s": round(wall, 3), "cpu_s": round(cpu, 3),
               "cpu_share": round(cpu / wall, 4) if wall > 0 else 0.0}
        rep["profile"] = self.drive.profile_report()
        rep.update(self.drive.counters())
        if self.mode == "realtime":
            rep["lateness"] = self.lateness.summary()
        else:
            rep["lockstep_timeouts"] = self.lockstep_timeouts
        rep["stall_ticks"] = self.stall_ticks
        rep["host_pause_ticks"] = self.pause_ticks
        rep["rx"] = self.decoder.stats().as_dict()
        rep["tx_frames"] = self.writer.frames_out
        rep["tx_bytes"] = getattr(self.link, "bytes_out", 0)
        rep["tx_dropped_bytes"] = getattr(self.link, "bytes_dropped", 0)
        rep["injected"] = dict(sorted(self.injector.counts.items()))
        if self.drive.stop.record:
            rep["safe_stop"] = {k: (round(v, 9) if isinstance(v, float) else v)
                                for k, v in self.drive.stop.record.items()}
        if self.finish is not None:
            rep["finish"] = self.finish
        rep["truth_rows"] = self.truth.rows if self.truth is not None else 0
        return rep


class RealtimeRunner(Runner):
    """Wall-clock pacing with absolute deadlines (see module docstring)."""

    mode = "realtime"

    def _loop(self) -> None:
        cfg = self.cfg.clock
        T = self.period
        spin = cfg.spin
        threshold = cfg.freeze_threshold
        rx_latency = self.cfg.usb.rx_latency
        link = self.link
        drive = self.drive
        pipe = self.pipe
        lat = self.lateness
        clock = time.perf_counter
        rxq: deque = deque()
        t0 = self.t0 = clock()
        self.t_start = t0

        def read(now):
            data = link.read()
            if data:
                for fr in self._decode(data):
                    rxq.append((now, fr.message))

        while not self.stop_requested:
            deadline = t0 + drive.n * T
            while True:
                now = clock()
                rel = pipe.next_release()
                rel_wall = t0 + rel * T if rel is not None else math.inf
                if rel_wall <= now:
                    self._release((now - t0) / T)
                    continue
                if now >= deadline:
                    break
                if rel_wall < deadline:
                    if link.wait_readable(rel_wall - now):
                        read(clock())
                    continue
                nap = deadline - now - spin
                if nap > 0:
                    if link.wait_readable(nap):
                        read(clock())
                    continue
                while clock() < deadline:
                    pass
                break
            now = clock()
            late = now - deadline
            if late > threshold:
                t0 += late
                self.t0 = t0
                lat.freeze(late)
                drive.note_freeze()
            else:
                lat.record(late, T)
            read(now)
            if rxq and not drive.suspended:
                limit = now - rx_latency
                while rxq and rxq[0][0] <= limit:
                    self._deliver(rxq.popleft()[1])
            self._run_tick()
            self._release((clock() - t0) / T)
            link.flush()
            if drive.n % 1000 == 0:
                gc.collect(1)


class LockstepRunner(Runner):
    """Deterministic pacing by the host's answers (see module docstring)."""

    mode = "lockstep"

    def _make_pipe(self, rng: random.Random) -> TxPipe:
        return TxPipe(float(self.cfg.latency_ticks), 0.0, "uniform", rng)

    def _loop(self) -> None:
        timeout = self.cfg.clock.lockstep_timeout
        link = self.link
        drive = self.drive
        queue = make_host_queue(self)
        clock = time.monotonic

        def fill(wait: float) -> None:
            if link.wait_readable(wait):
                data = link.read()
                if data:
                    queue.feed(data)

        # before the session: answer HELLOs, obey DISABLE/ESTOP; no ticks
        while not drive.session_open:
            if self.stop_requested:
                return
            if not queue:
                fill(0.1)
                continue
            frame = queue.pop()
            if frame is not None:
                self._deliver(frame.message)
                self._release(drive.n)
        consume: list = []
        while not self.stop_requested:
            for fr in consume:
                self._deliver(fr.message)
            self._run_tick()
            n = drive.n - 1
            awaited = None
            for entry in self._release(n + 0.5):
                if entry[4] is not None and entry[5]:
                    st = entry[4]
                    if awaited is None or ((st - awaited) & 0xFFFFFFFF) < 0x80000000:
                        awaited = st
            link.flush()
            if n % 1000 == 999:
                gc.collect(1)
            if self.stall_wall:
                # a stall also takes wall time in lockstep, so a host's
                # wall-clock link timeout sees it; host bytes are only queued
                t_end = clock() + self.stall_wall
                self.stall_wall = 0.0
                while not self.stop_requested and clock() < t_end:
                    fill(t_end - clock())
            if self.pause_end is not None:
                if n + 1 < self.pause_end:
                    # the host's frames are held (queued, not handed over): the drive
                    # ticks on, paced at its rate so the host sees a 1 kHz stream
                    self.pause_ticks += 1
                    consume = []
                    pace = clock() + 1.0 / self.cfg.drive.tick_rate
                    while not self.stop_requested and clock() < pace:
                        fill(max(0.0, pace - clock()))
                    continue
                self.pause_end = None  # over: this tick waits for the answer as usual, and the
                # next one gets every held frame up to it, in order
            if awaited is None or drive.suspended:
                consume = []
                continue
            deadline = clock() + timeout
            while True:
                taken = queue.take_advancing(awaited, drive.state == ENABLED, drive.session)
                if taken is not None:
                    consume = taken
                    break
                remaining = deadline - clock()
                if remaining <= 0:
                    consume = queue.take_all()
                    self.lockstep_timeouts += 1
                    break
                if self.stop_requested:
                    return
                fill(min(remaining, 0.1))      # a signal is seen within 0.1 s


def make_runner(cfg: SimConfig, link, truth=None) -> Runner:
    """The runner for ``cfg.clock.mode``."""
    cls = LockstepRunner if cfg.clock.mode == "lockstep" else RealtimeRunner
    return cls(cfg, link, truth)
