"""A hostile drive on a real pty: a plausible RASID drive unless a scenario says otherwise.

Built on :mod:`firmware_protocol` only (not on ``sim_device``): the drive side of
docs/protocol.md §8–9 — HELLO_ACK, SENSOR every tick after the session opens,
ENABLE / DISABLE / CLEAR_FAULT / ESTOP, scheduled SETPOINTs (at most 16 buffered,
at most 16 ticks ahead; the previous target is held otherwise), SETPOINT_VALID and
``sp_applied_tick`` / ``sp_for_tick``, FAULT frames before SENSOR, STATUS every
100 ticks, and a LIMIT fault outside the announced travel.  It latches no
WATCHDOG of its own: this shared 2-core machine now and then stalls the host
longer than 5 ticks, and no scenario here is about a late host.

Plant: the controller's own linear model (paper Eq. 4–5,
:func:`rasidctl.method.model.pendulum_state_space`), discretised by zero-order hold at
the PD rate ``T_pd`` = 100 µs, under the drive's PD (docs/protocol.md §9)::

    r_j = r_prev + (r_new − r_prev) j / N,   j = 1 … N = 10
    F_j = kp (r_j − x1q_j) + (kd / T_pd) (r_j − r_{j−1} − x1q_j + x1q_{j−1}),   |F_j| ≤ 100 N

``x1q`` is the encoder reading (1 µm); SENSOR(k) reports ``encoder = round(x1 / 1 µm)``,
``accel_raw = round(ẍ2 / (122 070 ng × g))`` (Eq. 5's output row for ẍ2 under
``F_1``, clipped at ±4 g), ``force_mn = F_1`` and ``force_mean_mn`` = the mean
of the sub-step forces over (k − 1, k], in mN.

Pacing: SENSOR(k + 1) leaves as soon as the host answered SENSOR(k) (a SETPOINT
with ``for_tick = k``) or 1 ms after SENSOR(k), whichever is first.

Hooks (run in the drive's thread): ``on_hello(drive, hello, ack)`` returns the
HELLO_ACK to send (modified or not), raw ``bytes`` or ``None``;
``before_tick(drive)`` may jump ``drive.tick``, :meth:`~HostileDrive.latch`,
:meth:`~HostileDrive.stall`, :meth:`~HostileDrive.skip`, set ``drive.silent``,
:meth:`~HostileDrive.close` or :meth:`~HostileDrive.withhold`;
``on_frames(drive, frames)`` gets the tick's messages (FAULTs, SENSOR, STATUS) and
returns what to send (messages and/or raw ``bytes``); ``on_command(drive, msg)``
returning ``False`` refuses a command (still recorded); ``write(drive, data)``
puts a tick's bytes on the pty (default: one write).
"""

from __future__ import annotations

import dataclasses
import json
import os
import select
import subprocess
import sys
import threading
import time
import traceback
import tty
from pathlib import Path
from typing import NamedTuple

import scipy.signal

from firmware_protocol import (ClearFault, Direction, Disable, DriveState, Enable, Estop, Fault,
                               FaultCode, FrameDecoder, FrameEncoder, Hello, HelloAck, Sensor,
                               SensorFlag, Setpoint, Status, tick_delta)
from rasidctl.config import load_config
from rasidctl.method.model import pendulum_state_space

INT32_MIN, INT32_MAX, U32 = -(2**31), 2**31 - 1, 0xFFFFFFFF
CAMPAIGN_CONFIG = Path(__file__).with_name("campaign_config.yaml")
#: Standard gravity, part of the definition of ``accel_ng_per_lsb`` [m/s²].
G = 9.80665
#: The drive's constants, as the daemon's defaults expect them (docs/protocol.md §11).
DEFAULT_ACK = HelloAck(
    version_major=1, version_minor=0, accepted=1, session=0, device_serial=13, device_name="HOSTILE",
    tick_rate_hz=1000, pd_rate_hz=10000, encoder_nm_per_count=1000, accel_ng_per_lsb=122070,
    accel_range_mg=4000, watchdog_ticks=5, force_limit_mn=100000, kp_n_per_m=150000.0,
    kd_ns_per_m=1200.0, travel_min_counts=-50000, travel_max_counts=150000, camera_rate_mhz=0,
    camera_delay_us=0)
