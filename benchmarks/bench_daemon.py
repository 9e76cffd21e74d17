#!/usr/bin/env python3
"""``rasidctl run`` (the 1 kHz controller daemon): tick cost, reply latency, missed ticks.

1. **Tick compute cost** -- the pure per-tick work of
   :class:`rasidctl.runtime.loop.ControlLoop` for one SENSOR frame,
   ``_fuse_sensor`` + ``_control`` (estimator step, PD-loop prediction over
   the loop delay, control law, Eq. 13, SETPOINT build + encode + "send"),
   in-process, no I/O.  The SENSOR/CAMERA/STATUS frames are model-consistent:
   they come from the emulator's own pure drive (:class:`sim_device.drive.Drive`,
   true plant, 10 kHz PD, sensor noise) in closed loop with the loop's
   setpoints (zero transport latency), framed and decoded with
   ``firmware_protocol`` outside the timed region.  The fake link encodes each
   SETPOINT with :class:`firmware_protocol.FrameEncoder` and discards the
   bytes.  The recorded inputs are then replayed through each stage alone
   (estimator, PD prediction, law, SETPOINT encode) so the table shows where
   the time goes.  Baseline in the same run: filterpy 2.0.0 ``KalmanFilter``
   predict + update (dim_x=4, dim_z=2) plus a numpy dot-product law per tick,
   on the same measurements.  gc is frozen and disabled while timing, as in
   the daemon (which collects generation 0 once a second, as here).
2. **Reply latency seen by the drive** -- this process plays the drive on a
   pty master (both ends raw): :class:`sim_device.drive.Drive` ticked at
   1 kHz on absolute deadlines (select until ``--spin`` before the deadline,
   then spin; a wake-up more than 2 ms late re-anchors the clock, as
   ``rasid-sim`` does), every tick's frames written in one ``write``, no USB
   latency model.  Latency = from just before ``write(SENSOR(k))`` to the
   read that completes ``SETPOINT(for_tick=k)``.  Hosts, one after the other:

   * **echo** -- a subprocess (this script, ``--role echo``) that opens the
     pty slave, reads with asyncio ``add_reader`` + ``FrameDecoder`` and
     answers every SENSOR at once with a constant SETPOINT (only
     ``for_tick`` varies) from ``FrameEncoder``; no estimator, no control.
     The drive is enabled by this process.
   * **daemon** -- the real ``python -m rasidctl run --device <pty slave>
     --json``: handshake (HELLO → ``answer_hello`` via the drive),
     constants check, ENABLE, settle, trajectory (enough cycles of 55 mm to
     outlast the window), then SIGINT → controlled stop → DISABLE.

   The window starts ``--warmup`` s after the drive is ENABLED and lasts
   ``--seconds`` of drive ticks.
3. **Missed ticks** -- over the same windows: SENSOR ticks whose SETPOINT did
   not come back before the next SENSOR was written (late) or at all (never),
   per minute, daemon / echo.  The drive's own count of ticks without a new
   setpoint (``SETPOINT_MISSED``) is shown beside it.  The drive's watchdog is
   raised to ``--watchdog-ticks`` so a VM freeze does not end the run; runs of
   consecutive misses that would have tripped a 5- or 20-tick watchdog are
   counted instead.

Machine noise is reported alongside: how late the drive side's own 1 kHz
writer woke and wrote (p50/p99/max), its freezes, and how busy all CPUs were
(``/proc/stat``, including steal) during each window.  The two hosts run one
after the other, so a change in the machine's load between them shows up in
the ratios.

Run::

    python benchmarks/bench_daemon.py              # ~1 min
    python benchmarks/bench_daemon.py --seconds 5  # quick, noisier

Not a test: nothing here asserts on time.  Prints markdown to stdout.
"""

from __future__ import annotations

import argparse
import asyncio
import gc
import json
import math
import os
import platform
import select
import signal
import subprocess
import sys
import tempfile
import termios
import time
import tty
from pathlib import Path

try:
    import firmware_protocol  # noqa: F401  (installed?)
except ImportError:  # run from a checkout without `pip install -e .`
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from firmware_protocol import (
    Camera,
    Direction,
    DriveState,
    Enable,
    FrameDecoder,
    FrameEncoder,
    Sensor,
    Setpoint,
    Status,
    make_hello,
)

ENABLED = int(DriveState.ENABLED)
SESSION = 0x5EED0001
CHILDREN: list = []  # subprocesses to clean up on any exit


# ----------------------------------------------------------------------------- helpers


def pct(values, q: float) -> float:
    """Percentile ``q`` (0..100) by nearest rank on a sorted copy; nan if empty."""
    if not values:
        return math.nan
    s = sorted(values)
    return s[min(len(s) - 1, max(0, math.ceil(q / 100.0 * len(s)) - 1))]


def fmt(v, digits: int = 1) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "–"
    return f"{v:.{digits}f}"


