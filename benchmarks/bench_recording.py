#!/usr/bin/env python3
"""Recording a run as CSV (with its frame log) against MCAP: bytes per tick and the writer thread's CPU.

The same lockstep run (``rasidctl run --trajectory 55mm --clock lockstep``,
deterministic: the same rows and frame-log records every time) recorded
``--repeats`` times in each format, alternately, each a fresh process:

* bytes per tick: the CSV and its ``.frames`` together, against the one
  ``.mcap`` (zstd chunks, every 100 ms of wall time or 64 KiB of JSON);
* writer CPU per tick: the telemetry thread's own CPU time
  (``time.thread_time`` in the thread, the summary's ``telemetry.writer_cpu_s``)
  over the run's ticks — the work moved out of the tick;
* the run's reply latency p99, as a check that the tick does not pay for it.

Medians over the repeats, and the ratio MCAP / CSV of each.

    python benchmarks/bench_recording.py [--repeats 5] [--trajectory 55mm] [--clock lockstep|realtime]

``--clock realtime`` runs the 1 kHz clock instead: the rows are no longer
the same run to the bit, but the reply latency is the one a real run has.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path


def one_run(folder: Path, name: str, trajectory: str, clock: str) -> dict:
    path = folder / name
    proc = subprocess.run([sys.executable, "-m", "rasidctl", "run", "--json", "--trajectory", trajectory,
                           "--clock", clock, "--record", str(path), "--log-level", "warning"],
                          capture_output=True, text=True, timeout=600, stdin=subprocess.DEVNULL)
    if proc.returncode != 0:
        raise SystemExit(f"run failed: {proc.stderr[-1000:]}")
    summary = json.loads(proc.stdout)
    telemetry = summary["telemetry"]
    files = [path] + ([path.with_suffix(".frames")] if path.suffix == ".csv" else [])
    size = sum(f.stat().st_size for f in files)
    ticks = telemetry["rows"]
    for f in files:
        f.unlink()
    return {"bytes_per_tick": size / ticks, "cpu_us_per_tick": telemetry["writer_cpu_s"] / ticks * 1e6,
            "latency_p99_us": summary["reply_latency_us_p99"], "ticks": ticks}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--trajectory", default="55mm")
    parser.add_argument("--clock", choices=("lockstep", "realtime"), default="lockstep",
                        help="lockstep (default: deterministic, as fast as the machine) or realtime (1 kHz)")
    args = parser.parse_args(argv)
    results = {"csv": [], "mcap": []}
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.repeats):
            order = ("csv", "mcap") if i % 2 == 0 else ("mcap", "csv")
            for fmt in order:
                results[fmt].append(one_run(Path(tmp), f"run{i}.{fmt}", args.trajectory, args.clock))
    ticks = results["csv"][0]["ticks"]
    print(f"recording one {args.clock} run of {args.trajectory} ({ticks} ticks), median of {args.repeats} each")
    print(f"{'':24} {'CSV + frames':>14} {'MCAP':>14} {'MCAP / CSV':>12}")
    for key, label, fmt in (("bytes_per_tick", "bytes per tick", "{:14.1f}"),
                            ("cpu_us_per_tick", "writer CPU per tick [us]", "{:14.2f}"),
                            ("latency_p99_us", "reply latency p99 [us]", "{:14.1f}")):
        a = statistics.median(r[key] for r in results["csv"])
        b = statistics.median(r[key] for r in results["mcap"])
        print(f"{label:24} {fmt.format(a)} {fmt.format(b)} {b / a:12.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
