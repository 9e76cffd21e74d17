"""Host stalls and load against the drive's plan: the README's main command, measured.

Runs ``rasidctl run --trajectory 55mm --json`` (realtime clock, the embedded
emulator, default scheduling: no SCHED_FIFO) in three conditions and prints a
table: how many completed (exit 0), and the distribution of the max tip error
(ground truth) and the peak force.

* ``unloaded``  -- nothing else running (the baseline of the same run);
* ``busy``      -- two busy loops (one per vCPU of the project's VM) for the whole run;
* ``sigstop``   -- the daemon frozen with SIGSTOP three times for 150 ms mid-run.

``--no-plan`` runs the same with ``runtime.plan_ticks: 0`` (the 1.0 bridge: 15
ticks scheduled ahead), the behaviour before the plan.

Usage::

    python tools/stall_study.py --runs 50 --baseline 20 --stops 10
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np

RUN = [sys.executable, "-m", "rasidctl", "run", "--trajectory", "55mm", "--json"]


def _busy(stop_at: float) -> None:  # pragma: no cover - a load, in a child process
    while time.monotonic() < stop_at:
        pass


def one(extra: list, stall: bool) -> dict:
    proc = subprocess.Popen(RUN + extra, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            stdin=subprocess.DEVNULL)
    if stall:
        for line in proc.stderr:
            if '"event": "enabled"' in line:
                break
        threading.Thread(target=proc.stderr.read, daemon=True).start()
        time.sleep(0.5)
        for _ in range(3):
            os.kill(proc.pid, signal.SIGSTOP)
            time.sleep(0.15)
            os.kill(proc.pid, signal.SIGCONT)
            time.sleep(0.45)
        out = proc.stdout.read()
    else:
        out, _ = proc.communicate()
    proc.wait(120)
    try:
        summary = json.loads(out)
    except ValueError:
        summary = {}
    return {"code": proc.returncode, "reason": summary.get("exit_reason"),
            "max_tip_um": 1e3 * summary["max_tip_error_mm"] if summary.get("max_tip_error_mm") is not None else None,
            "peak_force": summary.get("peak_force_N"), "at_limit": summary.get("force_limit_ticks"),
            "stalls": (summary.get("plan") or {}).get("stalls"),
            "longest_ms": (summary.get("plan") or {}).get("longest_stall_ms"),
            "freezes": summary.get("host_freezes")}


def condition(name: str, runs: int, extra: list) -> list:
    results = []
    for _ in range(runs):
        loads = []
        if name == "busy":
            stop_at = time.monotonic() + 60.0
            loads = [multiprocessing.Process(target=_busy, args=(stop_at,)) for _ in range(2)]
            for p in loads:
                p.start()
        try:
            results.append(one(extra, name == "sigstop"))
        finally:
            for p in loads:
                p.terminate()
                p.join()
        print(name, results[-1], file=sys.stderr, flush=True)
    return results


def row(name: str, results: list) -> str:
    done = [r for r in results if r["code"] == 0]
    tips = np.array([r["max_tip_um"] for r in done if r["max_tip_um"] is not None])
    force = np.array([r["peak_force"] for r in done if r["peak_force"] is not None])
    limit = sum(1 for r in done if (r["at_limit"] or 0) > 0)
    q = (lambda a, p: f"{np.percentile(a, p):7.2f}") if tips.size else (lambda a, p: "      -")
    fails = sorted({r["reason"] or f"exit {r['code']}" for r in results if r["code"] != 0})
    return (f"{name:<10} {len(done):>3}/{len(results):<3} {q(tips, 50)} {q(tips, 90)} "
            f"{(f'{tips.max():7.2f}' if tips.size else '      -')} "
            f"{(f'{force.max():6.1f}' if force.size else '     -')} {limit:>6}  {'; '.join(fails)[:60]}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=50, help="runs under two busy loops")
    parser.add_argument("--baseline", type=int, default=20, help="unloaded runs")
    parser.add_argument("--stops", type=int, default=10, help="runs frozen 3 x 150 ms")
    parser.add_argument("--no-plan", action="store_true", help="runtime.plan_ticks: 0 (the 1.0 bridge)")
    args = parser.parse_args(argv)
    extra = []
    if args.no_plan:
        handle = tempfile.NamedTemporaryFile("w", suffix=".yaml", delete=False)
        handle.write("runtime:\n  plan_ticks: 0\n")
        handle.close()
        extra = ["--config", handle.name]
    table = {name: condition(name, n, extra) for name, n in
             (("unloaded", args.baseline), ("busy", args.runs), ("sigstop", args.stops)) if n}
    print(f"plan: {'off (runtime.plan_ticks 0, the 1.0 bridge)' if args.no_plan else 'on (runtime.plan_ticks 300)'}")
    print("condition  done     max tip error [um]      peak   runs at  failures")
    print("                    p50     p90     max   F [N]  the limit")
    for name, results in table.items():
        print(row(name, results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