def table(header: list[str], rows: list[list], align: str | None = None) -> str:
    align = align or "l" + "r" * (len(header) - 1)
    lines = ["| " + " | ".join(header) + " |",
             "|" + "|".join(":---" if a == "l" else "---:" for a in align) + "|"]
    for row in rows:
        lines.append("| " + " | ".join(str(c) for c in row) + " |")
    return "\n".join(lines)


def raw_tty(fd: int) -> None:
    """Raw mode, no echo, no signals (as sim_device's PtyLink does for its slave)."""
    tty.setraw(fd, termios.TCSANOW)
    attrs = termios.tcgetattr(fd)
    attrs[3] &= ~(termios.ECHO | termios.ECHONL | termios.ICANON | termios.ISIG | termios.IEXTEN)
    termios.tcsetattr(fd, termios.TCSANOW, attrs)


def cpu_seconds(pid: int) -> float | None:
    """utime + stime of a process from /proc (None if gone)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return None


def machine_cpu() -> tuple[int, int, int] | None:
    """(busy, steal, total) jiffies of all CPUs from /proc/stat."""
    try:
        with open("/proc/stat") as f:
            v = [int(x) for x in f.readline().split()[1:]]
    except (OSError, ValueError):
        return None
    idle = v[3] + (v[4] if len(v) > 4 else 0)
    steal = v[7] if len(v) > 7 else 0
    total = sum(v[:8])
    return total - idle - steal, steal, total


def make_drive(watchdog_ticks: int | None = None):
    from sim_device.config import load_config as sim_config
    from sim_device.config import with_changes
    from sim_device.drive import Drive

    cfg = sim_config()
    if watchdog_ticks is not None:
        cfg = with_changes(cfg, drive={"watchdog_ticks": watchdog_ticks})
    return Drive(cfg)


def stop_children() -> None:
    for proc in CHILDREN:
        if proc.poll() is None:
            try:
                proc.terminate()
                proc.wait(2.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(2.0)
            except OSError:
                pass
    CHILDREN.clear()


# =========================================================================== 1. compute


class FakeLink:
    """Stands in for SerialLink: encodes the frame and throws the bytes away."""

    def __init__(self) -> None:
        self.encoder = FrameEncoder()
        self.last = None

    def send(self, message) -> bool:
        self.encoder.encode(message)
        self.last = message  # the closed loop hands it to the drive (untimed, outside)
        return True

    def stats(self) -> dict:
        return {}


def _control_loop(config, controller: str, cycles: int, units, link):
    from rasidctl.estimator import build_estimator
    from rasidctl.laws import build_law
    from rasidctl.runtime.loop import ControlLoop
    from rasidctl.trajectory import resolve

    law = build_law(config, controller, resolve("55mm", config, cycles=cycles))
    return ControlLoop(config, law, build_estimator(config), units, link)


def cycles_for(config, seconds: float) -> int:
    """Cycles of the 55 mm preset that outlast ``seconds`` of trajectory."""
    from rasidctl.trajectory import resolve

    one = resolve("55mm", config, cycles=1).duration
    two = resolve("55mm", config, cycles=2).duration
    return max(1, math.ceil((seconds - one) / (two - one)) + 2)


def bench_compute(args) -> str:
    import numpy as np
    from filterpy.kalman import KalmanFilter

    from rasidctl.config import load_config
    from rasidctl.design import design_vsc, lqr_gain
    from rasidctl.estimator import build_estimator
    from rasidctl.laws import build_law
    from rasidctl.runtime.units import DeviceUnits
    from rasidctl.trajectory import resolve
    from sim_device.link import FrameWriter

    config = load_config()
    n = args.ticks
    cycles = cycles_for(config, n / config.rates.control_hz)
    clock = time.perf_counter_ns

    # ---- pass 1: the full tick, closed loop on the emulator's drive ------------------
    drive = make_drive()
    ack = drive.receive(make_hello(session=SESSION))  # answer_hello(hello, drive.template)
    units = DeviceUnits.from_hello_ack(ack)
    drive.receive(Enable(session=SESSION))
    link = FakeLink()
    control = _control_loop(config, args.controller, cycles, units, link)
    writer = FrameWriter()
    decoder = FrameDecoder(direction=Direction.DRIVE_TO_HOST)
    stream: list = []  # per tick: (sensor, [camera frames])
    full: list = []
    camera_cost: list = []
    out: list = []
    phases: dict = {}
    gc.collect()
    gc.freeze()
    gc.disable()
    try:
        while len(stream) < n:
            if link.last is not None:
                drive.receive(link.last)
                link.last = None
            drive.tick(out)
            data = b"".join([writer.encode(cls, values) for cls, values in out])
            out.clear()
            sensor, cameras = None, []
            for frame in decoder.feed(data):
                m = frame.message
                if type(m) is Sensor:
                    sensor = m
                elif type(m) is Camera:
                    cameras.append(m)
                elif type(m) is Status:
                    control.last_status = m
            if sensor is None:
                continue
            if not control.started:
                if sensor.state != ENABLED:
                    continue
                control.start(sensor)
            t_rx = time.monotonic()
            t0 = clock()
            control._fuse_sensor(sensor)
            control._control(sensor, t_rx)
            t1 = clock()
            for c in cameras:
                control._camera(c)
            t2 = clock()
            full.append((t1 - t0) / 1e3)
            if cameras:
                camera_cost.append((t2 - t1) / 1e3)
            stream.append((sensor, cameras))
            phases[control.phase.value] = phases.get(control.phase.value, 0) + 1
            if len(stream) % 1000 == 0:  # the daemon's once-a-second stats + gen-0 collection
                control.take_stats()
                gc.collect(0)
    finally:
        gc.enable()
        gc.unfreeze()
    trip = control.trip
    est_stats = dict(control.estimator.stats)

    # ---- pass 2 (untimed): replay the same frames, record every stage's inputs -------
    link2 = FakeLink()
    control2 = _control_loop(config, args.controller, cycles, units, link2)
    rec = {"reset": None, "step": [], "camera": [], "predict": [], "law": [], "setpoint": []}
    est2 = control2.estimator
    est_reset, est_step, est_cam = est2.reset, est2.step, est2.add_camera
    pred = control2.predictor.predict
    law_step = control2.controller.step
    tick_index = [0]

    def rec_reset(*a, **kw):
        rec["reset"] = (a, kw)
        return est_reset(*a, **kw)

    def rec_step(*a):
        rec["step"].append(a)
        return est_step(*a)

    def rec_cam(*a):
        rec["camera"].append((tick_index[0], a))
        return est_cam(*a)

    def rec_predict(state, targets, r_prev):
        rec["predict"].append((state, list(targets), r_prev))
        return pred(state, targets, r_prev)

    def rec_law(*a):
        rec["law"].append(a)
        return law_step(*a)

    def rec_send(msg):
        rec["setpoint"].append((msg.for_tick, msg.position_counts, msg.force_ff_mn, msg.apply_tick))
        return True

    est2.reset, est2.step, est2.add_camera = rec_reset, rec_step, rec_cam
    control2.predictor.predict = rec_predict
    control2.controller.step = rec_law
    link2.send = rec_send
    control2.start(stream[0][0])
    for i, (sensor, cameras) in enumerate(stream):
        tick_index[0] = i
        control2._fuse_sensor(sensor)
        control2._control(sensor, time.monotonic())
        for c in cameras:
            control2._camera(c)
        if i % 1000 == 999:
            control2.take_stats()
    cams_by_tick: dict = {}
    for i, a in rec["camera"]:
        cams_by_tick.setdefault(i, []).append(a)

    # ---- pass 3: each stage alone, on the recorded inputs ----------------------------
    est_alone, cam_alone, pred_alone, law_alone, enc_alone, base, base_u = [], [], [], [], [], [], []
    est3 = build_estimator(config)
    a, kw = rec["reset"]
    est3.reset(*a, **kw)
    predict_alone = pred  # the unwrapped bound method (the instance attribute is the recorder)
    law3 = build_law(config, args.controller, resolve("55mm", config, cycles=cycles))
    law3.controller.reset(control2.x0)
    ctl3 = law3.controller
    encoder3 = FrameEncoder()
    model = est3.model
    kf = KalmanFilter(dim_x=4, dim_z=2, dim_u=2)
    kf.F, kf.B, kf.Q = model.phi, np.column_stack([model.g0, model.g1]), model.q
    kf.H = np.vstack([[1.0, 0, 0, 0], model.h_accel])
    kf.R = np.diag([model.r_encoder, model.r_accel])
    kf.x = np.array(rec["reset"][0][0], dtype=float)
    kf.P = np.diag([1e-12, 1e-8, 1e-8, 1e-6])
    design = design_vsc(config)
    K = np.asarray(lqr_gain(design.discrete.Ad, design.discrete.Bd, np.diag(config.control.lqr_q),
                            config.control.lqr_r), dtype=float).ravel()
    limit = config.actuator.force_limit
    prev_force = rec["reset"][1].get("force", 0.0)
    gc.collect()
    gc.freeze()
    gc.disable()
    try:
        for i, sa in enumerate(rec["step"]):
            t0 = clock()
            est3.step(*sa)
            t1 = clock()
            est_alone.append((t1 - t0) / 1e3)
            for ca in cams_by_tick.get(i, ()):
                t0 = clock()
                est3.add_camera(*ca)
                cam_alone.append((clock() - t0) / 1e3)
        for state, targets, r_prev in rec["predict"]:
            t0 = clock()
            predict_alone(state, targets, r_prev)
            pred_alone.append((clock() - t0) / 1e3)
        for la in rec["law"]:
            t0 = clock()
            ctl3.step(*la)
            law_alone.append((clock() - t0) / 1e3)
        for ft, counts, ff, apply in rec["setpoint"]:
            t0 = clock()
            encoder3.encode(Setpoint(for_tick=ft, position_counts=counts, force_ff_mn=ff, apply_tick=apply))
            enc_alone.append((clock() - t0) / 1e3)
        for sa, la in zip(rec["step"], rec["law"]):
            _tick, x1, accel, force, _mean = sa
            state, ref, f_ff = la[0], la[1], la[2]
            z = np.array([x1, accel - model.d_accel * force])
            u_in = np.array([prev_force, force])
            r = np.array(ref)
            t0 = clock()
            kf.predict(u=u_in)
            kf.update(z)
            u = float(np.clip(f_ff - K @ (kf.x - r), -limit, limit))
            t1 = clock()
            base.append((t1 - t0) / 1e3)
            base_u.append(u)
            prev_force = force
    finally:
        gc.enable()
        gc.unfreeze()

    D = control.delay
    rows = []

    def row(name, samples):
        rows.append([name, len(samples), fmt(pct(samples, 50)), fmt(pct(samples, 99)),
                     fmt(pct(samples, 99.9)), fmt(max(samples) if samples else None)])

    row(f"**ControlLoop tick** `_fuse_sensor` + `_control` ({args.controller}, D = {D})", full)
    row("  CAMERA frame: `ControlLoop._camera` (arrival ticks, extra)", camera_cost)
    row("  estimator alone: `MultirateEstimator.step`", est_alone)
    row("  estimator alone: `add_camera` (arrival ticks, extra)", cam_alone)
    row(f"  PD-loop prediction alone: `PDPredictor.predict` over D = {D} ticks", pred_alone)
    row(f"  law alone: `{type(ctl3).__name__}.step` (law + Eq. 13)", law_alone)
    per_tick = len(rec["setpoint"]) / max(1, len(rec["step"]))
    row(f"  SETPOINT build + `FrameEncoder.encode` alone (per frame; {per_tick:.2f} frames per tick)", enc_alone)
    parts = [pct(s, 50) for s in (est_alone, pred_alone, law_alone)] + [per_tick * pct(enc_alone, 50)]
    rest = pct(full, 50) - sum(parts)
    rows.append(["  rest: units, targets, bridge, reference, monitors (p50 difference)", "", fmt(rest), "", "", ""])
    row("baseline: filterpy `KalmanFilter` predict+update (4×2) + numpy dot-product law", base)

    lines = [f"## 1. Tick compute cost (in-process, {len(full)} SENSOR ticks, no I/O) [µs]", ""]
    lines.append(table(["path", "samples", "p50", "p99", "p99.9", "max"], rows))
    lines.append("")
    lines.append(
        f"Closed loop on `sim_device.drive.Drive` (zero latency), {cycles} cycles of 55 mm; phases "
        + ", ".join(f"{k} {v}" for k, v in phases.items())
        + f"; trip: {trip.cause + ' — ' + trip.detail if trip else 'none'}; estimator: "
        + ", ".join(f"{k} {v}" for k, v in est_stats.items() if v)
        + "."
    )
    r50 = pct(full, 50) / pct(base, 50)
    r99 = pct(full, 99) / pct(base, 99)
    goal = "met" if pct(full, 99) <= 50.0 else "**not met**"
    lines.append("")
    lines.append(f"Tick p99 {fmt(pct(full, 99))} µs vs goal ≤ 50 µs: {goal}.  "
                 f"Ratio to the baseline: p50 {r50:.2f}×, p99 {r99:.2f}× (the baseline has no delayed camera, "
                 f"no PD-loop prediction, no Eq. 13, no SETPOINT encode, no monitors).")
    return "\n".join(lines)


# =================================================================== 2./3. drive side


class DriveSide:
    """This process as the drive: a pty master, sim_device's Drive, 1 kHz deadlines."""

    def __init__(self, watchdog_ticks: int, spin: float, freeze_threshold: float = 0.002) -> None:
        from sim_device.link import FrameWriter

        self.master, self.slave = os.openpty()
        raw_tty(self.slave)
        raw_tty(self.master)
        # keep our slave fd open (never read): no EIO/HUP on the master before
        # the host opens it or after it closes it
        self.slave_path = os.ttyname(self.slave)
        os.set_blocking(self.master, False)
        self.drive = make_drive(watchdog_ticks)
        self.decoder = FrameDecoder(direction=Direction.HOST_TO_DRIVE)
        self.writer = FrameWriter()
        self.spin = spin
        self.freeze_threshold = freeze_threshold
        self.tx_dropped = 0

    def close(self) -> None:
        for fd in (self.master, self.slave):
            try:
                os.close(fd)
            except OSError:
                pass

    def _write(self, data: bytes) -> None:
        try:
            written = os.write(self.master, data)
        except (BlockingIOError, OSError):
            self.tx_dropped += 1
            return
        if written != len(data):
            self.tx_dropped += 1

    def run(self, proc, kind: str, seconds: float, warmup: float, startup_timeout: float = 20.0) -> dict:
        """Tick until the window is over and the host has exited; return the measurements."""
        drive = self.drive
        master = self.master
        decoder = self.decoder
        writer = self.writer
        clock = time.perf_counter
        T = 1e-3
        spin = self.spin
        threshold = self.freeze_threshold
        window_ticks = round(seconds * 1000)
        warm_ticks = round(warmup * 1000)
        sent: dict = {}  # SENSOR tick -> time just before its write
        replies: dict = {}  # for_tick -> time of the read that completed it
        duplicates = [0]
        rxq: list = []
        out: list = []
        wake_late: list = []
        write_late: list = []
        freezes = 0
        frozen = 0.0
        enabled_tick = None
        start_tick = end_tick = None  # window [start_tick, end_tick)
        recording = [False]
        stop_sent_at = None
        counters0 = counters1 = None
        cpu0 = cpu1 = None
        machine0 = machine1 = None
        t_window0 = t_window1 = None
        host_exit_early = None
        poller = select.poll()
        poller.register(master, select.POLLIN)
        t_begin = clock()

        def read() -> None:
            try:
                data = os.read(master, 65536)
            except (BlockingIOError, OSError):
                return
            now = clock()
            for frame in decoder.feed(data):
                m = frame.message
                if type(m) is Setpoint:
                    k = m.for_tick
                    if k in sent:
                        if k in replies:
                            duplicates[0] += 1
                        else:
                            replies[k] = now
                rxq.append(m)

        if kind == "echo":  # the echo does no handshake: open the session ourselves
            drive.receive(make_hello(session=SESSION))
            drive.receive(Enable(session=SESSION))

        gc.collect()
        gc.freeze()
        gc.disable()
        t0 = clock()
        n = 0
        try:
            while True:
                deadline = t0 + n * T
                while True:
                    now = clock()
                    if now >= deadline:
                        break
                    nap = deadline - now - spin
                    if nap > 0:
                        r, _, _ = select.select([master], [], [], nap)
                        if r:
                            read()
                        continue
                    while clock() < deadline:
                        if poller.poll(0):
                            read()
                    break
                now = clock()
                late = now - deadline
                if late > threshold:  # a freeze of this process / the VM: pause emulated time
                    t0 += late
                    deadline = now  # re-anchored: the write below is late only by the tick itself
                    if recording[0]:
                        freezes += 1
                        frozen += late
                    drive.note_freeze()
                elif recording[0]:
                    wake_late.append(late)
                read()
                if rxq:
                    for m in rxq:
                        ack = drive.receive(m)
                        if ack is not None:
                            self._write(writer.encode_message(ack))
                    rxq.clear()
                k = drive.tick_no
                drive.tick(out)
                has_sensor = False
                if out:
                    has_sensor = any(cls is Sensor for cls, _ in out)
                    data = b"".join([writer.encode(cls, values) for cls, values in out])
                    out.clear()
                    tw = clock()
                    self._write(data)
                    if has_sensor and start_tick is not None and start_tick <= k <= end_tick:
                        sent[k] = tw
                    if recording[0]:
                        write_late.append(tw - deadline)
                n += 1
                # ---- window bookkeeping
                if enabled_tick is None and has_sensor and drive.state == ENABLED:
                    enabled_tick = k
                    start_tick = k + warm_ticks
                    end_tick = start_tick + window_ticks
                if start_tick is not None:
                    if k + 1 >= start_tick and counters0 is None:
                        recording[0] = True
                        counters0 = drive.counters()
                        cpu0 = cpu_seconds(proc.pid)
                        machine0 = machine_cpu()
                        t_window0 = clock()
                    elif k == end_tick and recording[0]:
                        recording[0] = False
                        counters1 = drive.counters()
                        cpu1 = cpu_seconds(proc.pid)
                        machine1 = machine_cpu()
                        t_window1 = clock()
                        stop_sent_at = clock()
                        proc.send_signal(signal.SIGINT if kind == "daemon" else signal.SIGTERM)
                if n % 100 == 0:
                    if proc.poll() is not None:
                        if recording[0]:  # ended early (e.g. a trip): close the window here
                            host_exit_early = proc.returncode
                            recording[0] = False
                            end_tick = k
                            counters1 = drive.counters()
                            t_window1 = clock()
                        break
                    if enabled_tick is None and clock() - t_begin > startup_timeout:
                        break
                    if stop_sent_at is not None and clock() - stop_sent_at > 6.0:
                        proc.kill()
                        break
        finally:
            gc.enable()
            gc.unfreeze()
        if proc.poll() is None:
            try:
                proc.wait(3.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(2.0)

        result = {"kind": kind, "enabled": enabled_tick is not None, "exit_code": proc.returncode,
                  "host_exit_early": host_exit_early}
        if enabled_tick is None or start_tick is None or end_tick is None or counters0 is None:
            return result
        ticks = [k for k in range(start_tick, end_tick) if k in sent]
        latency, late, never = [], 0, 0
        run = longest = trips5 = trips20 = 0
        for k in ticks:
            tw = sent[k]
            tn = sent.get(k + 1)
            tr = replies.get(k)
            missed = False
            if tr is None:
                never += 1
                missed = True
            else:
                latency.append((tr - tw) * 1e6)
                if tn is not None and tr > tn:
                    late += 1
                    missed = True
            if missed:
                run += 1
                longest = max(longest, run)
                if run == 5:
                    trips5 += 1
                if run == 20:
                    trips20 += 1
            else:
                run = 0
        if counters1 is None:
            counters1 = drive.counters()
        window_s = len(ticks) / 1000.0
        result.update(
            ticks=len(ticks), window_s=window_s, wall_s=(t_window1 - t_window0) if t_window1 else None,
            latency_us=latency, late=late, never=never, longest_miss_run=longest,
            runs5=trips5, runs20=trips20, duplicates=duplicates[0],
            drive_missed=counters1["missed_setpoints"] - counters0["missed_setpoints"],
            drive_late=counters1["late_setpoints"] - counters0["late_setpoints"],
            drive_rejected=counters1["rejected_commands"] - counters0["rejected_commands"],
            drive_state=counters1["state"],
            wake_late_us=[v * 1e6 for v in wake_late], write_late_us=[v * 1e6 for v in write_late],
            freezes=freezes, frozen_ms=frozen * 1e3, tx_dropped=self.tx_dropped,
            machine=(tuple(b - a for a, b in zip(machine0, machine1)) if machine0 and machine1 else None),
            host_cpu=(cpu1 - cpu0) / (t_window1 - t_window0) if cpu0 is not None and cpu1 is not None else None,
        )
        return result


def spawn(cmd: list[str], stderr_path: str) -> subprocess.Popen:
    with open(stderr_path, "w") as err:
        proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=err,
                                start_new_session=True)  # Ctrl-C reaches only us; we stop it
    CHILDREN.append(proc)
    return proc


