#!/usr/bin/env python3
"""One tree's tick cost, to compare two trees in the same session (A/B).

    git worktree add /tmp/before <rev>
    for tree in /tmp/before . /tmp/before .; do python benchmarks/tick_ab.py $tree; done
    python benchmarks/tick_ab.py TREE record   # the same with a recorder (each row kept)

Records 6000 reads of the 55 mm preset (vsc) in closed loop with the
emulator's pure drive, as ``bench_daemon.py`` does with that tree's own
helpers, then times ``ControlLoop.on_frames`` of each read replayed back to
back, five rounds; prints the median round's p50 and p99 [µs]. gc frozen
and disabled while timing, generation 0 collected every 1000 ticks, as in
the daemon. Run the trees alternately: this machine's speed drifts. With
``record`` the loop has a recorder (a list's ``append``: the row the tick
builds is in the time, the writer thread's formatting is not).
"""

from __future__ import annotations

import gc
import sys
import time
from pathlib import Path

tree = Path(sys.argv[1] if len(sys.argv) > 1 else ".").resolve()
RECORD = sys.argv[2:3] == ["record"]
sys.path[:0] = [str(tree), str(tree / "benchmarks")]

import bench_daemon as bd  # noqa: E402  (the tree's own)
from firmware_protocol import Direction, Enable, FrameDecoder, Sensor, make_hello  # noqa: E402
from rasidctl.config import load_config  # noqa: E402
from rasidctl.runtime.units import DeviceUnits  # noqa: E402
from sim_device.link import FrameWriter  # noqa: E402

READS, ROUNDS = 6000, 5


def _loop(config, units, link, recorder=None):
    """The tree's ``ControlLoop`` of the 55 mm preset (vsc, 8 cycles), with ``recorder``."""
    from rasidctl.estimator import build_estimator
    from rasidctl.method.laws import build_law
    from rasidctl.method.trajectory import resolve
    from rasidctl.runtime.loop import ControlLoop

    law = build_law(config, "vsc", resolve("55mm", config, cycles=8))
    return ControlLoop(config, law, build_estimator(config), units, link, recorder)


def main() -> int:
    config = load_config()
    drive = bd.make_drive()
    units = DeviceUnits.from_hello_ack(drive.receive(make_hello(session=bd.SESSION)))
    drive.receive(Enable(session=bd.SESSION))
    link = bd.FakeLink()
    control = _loop(config, units, link)
    writer, decoder = FrameWriter(), FrameDecoder(direction=Direction.DRIVE_TO_HOST)
    stream, out, first = [], [], None
    while len(stream) < READS:
        for message in link.take():
            drive.receive(message)
        drive.tick(out)
        frames = decoder.feed(b"".join([writer.encode(c, v) for c, v in out]))
        out.clear()
        sensor = next((f.message for f in frames if type(f.message) is Sensor), None)
        if sensor is None:
            continue
        if not control.started:
            if sensor.state != bd.ENABLED:
                continue
            control.start(sensor)
            first = sensor
        control.on_frames(frames, time.monotonic())
        stream.append(frames)
    rounds = []
    for _ in range(ROUNDS):
        rows: list = []
        loop = _loop(config, units, bd.FakeLink(), rows.append if RECORD else None)
        loop.start(first)
        samples = []
        gc.collect()
        gc.freeze()
        gc.disable()
        try:
            for i, frames in enumerate(stream):
                t0 = time.perf_counter_ns()
                loop.on_frames(frames, time.monotonic())
                samples.append(time.perf_counter_ns() - t0)
                loop.link.take()
                if i % 1000 == 999:
                    loop.take_stats()
                    gc.collect(0)
        finally:
            gc.enable()
            gc.unfreeze()
        if loop.trip is not None:
            raise SystemExit(f"tick_ab: the replayed loop tripped: {loop.trip}")
        samples.sort()
        rounds.append((samples[len(samples) // 2] / 1e3, samples[int(len(samples) * 0.99)] / 1e3))
    p50 = sorted(r[0] for r in rounds)[ROUNDS // 2]
    p99 = sorted(r[1] for r in rounds)[ROUNDS // 2]
    print(f"| {tree}{' (recorded)' if RECORD else ''} | {p50:.1f} | {p99:.1f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
