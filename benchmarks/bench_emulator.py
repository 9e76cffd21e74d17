#!/usr/bin/env python3
"""Emulator speed: device-tick cost, realtime tick-start lateness, CPU share.

1. **Tick cost** -- the pure per-tick function (``Drive.tick``: setpoint,
   state machine, encoder, 10 PD sub-steps fused with the plant, accelerometer,
   camera, SENSOR framing), no I/O; p50/p99/p99.9/max over many ticks of a
   tracking run. Baseline in the same run: the same 10 PD sub-steps with the
   plant as a numpy 4-vector integrated by RK4 (2 steps per sub-step,
   ``np.linalg.solve`` of the mass matrix) -- the obvious way to write it.
2. **Realtime lateness** -- ``rasid-sim --clock realtime`` for D seconds with
   a host in this process answering every SENSOR over the pty; the
   emulator's own exit report gives tick-start lateness p50/p99/max, ticks
   more than a period late, freezes and its CPU share. Side by side:
   ``cyclictest -i1000 -l<N> -q -h<bins>`` run right after in the same script
   (``apt-get install -y rt-tests`` if it is missing).

Run::

    python benchmarks/bench_emulator.py            # ~35 s
    python benchmarks/bench_emulator.py --quick    # ~10 s, noisier

Not a test: nothing here asserts on time.
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import os
import platform
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

try:
    import sim_device  # noqa: F401
except ImportError:  # run from a checkout without `pip install -e .`
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from firmware_protocol import (Direction, Enable, FrameDecoder, FrameEncoder, HelloAck,
                               Sensor, Setpoint, make_hello)

from sim_device.config import load_config, with_changes
from sim_device.drive import Drive
from sim_device.link import FrameWriter
from sim_device.pd import pd_force
from sim_device.plant import TABLE1
from sim_device.reference import NumpyRK4Plant
from sim_device.truth import _FMT, TruthRow

from firmware_protocol import Hello


from rasidctl.percentiles import percentile  # noqa: E402

pct = percentile  # rasidctl.percentiles: nearest rank


def stats_row(name: str, ns: list[int]) -> str:
    us = [v / 1000 for v in ns]
    return (f"| {name} | {pct(us, 50):.2f} | {pct(us, 99):.2f} | {pct(us, 99.9):.2f} "
            f"| {max(us):.1f} |")


def bench_tick(ticks: int, at_rest: bool = False, **changes) -> list[int]:
    """Per-tick cost [ns] of Drive.tick + framing while tracking a 50 mm sine (``at_rest``:
    holding 0, where the realistic drive's base sticks in its static friction)."""
    cfg = load_config()
    if changes:
        cfg = with_changes(cfg, **changes)
    d = Drive(cfg)
    w = FrameWriter()
    d.receive(Hello(version_major=1, version_minor=0, session=1))
    d.receive(Enable(session=1))
    out: list = []
    times = []
    clock = time.perf_counter_ns
    gc.collect()
    gc.freeze()
    gc.disable()
    try:
        for i in range(ticks):
            if i > 3:
                d.receive(Setpoint(for_tick=d.tick_no - 3,
                                   position_counts=0 if at_rest else int(25000 * (1 - math.cos(i / 300)))))
            t = clock()
            d.tick(out)
            for cls, values in out:
                w.encode(cls, values)
            times.append(clock() - t)
            out.clear()
    finally:
        gc.enable()
    assert d.state == 1, "the benchmark run tripped a fault"
    return times


def bench_truth_row(ticks: int) -> list[int]:
    row = TruthRow(12345, 12.345, 0.0123456789012, 0.0123987654321, 0.123456789, 0.12398765,
                   1.23456789e-4, -12.3456789, 1, 0.0123450001, 0)
    clock = time.perf_counter_ns
    times = []
    for _ in range(ticks):
        t = clock()
        _FMT % row
        times.append(clock() - t)
    return times


def bench_numpy_baseline(ticks: int) -> list[int]:
    plant = NumpyRK4Plant(TABLE1, 1e-4, substeps=2)
    clock = time.perf_counter_ns
    times = []
    r_prev = 0.0
    x1q_prev = 0.0
    gc.collect()
    gc.disable()
    try:
        for i in range(ticks):
            r_new = 0.025 * (1 - math.cos(i / 300))
            t = clock()
            dr = (r_new - r_prev) / 10
            for j in range(1, 11):
                x1q = math.floor(plant.x1 * 1e6 + 0.5) * 1e-6
                f, _ = pd_force(150000.0, 1200.0, 1e-4, r_prev + dr * j, r_prev + dr * (j - 1),
                                x1q, x1q_prev, 100.0)
                x1q_prev = x1q
                plant.step(f)
            times.append(clock() - t)
            r_prev = r_new
    finally:
        gc.enable()
    return times


def run_realtime(seconds: float) -> dict:
    """rasid-sim --clock realtime with a host answering every SENSOR."""
    import serial

    cmd = [sys.executable, "-m", "sim_device", "--clock", "realtime"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    pty = proc.stdout.readline().strip()
    ser = serial.Serial(pty, timeout=0.05)
    dec = FrameDecoder(direction=Direction.DRIVE_TO_HOST)
    enc = FrameEncoder()
    hello = make_hello(0x5EED)
    acked = False
    t_end = time.monotonic() + 5
    while not acked and time.monotonic() < t_end:
        ser.write(enc.encode(hello))
        t_retry = time.monotonic() + 0.1
        while not acked and time.monotonic() < t_retry:
            for fr in dec.feed(ser.read(max(1, ser.in_waiting))):
                acked |= isinstance(fr.message, HelloAck)
    ser.write(enc.encode(Enable(session=0x5EED)))
    sensors = 0
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        data = ser.read(max(1, ser.in_waiting))
        for fr in dec.feed(data):
            m = fr.message
            if isinstance(m, Sensor):
                sensors += 1
                ser.write(enc.encode(Setpoint(for_tick=m.tick, position_counts=0)))
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=30)
    ser.close()
    rep = json.loads([ln for ln in err.splitlines() if ln.startswith("{")][-1])
    rep["host_sensors"] = sensors
    return rep


def run_cyclictest(loops: int) -> dict | None:
    exe = shutil.which("cyclictest")
    if exe is None:
        return None
    cmd = [exe, "-i1000", f"-l{loops}", "-q", "-h2000"]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=loops / 1000 * 3 + 30)
    hist: dict[int, int] = {}
    overflow = 0
    mx = None
    for line in p.stdout.splitlines():
        m = re.match(r"^(\d{6})\s+(\d+)", line)
        if m:
            hist[int(m.group(1))] = int(m.group(2))
        m = re.match(r"^# Histogram Overflows:\s+(\d+)", line)
        if m:
            overflow = int(m.group(1))
        m = re.match(r"^# Max Latencies:\s+(\d+)", line)
        if m:
            mx = int(m.group(1))
    total = sum(hist.values()) + overflow

    def q(frac):
        acc = 0
        for us in sorted(hist):
            acc += hist[us]
            if acc >= frac * total:
                return us
        return 2000

    late = sum(c for us, c in hist.items() if us > 1000) + overflow
    return {"cmd": " ".join(cmd), "n": total, "p50": q(0.5), "p99": q(0.99),
            "p999": q(0.999), "max": mx, "late": late}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer ticks, 3 s realtime run")
    ap.add_argument("--seconds", type=float, default=None, help="realtime run length")
    args = ap.parse_args()
    ticks = 5000 if args.quick else 30000
    seconds = args.seconds or (3.0 if args.quick else 10.0)

    print(f"# rasid-sim benchmark ({platform.machine()}, Python {platform.python_version()}, "
          f"{os.cpu_count()} CPUs, load {os.getloadavg()[0]:.2f})\n")
    print(f"## Device tick cost ({ticks} ticks, no I/O) [us]\n")
    print("| path | p50 | p99 | p99.9 | max |")
    print("|---|---:|---:|---:|---:|")
    rows = [
        ("Drive.tick + framing (default: nonlinear, 1 plant step / PD step)", bench_tick(ticks)),
        ("  same, plant.substeps = 2 (20 kHz)", bench_tick(ticks, plant={"substeps": 2})),
        ("  same, small_angle = true", bench_tick(ticks, plant={"small_angle": True})),
        ("  same, profile realistic (friction, cogging, k_f, mode 2, filter)", bench_tick(ticks, profile="realistic")),
        ("  same, realistic at rest (the base stuck in static friction)",
         bench_tick(ticks, at_rest=True, profile="realistic")),
        ("truth CSV row formatting (per tick, extra)", bench_truth_row(ticks)),
        ("baseline: numpy RK4 plant x2 + PD, 10 sub-steps", bench_numpy_baseline(ticks // 5)),
    ]
    for name, ns in rows:
        print(stats_row(name, ns))
    default, baseline = rows[0][1], rows[-1][1]
    print(f"\nDefault tick p99 {pct(default, 99) / 1000:.1f} us vs goal 20 us; "
          f"numpy baseline is {pct(baseline, 50) / pct(default, 50):.0f}x slower at the median.\n")

    print(f"## Realtime tick-start lateness ({seconds:g} s emulator, then cyclictest) [us]\n")
    rep = run_realtime(seconds)
    lat = rep["lateness"]
    cyc = run_cyclictest(int(seconds * 1000))
    print("| loop | ticks | p50 | p99 | p99.9 | max | > 1 period late | freezes |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    print(f"| rasid-sim --clock realtime (host answering) | {lat['ticks']} | {lat['p50_us']:.0f} "
          f"| {lat['p99_us']:.0f} | {lat['p999_us']:.0f} | {lat['max_us']:.0f} "
          f"| {lat['late_ticks']} | {lat['freezes']} ({lat['frozen_ms']:.0f} ms, "
          f"max {lat['max_freeze_ms']:.0f} ms) |")
    if cyc is None:
        print("| cyclictest | not installed: `apt-get install -y rt-tests` | | | | | | |")
    else:
        print(f"| `{cyc['cmd']}` | {cyc['n']} | {cyc['p50']} | {cyc['p99']} | {cyc['p999']} "
              f"| {cyc['max']} | {cyc['late']} | - |")
    print(f"\nEmulator CPU share: {rep['cpu_share'] * 100:.1f} % of one core "
          f"({rep['cpu_s']:.2f} s CPU in {rep['wall_s']:.2f} s); host saw "
          f"{rep['host_sensors']} SENSOR frames; drive: {rep['setpoints_applied']} setpoints "
          f"applied, {rep['missed_setpoints']} missed, watchdog trips {rep['watchdog_trips']}.")
    return 0


if __name__ == "__main__":
    sys.exit(main())
