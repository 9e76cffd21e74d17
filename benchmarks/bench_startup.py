#!/usr/bin/env python3
"""What a ``rasidctl`` process costs before its first tick: the start-up time.

Every ``rasidctl run`` (and the daemon runs of ``reproduce``, ``tune`` and the
tests) is a fresh process: imports, configuration, the controller's design.
Timed here as the wall time of a whole process, alternated with its baselines
in the same run so that the machine's load hits all rows alike:

* ``run, no device`` -- ``rasidctl run --device /nonexistent --json``:
  everything a run does before it opens the device (imports, the
  configuration, the law's design and checks), then exit 10;
* ``same, scipy.signal and .optimize first`` -- the baseline: the same
  command with :mod:`scipy.signal` and :mod:`scipy.optimize` imported before
  it, which is what every start paid while the design called
  :func:`scipy.signal.cont2discrete` and the shapers and the tuning imported
  :mod:`scipy.optimize` at the top (``rasidctl.method.design.discretise`` now
  gets the same bits from :func:`scipy.linalg.expm` itself; the others import
  where they are called; docs/decisions.md);
* ``status --help`` -- a service client, which starts without the controller
  (``rasidctl.cli.build_client_parser``);
* ``python -c pass`` -- the interpreter alone.

Run::

    python benchmarks/bench_startup.py              # 10 rounds, ~40 s
    python benchmarks/bench_startup.py --rounds 3

Not a test: nothing here asserts on time.  Prints markdown to stdout.
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import time

from rasidctl.percentiles import percentile  # nearest rank, as every table of rasidctl

BASELINE = "same, scipy.signal and .optimize first"
RUN = "from rasidctl.cli import main; raise SystemExit(main(['run', '--device', '/nonexistent', '--json']))"
CASES = (
    ("run, no device", [sys.executable, "-c", RUN]),
    (BASELINE, [sys.executable, "-c", "import scipy.signal, scipy.optimize; " + RUN]),
    ("status --help", [sys.executable, "-m", "rasidctl", "status", "--help"]),
    ("python -c pass", [sys.executable, "-c", "pass"]),
)


def time_once(argv: list[str]) -> float:
    """Wall time of one process [s] (its output discarded)."""
    t0 = time.perf_counter()
    subprocess.run(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL,
                   check=False)
    return time.perf_counter() - t0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=10, help="rounds; each runs every case once (default 10)")
    args = parser.parse_args()
    if not 1 <= args.rounds <= 1000:
        parser.error("--rounds must be 1 .. 1000")
    times: dict[str, list[float]] = {name: [] for name, _ in CASES}
    for _ in range(args.rounds):
        for name, argv in CASES:
            times[name].append(time_once(argv))
    base = percentile(times[BASELINE], 50)
    print(f"# start-up time, {args.rounds} rounds (python {platform.python_version()}, "
          f"{os.cpu_count()} cores, load {os.getloadavg()[0]:.2f})\n")
    print("| process | p50 [s] | min [s] | max [s] | p50 ÷ baseline |")
    print("|---|---:|---:|---:|---:|")
    for name, _ in CASES:
        t = times[name]
        print(f"| {name} | {percentile(t, 50):.3f} | {min(t):.3f} | {max(t):.3f} | {percentile(t, 50) / base:.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