def run_echo(args, tmp: str) -> dict:
    side = DriveSide(args.watchdog_ticks, args.spin)
    try:
        proc = spawn([sys.executable, str(Path(__file__).resolve()), "--role", "echo", "--device", side.slave_path],
                     os.path.join(tmp, "echo.err"))
        ready, _, _ = select.select([proc.stdout], [], [], 20.0)
        line = proc.stdout.readline().decode().strip() if ready else ""
        if line != "ready":
            proc.kill()
            proc.wait()
            raise RuntimeError(f"echo host did not start: {line!r}; "
                               + Path(tmp, "echo.err").read_text()[-2000:])
        result = side.run(proc, "echo", args.seconds, args.warmup)
        tail = proc.stdout.read().decode().strip().splitlines()
        try:
            result["self"] = json.loads(tail[-1]) if tail else {}
        except json.JSONDecodeError:
            result["self"] = {}
        return result
    finally:
        side.close()
        stop_children()


def run_daemon(args, tmp: str) -> dict:
    from rasidctl.config import load_config

    config = load_config()
    cycles = cycles_for(config, config.runtime.settle + args.warmup + args.seconds + 3.0)
    side = DriveSide(args.watchdog_ticks, args.spin)
    err_path = os.path.join(tmp, "daemon.err")
    try:
        cmd = [sys.executable, "-m", "rasidctl", "run", "--device", side.slave_path, "--json",
               "--controller", args.controller, "--cycles", str(cycles)]
        proc = spawn(cmd, err_path)
        result = side.run(proc, "daemon", args.seconds, args.warmup)
        text = proc.stdout.read().decode().strip().splitlines()
        try:
            result["self"] = json.loads(text[-1]) if text else {}
        except json.JSONDecodeError:
            result["self"] = {}
        result["cycles"] = cycles
        stats, problems = None, []
        for line in Path(err_path).read_text().splitlines():
            try:
                event = json.loads(line)
            except json.JSONDecodeError:
                problems.append(line)
                continue
            if event.get("event") == "stats":
                stats = event
            elif event.get("level") in ("warning", "error"):
                problems.append(f"{event.get('event')}: " + ", ".join(
                    f"{k}={v}" for k, v in event.items() if k not in ("event", "level", "timestamp")))
        result["last_stats"] = stats or {}
        result["log_problems"] = problems
        return result
    finally:
        side.close()
        stop_children()