#: Ticks of the drive's controlled stop (hold the position, then power off).
STOP_TICKS = 20
PACE = 0.001  # s, longest wait for the host's answer before the next tick
MAX_SCHEDULED = MAX_AHEAD = 16
ENABLED, DISABLED, FAULT, STOPPING = (int(s) for s in (DriveState.ENABLED, DriveState.DISABLED,
                                                       DriveState.FAULT, DriveState.STOPPING))


class LinearPlant:
    """Eq. 4–5 under the drive's 10 kHz PD; SI inside, device units out.

    Parameters
    ----------
    start_counts : int
        Initial base (and tip) position [encoder counts], at rest.
    """

    def __init__(self, start_counts: int = 0) -> None:
        cfg = load_config(CAMPAIGN_CONFIG)
        ss = pendulum_state_space(cfg.plant)
        self.n = int(round(cfg.rates.pd_hz / cfg.rates.control_hz))  # PD sub-steps per tick
        self.t_pd = 1.0 / cfg.rates.pd_hz
        ad, bd, *_ = scipy.signal.cont2discrete((ss.A, ss.B, ss.C, ss.D), self.t_pd, method="zoh")
        self.ad, self.bd = ad.tolist(), bd[:, 0].tolist()
        self.c_acc, self.d_acc = ss.C[1].tolist(), float(ss.D[1, 0])
        self.kp, self.kd_t = cfg.pd.kp, cfg.pd.kd / self.t_pd
        self.limit = cfg.actuator.force_limit
        self.res = 1e-6  # m per count
        self.lsb = 122070e-9 * G  # m/s² per LSB
        x = start_counts * self.res
        self.x = [x, x, 0.0, 0.0]
        self.r_end = self.x1q_prev = x
        self.mean = 0.0

    def tick(self, r_new: float | None, powered: bool) -> tuple:
        """One tick: sample at its start, then the N PD sub-steps.

        Returns
        -------
        (encoder counts, accel LSB, F_1 [mN], mean F over (k−1, k] [mN])
        """
        r_prev = self.r_end
        r_new = r_prev if r_new is None else r_new
        dr = (r_new - r_prev) / self.n
        self.r_end = r_new
        x, ad, bd, res = self.x, self.ad, self.bd, self.res
        out, total = None, 0.0
        for j in range(1, self.n + 1):
            x1q = round(x[0] / res) * res
            f = 0.0
            if powered:
                f = self.kp * (r_prev + j * dr - x1q) + self.kd_t * (dr - x1q + self.x1q_prev)
                f = min(max(f, -self.limit), self.limit)
            self.x1q_prev = x1q
            if out is None:
                acc = sum(c * v for c, v in zip(self.c_acc, x)) + self.d_acc * f
                counts = min(max(round(acc / self.lsb), -32768), 32767)
                out = (round(x[0] / res), counts, round(f * 1e3), round(self.mean * 1e3))
            total += f
            x = [sum(a * v for a, v in zip(row, x)) + b * f for row, b in zip(ad, bd)]
        self.x, self.mean = x, total / self.n
        return out


class Received(NamedTuple):
    """One frame the host sent: the drive's tick then, wall time, message."""

    tick: int
    t: float
    message: object


