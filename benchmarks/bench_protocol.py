#!/usr/bin/env python3
"""Codec speed: encode / decode throughput per message, SENSOR round-trip latency.

Compared in the same run against a baseline that does the least possible
work on the same payload: one ``struct.pack`` plus one ``struct.unpack`` of
the message's payload format (no header, no CRC, no objects), and that
baseline plus ``binascii.crc_hqx``.

Run::

    python benchmarks/bench_protocol.py            # ~20 s
    python benchmarks/bench_protocol.py --quick    # ~3 s, noisier

Budget (docs/protocol.md §12): a SENSOR frame encode + decode <= 10 us p99,
i.e. <= 1 % of the 1 ms tick. Not a test: nothing here asserts on time.
"""

from __future__ import annotations

import argparse
import gc
import platform
import statistics
import sys
import time
from binascii import crc_hqx
from pathlib import Path

try:
    import firmware_protocol  # noqa: F401
except ImportError:  # run from a checkout without `pip install -e .`
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from firmware_protocol import REGISTRY, FrameDecoder, Sensor, encode_frame
from firmware_protocol.golden_vectors import build_cases


def _rate(fn, n: int, repeat: int) -> float:
    """Best-of-``repeat`` calls per second of ``fn`` run ``n`` times."""
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn(n)
        best = min(best, time.perf_counter() - t0)
    return n / best


def _throughput(n: int, repeat: int) -> list[tuple]:
    samples = {}
    for _case, seq, msg in build_cases():
        samples.setdefault(msg.NAME, (seq, msg))
    rows = []
    for type_id in sorted(REGISTRY):
        cls = REGISTRY[type_id]
        seq, msg = samples[cls.NAME]
        frame = encode_frame(msg, seq)
        batch = frame * 100
        values = msg.wire_values()
        pst = cls.PAYLOAD_STRUCT

        def enc(k, msg=msg, seq=seq):
            for _ in range(k):
                encode_frame(msg, seq)

        def dec(k, frame=frame):
            d = FrameDecoder()
            for _ in range(k):
                d.feed(frame)

        def dec_batch(k, batch=batch):
            d = FrameDecoder()
            for _ in range(k // 100):
                d.feed(batch)

        def base(k, pst=pst, values=values):
            pack, unpack = pst.pack, pst.unpack
            for _ in range(k):
                unpack(pack(*values))

        rows.append((cls.NAME, len(frame), _rate(enc, n, repeat), _rate(dec, n, repeat),
                     _rate(dec_batch, n, repeat), _rate(base, n, repeat)))
    return rows


def _latency(n: int) -> dict[str, list[float]]:
    """Per-iteration times [us] of SENSOR encode+decode and of the baselines."""
    dec = FrameDecoder()
    pst = Sensor.PAYLOAD_STRUCT
    out: dict[str, list[float]] = {"codec": [], "pack+unpack": [], "pack+crc+unpack": []}
    clock = time.perf_counter_ns
    for k in range(n):
        msg = Sensor(k, 27500 + k % 100, -1638, 1, 1, 0, k, k + 1, -99875, -97250)
        seq = k & 0xFFFF
        t0 = clock()
        frames = dec.feed(encode_frame(msg, seq))
        t1 = clock()
        values = (k, 27500 + k % 100, -1638, 1, 1, 0, k, k + 1, -99875, -97250)
        t2 = clock()
        pst.unpack(pst.pack(*values))
        t3 = clock()
        p = pst.pack(*values)
        crc_hqx(p, 0xFFFF)
        pst.unpack(p)
        t4 = clock()
        if frames[0].message is None:   # keep the result alive; never true
            raise AssertionError
        out["codec"].append((t1 - t0) / 1e3)
        out["pack+unpack"].append((t3 - t2) / 1e3)
        out["pack+crc+unpack"].append((t4 - t3) / 1e3)
    return out


from rasidctl.percentiles import percentile  # noqa: E402

_pct = percentile  # rasidctl.percentiles: nearest rank


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer iterations")
    parser.add_argument("--no-gc-freeze", action="store_true",
                        help="leave the garbage collector as it is")
    args = parser.parse_args(argv)
    n, repeat, lat_n = (20_000, 3, 50_000) if args.quick else (100_000, 5, 200_000)

    gc.collect()
    if not args.no_gc_freeze:
        gc.freeze()    # as the daemon does after start-up (DESIGN.md §4)
    print(f"python {platform.python_version()} on {platform.machine()}, "
          f"{platform.processor() or platform.platform()}")
    print(f"throughput: best of {repeat} x {n} calls; decode = one frame per "
          f"feed(), batch = 100 frames per feed()\n")
    head = (f"{'message':<12}{'bytes':>6}{'encode/s':>12}{'decode/s':>12}"
            f"{'batch/s':>12}{'base/s':>12}{'enc+dec us':>12}{'x base':>8}")
    print(head)
    print("-" * len(head))
    for name, size, enc, dec, batch, base in _throughput(n, repeat):
        both = 1e6 / enc + 1e6 / dec
        print(f"{name:<12}{size:>6}{enc:>12,.0f}{dec:>12,.0f}{batch:>12,.0f}"
              f"{base:>12,.0f}{both:>12.2f}{both / (1e6 / base):>8.1f}")

    lat = _latency(lat_n)
    gc.disable()       # the daemon collects only when idle (DESIGN.md §4)
    lat["codec, gc disabled"] = _latency(lat_n)["codec"]
    gc.enable()
    print(f"\nSENSOR encode+decode latency, {lat_n} iterations [us]")
    head = f"{'path':<20}{'p50':>8}{'p99':>8}{'p99.9':>8}{'max':>9}"
    print(head)
    print("-" * len(head))
    for path, xs in lat.items():
        print(f"{path:<20}{_pct(xs, 50):>8.2f}{_pct(xs, 99):>8.2f}{_pct(xs, 99.9):>8.2f}"
              f"{max(xs):>9.1f}")
    p99 = _pct(lat["codec"], 99)
    ratio = statistics.median(lat["codec"]) / statistics.median(lat["pack+unpack"])
    print(f"\ncodec / bare pack+unpack (median): {ratio:.1f}x")
    print(f"SENSOR p99 {p99:.2f} us vs budget 10 us: {'OK' if p99 <= 10 else 'OVER BUDGET'}"
          f" ({p99 / 10:.0%} of budget, {p99 / 1000:.2%} of a 1 ms tick)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
