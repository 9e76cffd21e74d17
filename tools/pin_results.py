"""Pin the numbers a refactor must not change, and compare two pins.

A refactor changes no result (the project's rule). This records, for a tree:

* lockstep daemon runs against the emulator (every law on the ideal drive,
  ``vsc`` and ``lqr`` on the realistic one, ``vsc`` with a heavier tip and
  with byte corruption on the wire): a SHA-256 of every deterministic column
  of the recording (all but ``reply_latency_us``, which is wall clock) and
  the summary's scores;
* offline simulations (``simulate_config``): every law at level 3 on both PD
  models, the paper's law at levels 1 and 2: a SHA-256 of the state, force
  and setpoint arrays (their exact bytes) and the metrics;
* the delay study (``rasidctl.studies.delay``): three laws, three delays,
  with and without prediction;
* an MCAP recording of a lockstep run: a SHA-256 of its tick and truth
  messages (all but the wall-clock ``reply_latency_us``), and ``rasidctl
  replay`` of a CSV recording and of that MCAP file (its JSON output);
* ``rasidctl identify`` in lockstep on a changed beam (its JSON output).

Usage::

    python tools/pin_results.py --out before.json        # on the old tree
    python tools/pin_results.py --out after.json         # on the new tree
    python tools/pin_results.py --compare before.json after.json

``--compare`` prints every entry that differs and exits 1 if any does.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import json
import os
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor

import numpy as np

LAWS = ("vsc", "vsc-paper", "lqr", "pd", "pd-paper", "ff", "shaper-zv", "shaper-zvd", "shaper-ei", "shaper-mzv")
WALL_CLOCK_COLUMNS = {"reply_latency_us"}
#: Columns a change adds (``--exclude-columns``): left out of the new tree's pin, so that it
#: compares with an old tree's, which has no such columns, on every column both have.
EXCLUDED_COLUMNS: set = set()
SUMMARY_KEYS = ("exit_code", "exit_reason", "ticks", "scored_ticks", "tip_mse_mm2", "max_tip_error_mm",
                "peak_force_N", "force_limit_ticks", "cmd_saturated_ticks", "missed_ticks")


def daemon_cases() -> dict:
    cases = {f"loop/{law}": ["--controller", law] for law in LAWS}
    cases["loop/vsc/realistic"] = ["--controller", "vsc", "--sim-profile", "realistic"]
    cases["loop/lqr/realistic"] = ["--controller", "lqr", "--sim-profile", "realistic"]
    cases["loop/vsc/m2+15.8%"] = ["--controller", "vsc", "--true", "m2=2.895"]
    cases["loop/vsc/corrupt"] = ["--controller", "vsc", "--sim-fault", "corrupt:rate=0.0005"]
    return cases


def run_daemon(name: str, args: list) -> tuple:
    with tempfile.TemporaryDirectory() as tmp:
        record = os.path.join(tmp, "run.csv")
        cmd = [sys.executable, "-m", "rasidctl.cli", "run", "--trajectory", "55mm", "--clock", "lockstep",
               "--record", record, "--json", *args]
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
        try:
            summary = json.loads(proc.stdout)
        except ValueError:
            return name, {"error": f"exit {proc.returncode}: {proc.stderr[-500:]}"}
        digest = hashlib.sha256()
        rows = 0
        with open(record, newline="") as f:
            reader = csv.reader(f)
            header = next(reader)
            keep = [i for i, col in enumerate(header) if col not in WALL_CLOCK_COLUMNS | EXCLUDED_COLUMNS]
            digest.update(",".join(header[i] for i in keep).encode())
            for row in reader:
                digest.update(("\n" + ",".join(row[i] for i in keep)).encode())
                rows += 1
    entry = {key: summary.get(key) for key in SUMMARY_KEYS}
    entry.update(recording_sha256=digest.hexdigest(), rows=rows)
    return name, entry


def run_mcap(name: str, args: list) -> tuple:
    """A lockstep run recorded as MCAP: its tick and truth messages hashed, and its replay."""
    from mcap.reader import make_reader

    with tempfile.TemporaryDirectory() as tmp:
        record = os.path.join(tmp, "run.mcap")
        failed = _recorded_run(record, args)
        if failed is not None:
            return name, failed
        digest = hashlib.sha256()
        counts: dict = {}
        with open(record, "rb") as f:
            for _schema, channel, message in make_reader(f).iter_messages(topics=["/rasidctl/tick",
                                                                                 "/rasidctl/truth"]):
                value = json.loads(message.data)
                for column in WALL_CLOCK_COLUMNS | EXCLUDED_COLUMNS:
                    value.pop(column, None)
                digest.update(channel.topic.encode() + json.dumps(value, sort_keys=True).encode())
                counts[channel.topic] = counts.get(channel.topic, 0) + 1
        replayed = _replay(record)
    return name, {"messages_sha256": digest.hexdigest(), "messages": counts, "replay": replayed}


def _recorded_run(record: str, args: list) -> dict | None:
    """The 55 mm lockstep run recorded to ``record`` (its format by its name); ``None``, or
    the entry of a run that failed."""
    cmd = [sys.executable, "-m", "rasidctl.cli", "run", "--trajectory", "55mm", "--clock", "lockstep",
           "--record", record, "--json", *args]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    if proc.returncode != 0:
        return {"error": f"exit {proc.returncode}: {proc.stderr[-500:]}"}
    return None


def _replay(recording: str) -> dict:
    proc = subprocess.run([sys.executable, "-m", "rasidctl.cli", "replay", recording, "--json"],
                          capture_output=True, text=True, timeout=300)
    try:
        out = json.loads(proc.stdout)
    except ValueError:
        return {"error": f"exit {proc.returncode}: {proc.stderr[-500:]}"}
    out.pop("recording", None)  # a temporary path
    out.pop("reads", None)  # how the reads chunked the frames: the host's timing, not the loop's result
    return {"exit_code": proc.returncode, **out}


def run_replay_csv(name: str, args: list) -> tuple:
    """A lockstep run recorded as CSV, replayed from its frame log."""
    with tempfile.TemporaryDirectory() as tmp:
        record = os.path.join(tmp, "run.csv")
        failed = _recorded_run(record, args)
        return name, failed if failed is not None else _replay(record)


def run_identify(name: str, args: list) -> tuple:
    """``rasidctl identify`` in lockstep: its JSON output."""
    cmd = [sys.executable, "-m", "rasidctl.cli", "identify", "--emulator", "--clock", "lockstep", "--json", *args]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    try:
        out = json.loads(proc.stdout)
    except ValueError:
        return name, {"error": f"exit {proc.returncode}: {proc.stderr[-500:]}"}
    return name, {"exit_code": proc.returncode, **_without_paths(out)}


def _without_paths(value):
    """A JSON value with the temporary paths (recordings, sources) left out."""
    if isinstance(value, dict):
        return {k: _without_paths(v) for k, v in value.items()
                if not (isinstance(v, str) and ("/tmp" in v or tempfile.gettempdir() in v))}
    if isinstance(value, list):
        return [_without_paths(v) for v in value]
    return value


def recording_cases() -> dict:
    return {
        "mcap/vsc": (run_mcap, ["--controller", "vsc"]),
        "mcap/lqr/realistic": (run_mcap, ["--controller", "lqr", "--sim-profile", "realistic"]),
        "replay/vsc/corrupt": (run_replay_csv, ["--controller", "vsc", "--sim-fault", "corrupt:rate=0.0005"]),
        "replay/shaper-ei": (run_replay_csv, ["--controller", "shaper-ei"]),
        "identify/heavier-softer": (run_identify, ["--true", "m2=2.95", "--true", "k=28000"]),
    }


def offline_cases() -> dict:
    cases = {f"sim/L3/{pd}/{law}": (3, pd, law) for law in LAWS for pd in ("rasid", "paper")}
    cases["sim/L1/vsc-paper"] = (1, "paper", "vsc-paper")
    cases["sim/L2/paper/vsc-paper"] = (2, "paper", "vsc-paper")
    cases["sim/L2/rasid/vsc"] = (2, "rasid", "vsc")
    return cases


def run_offline(name: str, case: tuple) -> tuple:
    from rasidctl.config import load_config
    from rasidctl.sim import simulate_config
    from rasidctl.method.trajectory import resolve

    level, pd_model, law = case
    config = load_config(law=law)  # the law's tuned values; the machine is the configured plant (not ff's tuned model)
    result = simulate_config(config, level, resolve("55mm", config), load_config().plant, pd_model, controller=law)
    digest = hashlib.sha256()
    for array in (result.state, result.force, result.setpoint, getattr(result, "estimate", np.zeros(0))):
        digest.update(np.ascontiguousarray(array).tobytes())
    return name, {"arrays_sha256": digest.hexdigest(), "metrics": json.loads(json.dumps(result.metrics, default=str))}


def delay_cases() -> dict:
    return {f"delay/{law}/{ms}ms/{'pred' if comp else 'nopred'}": (law, ms, comp)
            for law in ("vsc", "vsc-paper", "lqr") for ms in (0.3, 2.0, 2.5) for comp in (True, False)}


def run_delay(case: tuple) -> dict:
    from rasidctl.config import load_config
    from rasidctl.studies.delay import delay_run
    from rasidctl.method.trajectory import resolve

    law, ms, compensate = case
    config = load_config(law=law)
    return delay_run(config, resolve("55mm", config), law, ms * 1e-3, compensate, load_config().plant)


def pin(jobs: int) -> dict:
    out = {}
    with ThreadPoolExecutor(jobs) as pool:
        for name, entry in pool.map(lambda item: run_daemon(*item), daemon_cases().items()):
            out[name] = entry
            print(f"{name:28s} {entry.get('tip_mse_mm2', entry.get('error'))}", file=sys.stderr)
    with ThreadPoolExecutor(jobs) as pool:
        for name, entry in pool.map(lambda item: item[1][0](item[0], item[1][1]), recording_cases().items()):
            out[name] = entry
            print(f"{name:28s} {'error' if 'error' in entry else 'ok'}", file=sys.stderr)
    for name, case in offline_cases().items():
        out[name] = run_offline(name, case)[1]
        print(f"{name:28s} {out[name]['metrics'].get('tip_mse_mm2')}", file=sys.stderr)
    for name, case in delay_cases().items():
        out[name] = run_delay(case)
        print(f"{name:28s} {out[name]['tip_mse_mm2']}", file=sys.stderr)
    return out


def compare(before: dict, after: dict) -> int:
    differ = 0
    for name in sorted(set(before) | set(after)):
        if before.get(name) != after.get(name):
            differ += 1
            print(f"DIFFERS {name}:\n  before {before.get(name)}\n  after  {after.get(name)}")
    print(f"{len(set(before) | set(after))} entries, {differ} differ")
    return 1 if differ else 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", help="write the pin of this tree to this JSON file")
    parser.add_argument("--compare", nargs=2, metavar=("BEFORE", "AFTER"))
    parser.add_argument("--jobs", type=int, default=2, help="lockstep runs at once (default 2)")
    parser.add_argument("--exclude-columns", default="", metavar="A,B",
                        help="recording columns to leave out of the hash (columns the change adds)")
    args = parser.parse_args()
    if args.compare:
        with open(args.compare[0]) as a, open(args.compare[1]) as b:
            return compare(json.load(a), json.load(b))
    if not args.out:
        parser.error("give --out FILE or --compare BEFORE AFTER")
    EXCLUDED_COLUMNS.update(c for c in args.exclude_columns.split(",") if c)
    data = pin(max(1, min(args.jobs, 8)))
    with open(args.out, "w") as f:
        json.dump(data, f, indent=1, sort_keys=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