class HostileDrive:
    """A drive thread on a pty pair; see the module docstring for the hooks.

    Parameters
    ----------
    start_tick : int
        Wire tick of the first SENSOR frame (uint32, wraps).
    start_counts : int
        Initial encoder position [counts].
    boot_faults : int
        FaultFlag bits latched at power-up (the drive starts in FAULT).
    follow_setpoints : bool
        ``False``: the motor holds its enable position whatever the host commands.
    stream : bool
        ``False``: never a SENSOR frame, even after the handshake.
    on_hello, before_tick, on_frames, on_command, write : callable, optional
        The scenario's hooks (module docstring).

    Attributes
    ----------
    path : str
        The pty slave for ``--device``.
    tick, state, fault_flags : int
        Wire tick of the next SENSOR frame, DriveState, FaultFlag bits.
    run_tick : int or None
        Ticks since the first ENABLED SENSOR frame (that frame is 0); ``None`` before.
    received : list of Received
        Every frame the host sent, decoded, in order.
    sensors_sent : list of Sensor
        Every SENSOR frame sent, as sent (after ``on_frames``).
    cleared : list of int
        FaultFlag bits cleared by each CLEAR_FAULT.
    error : str or None
        Traceback of an exception in the drive's thread (a harness bug).
    """

    def __init__(self, start_tick: int = 1000, start_counts: int = 0, boot_faults: int = 0,
                 follow_setpoints: bool = True, stream: bool = True,
                 on_hello=None, before_tick=None, on_frames=None, on_command=None, write=None) -> None:
        self.ack = DEFAULT_ACK  # the drive's constants; ``on_hello`` may announce others
        self.tick = start_tick & U32
        self.plant = LinearPlant(start_counts)
        self.fault_flags, self.state = boot_faults, (FAULT if boot_faults else DISABLED)
        self.follow, self.stream = follow_setpoints, stream
        self.on_hello, self.before_tick, self.on_frames = on_hello, before_tick, on_frames
        self.on_command, self.writer = on_command, write
        self.decoder = FrameDecoder(direction=Direction.HOST_TO_DRIVE)
        self.encoder = FrameEncoder()
        self.master, slave = os.openpty()
        tty.setraw(slave)
        os.set_blocking(self.master, False)
        self.path = os.ttyname(slave)
        os.close(slave)  # the daemon must be the tty's only user (it refuses a busy device)
        self.session: int | None = None
        self.silent = self.closed = False
        self.n = 0  # ticks streamed since the session opened
        self.run_tick: int | None = None  # ticks since the first ENABLED tick
        self.received: list[Received] = []
        self.sensors_sent: list[Sensor] = []
        self.new_faults: list[Fault] = []
        self.cleared: list[int] = []
        self.scheduled: dict = {}
        self.sp = (0, 0, False)  # sp_applied_tick, sp_for_tick, valid
        self.stop_left = 0
        self.counters = dict(late=0, missed=0, rejected=0, faults=0, tx_dropped=0)
        self.error: str | None = None
        #: the longest wall-time pause between two streamed ticks that no scenario asked for [s]
        #: (this drive is a thread of the test process: a loaded machine pauses it)
        self.max_pause = 0.0
        self._last_streamed: float | None = None
        self._answered, self._next, self._halt = False, 0.0, False
        self._held, self._withhold_until = [], 0.0  # withheld output, until when
        self._thread = threading.Thread(target=self._run, name="hostile-drive", daemon=True)

    # ---------------------------------------------------------- lifecycle

    def __enter__(self) -> "HostileDrive":
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._halt = True
        self._thread.join(timeout=10)
        self.close()

    def close(self) -> None:
        """Close the drive's end of the pty (a hang-up for the host)."""
        if not self.closed:
            self.closed = True
            os.close(self.master)

    # ------------------------------------------------------- scenario API

    def latch(self, code: int, detail: str = "") -> None:
        """Latch fault ``code`` (FAULT frame this tick; ENABLED → STOPPING → FAULT)."""
        bit = 1 << (code - 1)
        if self.fault_flags & bit:
            return
        self.fault_flags |= bit
        self.counters["faults"] += 1
        self.new_faults.append(Fault(tick=self.tick, code=code, fault_flags=self.fault_flags,
                                     detail=(detail or FaultCode(code).name)[:32]))
        if self.state == ENABLED:
            self.state, self.stop_left = STOPPING, STOP_TICKS
        elif self.state == DISABLED:
            self.state = FAULT

    def stall(self, seconds: float, advance: int = 0) -> None:
        """No frames for ``seconds`` of wall time, then :meth:`skip` ``advance`` ticks."""
        time.sleep(seconds)
        self._last_streamed = None  # a pause the scenario asked for
        self.skip(advance)

    def skip(self, ticks: int) -> None:
        """Run ``ticks`` ticks whose frames are lost (the plant moves on)."""
        for _ in range(ticks):
            self._tick(hooks=False, emit=False)

    def withhold(self, seconds: float) -> None:
        """Keep ticking but hold the output back, then send it in one burst."""
        self._withhold_until = time.monotonic() + seconds

    def send_raw(self, data: bytes) -> None:
        """Write ``data`` to the host now (waits up to 0.1 s for room)."""
        deadline = time.monotonic() + 0.1
        view = memoryview(data)
        while view and not self.closed:
            try:
                view = view[os.write(self.master, view):]
            except BlockingIOError:
                if time.monotonic() > deadline:
                    self.counters["tx_dropped"] += 1
                    return
                select.select([], [self.master], [], 0.01)
            except OSError:
                return

    # ------------------------------------------------------------ queries

    def times(self, cls) -> list[float]:
        """Wall times at which the host's frames of class ``cls`` arrived."""
        return [r.t for r in self.received if isinstance(r.message, cls)]

    @property
    def reported_enabled(self) -> bool:
        return any(s.state == ENABLED for s in self.sensors_sent)

    # ------------------------------------------------------------ the thread

    def _run(self) -> None:
        try:
            while not self._halt and not self.closed:
                now = time.monotonic()
                streaming = self.session is not None and self.stream and not self.silent
                if not streaming:
                    self._last_streamed = None
                if streaming and (self._answered or now >= self._next):
                    self._tick()
                    continue
                wait = min(max(self._next - now, 0.0), 0.005) if streaming else 0.005
                if select.select([self.master], [], [], wait)[0] and not self.closed:
                    try:
                        data = os.read(self.master, 65536)
                    except OSError:  # EIO: nobody has the slave open (yet, or any more)
                        data = b""
                        time.sleep(0.002)
                    for frame in self.decoder.feed(data):
                        self._command(frame.message)
        except Exception:  # a harness bug: the test reports it
            self.error = traceback.format_exc()

    def _command(self, msg) -> None:
        self.received.append(Received(self.tick, time.monotonic(), msg))
        if isinstance(msg, Setpoint) and msg.for_tick == (self.tick - 1) & U32:
            self._answered = True
        if self.on_command is not None and self.on_command(self, msg) is False:
            return
        if isinstance(msg, Hello):
            ack = dataclasses.replace(self.ack, session=msg.session)
            reply = self.on_hello(self, msg, ack) if self.on_hello else ack
            if isinstance(reply, HelloAck):
                if reply.accepted == 1:
                    self.session = reply.session
                    if self.state == ENABLED:
                        self.state, self.stop_left = STOPPING, STOP_TICKS
                reply = self.encoder.encode(reply)
            if reply:
                self.send_raw(reply)
        elif isinstance(msg, Enable):
            if msg.session == self.session and self.state == DISABLED and not self.fault_flags:
                self.state, self.scheduled, self.sp = ENABLED, {}, (0, 0, False)
                self.plant.r_end = round(self.plant.x[0] / 1e-6) * 1e-6  # hold here: no jump
            elif self.state != ENABLED:
                self.counters["rejected"] += 1
        elif isinstance(msg, Estop):
            self.latch(int(FaultCode.ESTOP), "ESTOP received")
        elif isinstance(msg, Disable) and self.state == ENABLED:
            self.state, self.stop_left = STOPPING, STOP_TICKS
        elif isinstance(msg, ClearFault):
            if msg.session == self.session and self.state == FAULT:
                self.cleared.append(self.fault_flags)
                self.fault_flags, self.state = 0, DISABLED
        elif isinstance(msg, Setpoint):
            self._setpoint(msg)

    def _setpoint(self, msg: Setpoint) -> None:
        now = self.tick  # the next tick to run
        age = tick_delta(now, msg.for_tick)
        if self.state != ENABLED or age < 0:
            self.counters["rejected"] += 1
        elif age > self.ack.watchdog_ticks or tick_delta(msg.apply_tick or now, now) < 0:
            self.counters["late"] += 1
        elif tick_delta(msg.apply_tick or now, now) > MAX_AHEAD or (
                len(self.scheduled) >= MAX_SCHEDULED and msg.apply_tick not in self.scheduled):
            self.counters["rejected"] += 1
        else:
            self.scheduled[msg.apply_tick or now] = (msg.for_tick, msg.position_counts)

    def _tick(self, hooks: bool = True, emit: bool = True) -> None:
        if self.state == ENABLED and self.run_tick is None:
            self.run_tick = 0
        if hooks and self.before_tick is not None:
            self.before_tick(self)
            if self.closed or self.silent:
                return
        k = self.tick
        flags, r_new = 0, None
        if self.state == ENABLED:
            sp = self.scheduled.pop(k, None)
            for stale in [t for t in self.scheduled if tick_delta(t, k) < 0]:
                del self.scheduled[stale]
                self.counters["late"] += 1
            if sp is not None:
                self.sp = (k, sp[0], True)
                r_new = sp[1] * 1e-6 if self.follow else None
            else:
                flags |= int(SensorFlag.SETPOINT_MISSED)
                self.counters["missed"] += 1
        elif self.state == STOPPING:
            self.stop_left -= 1
            if self.stop_left <= 0:
                self.state = FAULT if self.fault_flags else DISABLED
        powered = self.state in (ENABLED, STOPPING)
        counts, accel, f1, fmean = self.plant.tick(r_new, powered)
        if not DEFAULT_ACK.travel_min_counts <= counts <= DEFAULT_ACK.travel_max_counts:
            self.latch(int(FaultCode.LIMIT), f"encoder {counts} outside travel")
        applied, for_tick, valid = self.sp
        flags |= int(SensorFlag.SETPOINT_VALID) if valid else 0
        if abs(f1) >= 1000 * self.plant.limit:
            flags |= int(SensorFlag.FORCE_SATURATED)
        sensor = Sensor(tick=k, encoder_counts=counts, accel_raw=accel, state=self.state, flags=flags,
                        fault_flags=self.fault_flags, sp_applied_tick=applied, sp_for_tick=for_tick,
                        force_mn=f1, force_mean_mn=fmean)
        frames = self.new_faults + [sensor]
        self.new_faults = []
        if self.n % 100 == 0:
            frames.append(self.status())
        if emit and hooks and self.on_frames is not None:
            frames = self.on_frames(self, frames)  # tick and run_tick are still this tick's
        self.tick, self.n = (k + 1) & U32, self.n + 1
        if self.run_tick is not None:
            self.run_tick += 1
        now = time.monotonic()
        self._answered, self._next = False, now + PACE
        if not emit:
            return
        if self._last_streamed is not None:
            self.max_pause = max(self.max_pause, now - self._last_streamed)
        self._last_streamed = now
        self.sensors_sent.extend(f for f in frames if isinstance(f, Sensor))
        data = b"".join(f if isinstance(f, (bytes, bytearray)) else self.encoder.encode(f) for f in frames)
        if time.monotonic() < self._withhold_until:
            self._held.append(data)
            return
        data, self._held = b"".join(self._held) + data, []
        if self.writer is not None:
            self.writer(self, data)
        else:
            self.send_raw(data)

    def status(self, faults_bias: int = 0) -> Status:
        """STATUS of now (the drive's receive statistics and counters)."""
        st, c = self.decoder.stats(), self.counters
        return Status(tick=self.tick, rx_frames=st.frames, rx_bytes_invalid=st.bytes_invalid,
                      rx_crc_errors=st.crc_errors, rx_unknown_types=st.unknown_types,
                      rx_seq_gaps=st.seq_gaps, late_setpoints=c["late"] & U32,
                      missed_setpoints=c["missed"] & U32, watchdog_trips=0,
                      rejected_commands=c["rejected"] & 0xFFFF,
                      faults_total=(c["faults"] + faults_bias) & 0xFFFF)