def report_link(echo: dict, daemon: dict, args) -> str:
    lines = []
    runs = [("echo (asyncio add_reader, constant SETPOINT)", echo),
            (f"daemon (`rasidctl run --device`, {args.controller})", daemon)]
    for name, r in runs:
        if not r.get("ticks"):
            lines.append(f"**{name}: no measurement** (enabled: {r.get('enabled')}, "
                         f"exit code {r.get('exit_code')}).")
    lat_rows, miss_rows, noise_rows = [], [], []
    for name, r in runs:
        if not r.get("ticks"):
            continue
        lat = r["latency_us"]
        me = r.get("self", {})
        if r["kind"] == "echo":
            own = f"{fmt(me.get('p50_us'))} / {fmt(me.get('p99_us'))}"
        else:
            own = f"{fmt(me.get('reply_latency_us_p50'))} / {fmt(me.get('reply_latency_us_p99'))}"
        lat_rows.append([name, fmt(r["window_s"], 1), r["ticks"], len(lat), fmt(pct(lat, 50)), fmt(pct(lat, 99)),
                         fmt(pct(lat, 99.9)), fmt(max(lat) if lat else None), own,
                         fmt(100 * r["host_cpu"], 0) if r.get("host_cpu") is not None else "–"])
        misses = r["late"] + r["never"]
        per_min = misses / (r["window_s"] / 60.0) if r["window_s"] else math.nan
        r["misses"], r["per_min"] = misses, per_min
        miss_rows.append([name, r["ticks"], r["late"], r["never"], misses, fmt(per_min, 1), r["longest_miss_run"],
                          f"{r['runs5']} / {r['runs20']}", r["drive_missed"], r["drive_late"]])
        wl, wr = r["wake_late_us"], r["write_late_us"]
        mach = r.get("machine")
        busy = (f"{100 * mach[0] / mach[2]:.0f} / {100 * mach[1] / mach[2]:.1f}"
                if mach and mach[2] else "–")
        noise_rows.append([name, len(wl), fmt(pct(wl, 50)), fmt(pct(wl, 99)), fmt(max(wl) if wl else None),
                           fmt(pct(wr, 50)), fmt(pct(wr, 99)), fmt(max(wr) if wr else None),
                           f"{r['freezes']} ({fmt(r['frozen_ms'], 0)} ms)", r["tx_dropped"], busy])
    lines.append(f"## 2. Reply latency measured by the drive (window {args.seconds:g} s after "
                 f"{args.warmup:g} s warm-up) [µs]")
    lines.append("")
    lines.append(table(["host", "window [s]", "SENSOR ticks", "replies", "p50", "p99", "p99.9", "max",
                        "host's own p50 / p99", "host CPU [%]"], lat_rows))
    lines.append("")
    if echo.get("ticks") and daemon.get("ticks"):
        ratio = pct(daemon["latency_us"], 50) / pct(echo["latency_us"], 50)
        ratio99 = pct(daemon["latency_us"], 99) / pct(echo["latency_us"], 99)
        extra = pct(daemon["latency_us"], 50) - pct(echo["latency_us"], 50)
        lines.append(f"daemon / echo: p50 {ratio:.2f}× (goal ≤ 1.5×: {'met' if ratio <= 1.5 else '**not met**'}; "
                     f"the daemon adds {extra:.0f} µs at p50), p99 {ratio99:.2f}×.  No USB latency is modelled: "
                     "the pty round trip itself is the echo's figure.  \"Host's own\" is the host's in-process figure: the echo from read "
                     "to write, the daemon's `reply_latency_us` from its `--json` summary (receive to "
                     "SETPOINT written, whole run incl. settle and stop).")
        lines.append("")
    lines.append("## 3. Missed ticks (no SETPOINT before the next SENSOR was written, or none at all)")
    lines.append("")
    lines.append(table(["host", "ticks", "late", "never", "missed", "per minute", "longest run",
                        "runs ≥ 5 / ≥ 20", "drive SETPOINT_MISSED ticks", "drive late setpoints"], miss_rows))
    lines.append("")
    if echo.get("ticks") and daemon.get("ticks"):
        e, d = echo["per_min"], daemon["per_min"]
        if e > 0:
            ratio = d / e
            verdict = "met" if ratio <= 1.1 else "**not met**"
            lines.append(f"daemon / echo misses per minute: {ratio:.2f}× (goal ≤ 1.1×: {verdict}).")
        else:
            verdict = "met" if d == 0 else "**not met** (the echo missed none)"
            lines.append(f"daemon / echo misses per minute: {d:.1f} vs 0 — ratio undefined; goal ≤ 1.1×: {verdict}.")
        lines.append("")
        lines.append("\"runs ≥ 5 / ≥ 20\": stretches of consecutive misses that would have tripped a 5-tick "
                     "(rasid-sim default) / 20-tick (embedded emulator, realtime) watchdog; the drive here "
                     f"runs with watchdog_ticks = {args.watchdog_ticks}.  \"drive SETPOINT_MISSED ticks\": "
                     "ticks at which the emulated drive had no new setpoint to apply (the daemon schedules "
                     "its setpoints D ticks ahead, the echo's act at the next tick).")
        lines.append("")
    lines.append("## Machine noise: the drive side's own 1 kHz writer [µs after the deadline]")
    lines.append("")
    lines.append(table(["during", "ticks", "wake p50", "wake p99", "wake max", "write p50", "write p99",
                        "write max", "freezes > 2 ms (re-anchored)", "writes dropped",
                        "all CPUs busy / steal [%]"], noise_rows))
    lines.append("")
    lines.append("wake = end of sleep + spin; write = just before `write(SENSOR)`, after the drive's tick "
                 "(sim_device Drive, ~15 µs).  A freeze pauses emulated time (no burst); its ticks are "
                 "not in the window.  \"all CPUs busy\" (from /proc/stat) includes this drive side (~25 % of one core, mostly the "
                 "spin) and the host.")
    if daemon:
        me = daemon.get("self", {})
        st = daemon.get("last_stats", {})
        lines.append("")
        lines.append(
            f"Daemon run: {daemon.get('cycles')} cycles of 55 mm; exit code {daemon.get('exit_code')}, "
            f"`{me.get('exit_reason', '?')}`; its own counts: ticks {me.get('ticks')}, missed_ticks "
            f"{me.get('missed_ticks')}, skipped_frames {me.get('skipped_frames')}, host_freezes "
            f"{st.get('host_freezes')}, drive_missed_setpoints {st.get('drive_missed_setpoints')}, "
            f"measured_delay_ticks {st.get('measured_delay_ticks')}, tx_dropped "
            f"{(me.get('link') or {}).get('tx_dropped')}; extra SETPOINT frames with an already answered for_tick "
            f"(the bridge setpoints) {daemon.get('duplicates')}; "
            f"drive state at window end {daemon.get('drive_state')}."
        )
        if daemon.get("host_exit_early") is not None:
            lines.append(f"**The daemon exited before the window ended** (code {daemon['host_exit_early']}).")
        for p in daemon.get("log_problems", [])[:10]:
            lines.append(f"  - daemon log: {p}")
    return "\n".join(lines)


