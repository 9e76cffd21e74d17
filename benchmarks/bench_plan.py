#!/usr/bin/env python3
"""The drive's plan (protocol 1.1) against the 1.0 bridge: tick cost and link bytes per tick.

Closed loop of the daemon's ``ControlLoop`` (vsc, the 55 mm preset, 8 cycles)
with the emulator's pure drive (``bench_daemon``'s helpers), in the same
process, the two modes alternately, three rounds each:

* ``bridge`` -- a 1.0 session (HELLO 1.0): each tick a closed-loop SETPOINT
  and a provisional one ``bridge_ticks`` ahead (two 24-byte frames);
* ``plan``   -- a 1.1 session: the closed-loop SETPOINT, and the plan kept
  ``plan_ticks`` ahead in 72-byte PLAN frames of 28 targets.

Prints per mode the median round's ``on_frames`` p50 / p99 [µs] (gc frozen
and disabled while timing, as in the daemon), the host → drive and drive →
host bytes per tick, and the ratios plan / bridge; then the host → drive
load against a USB full-speed link's bulk budget (19 × 64-byte packets per
1 ms frame).

    python benchmarks/bench_plan.py [--ticks 6000]
"""

from __future__ import annotations

import argparse
import gc
import statistics
import sys
import time
from pathlib import Path

sys.path[:0] = [str(Path(__file__).resolve().parent.parent), str(Path(__file__).resolve().parent)]

import bench_daemon as bd  # noqa: E402
from firmware_protocol import Direction, Enable, FrameDecoder, make_hello, plan_depth  # noqa: E402
from rasidctl.config import load_config  # noqa: E402
from rasidctl.runtime.units import DeviceUnits  # noqa: E402
from sim_device.link import FrameWriter  # noqa: E402

#: USB 2.0 full speed, bulk: at most 19 packets of 64 bytes per 1 ms frame [bytes per ms].
USB_FS_BULK_PER_MS = 19 * 64


class CountingLink(bd.FakeLink):
    """bench_daemon's link, counting the bytes it would write."""

    def __init__(self) -> None:
        super().__init__()
        self.bytes_out = 0

    def send_values(self, cls, *values) -> int:
        encode = self.encoder.encode_values
        self.bytes_out += len(b"".join([encode(cls, v) for v in values]))
        self.pending.extend((cls, v) for v in values)
        return len(values)


def one_round(config, version, ticks: int) -> dict:
    drive = bd.make_drive()
    ack = drive.receive(make_hello(session=bd.SESSION, version=version))
    units = DeviceUnits.from_hello_ack(ack)
    drive.receive(Enable(session=bd.SESSION))
    link = CountingLink()
    control = bd._control_loop(config, "vsc", 8, units, link, plan_depth=plan_depth(ack, version))
    writer, decoder = FrameWriter(), FrameDecoder(direction=Direction.DRIVE_TO_HOST)
    out, times, bytes_in, answered = [], [], 0, 0
    clock = time.perf_counter_ns
    gc.collect()
    gc.freeze()
    gc.disable()
    try:
        while answered < ticks:
            frames, data, sensor = bd.drive_read(drive, link, writer, decoder, out)
            starting = not control.started
            if not bd.ready(control, sensor):
                continue
            if starting:
                link.bytes_out = 0  # (the handshake and ENABLE are not the loop's)
            bytes_in += len(data)
            t0 = clock()
            control.on_frames(frames, time.monotonic())
            times.append(clock() - t0)
            answered += 1
            if answered % 1000 == 0:
                gc.collect(0)
    finally:
        gc.enable()
        gc.unfreeze()
    times.sort()
    return {"p50": times[len(times) // 2] / 1e3, "p99": times[int(0.99 * len(times))] / 1e3,
            "out_per_tick": link.bytes_out / answered, "in_per_tick": bytes_in / answered,
            "plan_frames": control.plan.frames, "phase": control.phase.value}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=6000)
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args(argv)
    config = load_config()
    modes = {"bridge": (1, 0), "plan": (1, 1)}
    results = {name: [] for name in modes}
    for _ in range(args.rounds):
        for name, version in modes.items():
            results[name].append(one_round(config, version, args.ticks))
    med = {name: {k: statistics.median(r[k] for r in rounds) for k in ("p50", "p99", "out_per_tick", "in_per_tick")}
           for name, rounds in results.items()}
    print(f"{args.rounds} rounds x {args.ticks} ticks, vsc, 55 mm preset, closed loop with the pure drive")
    print(f"{'mode':<8}{'p50 us':>9}{'p99 us':>9}{'host->drive B/tick':>20}{'drive->host B/tick':>20}")
    for name, m in med.items():
        print(f"{name:<8}{m['p50']:9.1f}{m['p99']:9.1f}{m['out_per_tick']:20.2f}{m['in_per_tick']:20.2f}")
    b, p = med["bridge"], med["plan"]
    print(f"{'plan/bridge':<8}{p['p50'] / b['p50']:9.2f}{p['p99'] / b['p99']:9.2f}"
          f"{p['out_per_tick'] / b['out_per_tick']:20.2f}{p['in_per_tick'] / b['in_per_tick']:20.2f}")
    for name, m in med.items():
        print(f"{name}: host -> drive {m['out_per_tick'] * 1000:,.0f} B/s = "
              f"{100 * m['out_per_tick'] / USB_FS_BULK_PER_MS:.1f} % of a full-speed bulk frame budget "
              f"({USB_FS_BULK_PER_MS} B/ms)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