def trickle(drive: HostileDrive, data: bytes, span: float = 0.0008) -> None:
    """``write`` hook: one byte per ``write`` call, spread over ``span`` seconds."""
    t0, dt = time.perf_counter(), span / max(len(data), 1)
    for i in range(len(data)):
        drive.send_raw(data[i:i + 1])
        while time.perf_counter() < t0 + (i + 1) * dt:
            pass


class DaemonRun(NamedTuple):
    """Outcome of one ``rasidctl run`` against a drive."""

    code: int | None  # None: it hung (killed after the timeout)
    stdout: str
    stderr: str
    summary: dict | None  # the JSON summary if stdout was exactly one JSON object
    record: Path
    seconds: float


def run_daemon(drive: HostileDrive, tmp_path: Path, *extra: str, timeout: float = 30.0) -> DaemonRun:
    """``python -m rasidctl run --device <pty> --json --record …`` against ``drive``.

    The 5 mm, one-cycle move of the campaign unless ``extra`` says otherwise.
    """
    record = Path(tmp_path) / "run.csv"
    args = [sys.executable, "-m", "rasidctl", "run", "--device", drive.path, "--config",
            str(CAMPAIGN_CONFIG), "--json", "--record", str(record), "--trajectory", "5mm",
            "--cycles", "1", *extra]
    t0 = time.monotonic()
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            stdin=subprocess.DEVNULL)
    try:
        out, err = proc.communicate(timeout=timeout)
        code = proc.returncode
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        code = None
    try:
        summary = json.loads(out)  # exactly one JSON document, or ValueError
    except ValueError:
        summary = None
    summary = summary if isinstance(summary, dict) else None
    return DaemonRun(code, out, err, summary, record, time.monotonic() - t0)