# ======================================================================= echo role


def echo_main(device: str) -> int:
    """The bare host: answer every SENSOR at once with a constant SETPOINT."""
    fd = os.open(device, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    raw_tty(fd)
    decoder = FrameDecoder(direction=Direction.DRIVE_TO_HOST)
    encoder = FrameEncoder()
    clock = time.perf_counter
    own: list = []
    loop = asyncio.new_event_loop()

    def readable() -> None:
        try:
            data = os.read(fd, 65536)
        except BlockingIOError:
            return
        except OSError:
            loop.stop()
            return
        t_rx = clock()
        for frame in decoder.feed(data):
            m = frame.message
            if type(m) is Sensor:
                try:
                    os.write(fd, encoder.encode(Setpoint(for_tick=m.tick, position_counts=0,
                                                         force_ff_mn=0, apply_tick=0)))
                except OSError:
                    pass
                own.append(clock() - t_rx)

    def collect() -> None:  # the daemon's policy: gc off, generation 0 once a second
        gc.collect(0)
        loop.call_later(1.0, collect)

    loop.add_reader(fd, readable)
    for sig in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(sig, loop.stop)
    gc.collect()
    gc.freeze()
    gc.disable()
    loop.call_later(1.0, collect)
    sys.stdout.write("ready\n")
    sys.stdout.flush()
    loop.run_forever()
    loop.remove_reader(fd)
    os.close(fd)
    us = [v * 1e6 for v in own]
    sys.stdout.write(json.dumps({"answered": len(us), "p50_us": pct(us, 50), "p99_us": pct(us, 99)}) + "\n")
    sys.stdout.flush()
    return 0


# ============================================================================ main


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0,
                        help="measured window per host configuration [s] (default 20)")
    parser.add_argument("--warmup", type=float, default=0.5,
                        help="drive ticks after ENABLE not measured [s] (default 0.5)")
    parser.add_argument("--ticks", type=int, default=20_000, help="ticks of the in-process compute benchmark")
    parser.add_argument("--controller", default="vsc", choices=("vsc", "vsc-paper", "lqr", "pd"))
    parser.add_argument("--watchdog-ticks", type=int, default=1000,
                        help="the emulated drive's watchdog during the link runs (default 1000)")
    parser.add_argument("--spin", type=float, default=2e-4, help="drive side: spin before each deadline [s]")
    parser.add_argument("--skip-compute", action="store_true", help="only the link runs (2, 3)")
    parser.add_argument("--skip-link", action="store_true", help="only the compute benchmark (1)")
    parser.add_argument("--role", choices=("bench", "echo"), default="bench", help=argparse.SUPPRESS)
    parser.add_argument("--device", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.role == "echo":
        return echo_main(args.device)

    def on_term(signum, frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, on_term)
    signal.signal(signal.SIGINT, signal.default_int_handler)  # even if started with SIGINT ignored
    print("# `rasidctl run` daemon benchmark")
    print()
    try:
        head = subprocess.run(["git", "-C", str(Path(__file__).resolve().parents[1]), "describe", "--always",
                               "--dirty"], check=False, capture_output=True, text=True, timeout=5).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        head = "?"
    print(f"{platform.node()}: {os.cpu_count()} CPUs, Python {platform.python_version()}, tree {head or '?'}, "
          f"load average {' '.join(f'{v:.2f}' for v in os.getloadavg())} at start.")
    print()
    sys.stdout.flush()
    try:
        if not args.skip_compute:
            print(bench_compute(args))
            print()
            sys.stdout.flush()
        if not args.skip_link:
            with tempfile.TemporaryDirectory(prefix="bench_daemon_") as tmp:
                echo = run_echo(args, tmp)
                daemon = run_daemon(args, tmp)
            print(report_link(echo, daemon, args))
            print()
        print(f"load average {' '.join(f'{v:.2f}' for v in os.getloadavg())} at the end.")
    except KeyboardInterrupt:
        sys.stderr.write("bench_daemon: interrupted\n")
        return 130
    finally:
        stop_children()
    return 0


if __name__ == "__main__":
    sys.exit(main())
