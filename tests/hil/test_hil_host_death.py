"""The drive after the host dies: rasid-sim and ``rasidctl run --device`` as
real processes over a real pty, the host SIGKILLed mid-move.

What must hold (docs/emulator.md §2 "Safe stop", §4 "After the host"): the
drive makes its own safe stop -- within the documented distance, the force
within the limit --, ends DISABLED/FAULT at rest, the base does not drift
away after power-off, the truth file is complete to the end, and rasid-sim
exits by itself (when nothing holds the pty open). ``python
tests/hil/test_hil_host_death.py`` prints the measurements of
docs/emulator.md for a few kills instead.

The kill is timed on the host's own stats lines (``runtime.stats_interval``
10 ms, 2 ms in lockstep; ``x2_mm`` of the estimate): the host is killed on its first line in
the run phase with the tip within ``KILL_WINDOW`` -- mid-move, near the top
speed of the 55 mm preset (0.41 m/s), on whichever of the four passes
(2 cycles out and back) a stats line falls into it.
"""

from __future__ import annotations

import errno
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from firmware_protocol import DriveState
from sim_device.config import load_config, with_changes
from sim_device.stopsweep import bound, host_death_bound
from sim_device.truth import read_truth

#: Kill the host once its tip estimate lies in this window [mm] (55 mm move: mid-way = top speed).
KILL_WINDOW = (15.0, 40.0)
#: The embedded emulator's realtime watchdog (rasidctl/runtime/emulator.py).
WATCHDOG_TICKS = 20
#: Setpoints the host schedules ahead: runtime.setpoint_lead + runtime.bridge_ticks.
HOST_LEAD = 15
#: Generous timeouts that detect a hang, never a speed [s].
HANG = 60.0
#: Largest drift of the base after power-off we accept over the linger [m].
DRIFT_LIMIT = 50e-6
#: Largest centre-of-mass speed at power-off [m/s] (frictionless: it drifts at that speed).
COM_SPEED_LIMIT = 0.5e-3
OFF = (int(DriveState.DISABLED), int(DriveState.FAULT))


class Run:
    """rasid-sim + rasidctl run --device, the host killed mid-move."""

    def __init__(self, tmp: Path, clock: str = "realtime", hold_pty: bool = False,
                 kill_window: tuple | None = KILL_WINDOW, sim_signal_window: tuple | None = None,
                 cwd: str | None = None) -> None:
        self.tmp = tmp
        sim_cfg = tmp / "sim.yaml"
        linger = "  linger: 0.3\n" if cwd is None else ""   # an old emulator has no such key
        if clock == "lockstep":
            sim_cfg.write_text("clock:\n  lockstep_timeout: 2.0\n" + linger)
        else:
            sim_cfg.write_text(f"drive:\n  watchdog_ticks: {WATCHDOG_TICKS}\nclock:\n" + linger)
        host_cfg = tmp / "host.yaml"
        # lockstep runs several ticks per ms: stats lines close enough to catch mid-move
        interval = 0.002 if clock == "lockstep" else 0.01
        host_cfg.write_text(f"runtime:\n  link_timeout: 0.25\n  stats_interval: {interval}\n")
        self.truth_path = tmp / "truth.csv"
        self.sim = subprocess.Popen(
            [sys.executable, "-m", "sim_device", "--clock", clock, "--config", str(sim_cfg),
             "--truth", str(self.truth_path)], cwd=cwd,
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL)
        self.pty = self.sim.stdout.readline().strip()
        assert self.pty.startswith("/dev/"), self.sim.stderr.read()
        self.holder = None
        self.holder_error: int | None = None
        self.host = subprocess.Popen(
            [sys.executable, "-m", "rasidctl", "run", "--device", self.pty, "--config",
             str(host_cfg), "--json", "--trajectory", "55mm"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL)
        self.host_lines: list[str] = []
        self.killed_at: float | None = None
        self.x2_at_kill: float | None = None
        lo, hi = kill_window if kill_window is not None else sim_signal_window
        for line in self.host.stderr:
            self.host_lines.append(line)
            if hold_pty and self.holder is None and '"event": "enabled"' in line:
                # another process keeps the pty open (no hang-up when the host dies): it
                # can only open it past the daemon's TIOCEXCL with privileges
                try:
                    self.holder = os.open(self.pty, os.O_RDWR | os.O_NOCTTY)
                except OSError as exc:  # unprivileged: TIOCEXCL refuses it, the case cannot arise
                    self.holder, self.holder_error = -1, exc.errno
            if '"event": "stats"' not in line:
                continue
            stats = json.loads(line)
            if stats.get("phase") == "run" and lo <= (stats.get("x2_mm") or 0.0) <= hi:
                self.x2_at_kill = stats["x2_mm"]
                if kill_window is not None:
                    self.host.kill()
                else:
                    self.sim.send_signal(signal.SIGTERM)
                self.killed_at = time.monotonic()
                break
        # drain the rest (a dead host's pipe ends at once)
        self._drain = threading.Thread(target=lambda: self.host_lines.extend(self.host.stderr),
                                       daemon=True)
        self._drain.start()

    def wait_sim(self, timeout: float = HANG) -> float:
        """Wait for rasid-sim to exit by itself; returns the seconds it took."""
        _, self.sim_err = self.sim.communicate(timeout=timeout)
        return time.monotonic() - self.killed_at

    def terminate_sim(self) -> None:
        self.sim.send_signal(signal.SIGTERM)
        _, self.sim_err = self.sim.communicate(timeout=HANG)

    def close(self) -> None:
        if self.holder is not None and self.holder >= 0:
            os.close(self.holder)
            self.holder = None
        for proc in (self.host, self.sim):
            if proc.poll() is None:
                proc.kill()
                proc.communicate()

    def report(self) -> dict:
        return json.loads([ln for ln in self.sim_err.splitlines() if ln.startswith("{")][-1])


@pytest.fixture
def runs():
    made: list[Run] = []

    def start(*args, **kw) -> Run:
        r = Run(*args, **kw)
        made.append(r)
        return r

    yield start
    for r in made:
        r.close()


def analyse(truth: dict, report: dict, tick_rate: int = 1000) -> dict:
    """The stop on the truth file: from the drive's last host frame to the end."""
    cfg = load_config()
    ticks = truth["tick"]
    index = {t: i for i, t in enumerate(ticks)}
    stop = report.get("safe_stop")
    if stop is None:    # an emulator from before the safe stop (--sim-src): read the truth
        stopping = [i for i, st in enumerate(truth["state"]) if st == int(DriveState.STOPPING)]
        if not stopping:
            return {"no_stop": True, "final_state": truth["state"][-1], "final_v1": truth["v1"][-1]}
        stop = {"tick": ticks[stopping[0]], "v0": truth["v1"][stopping[0]], "a0": 0.0}
    i_stop = index[stop["tick"]]
    i_off = next(i for i in range(i_stop, len(ticks)) if truth["state"][i] in OFF)
    if report.get("host_last_frame_tick") in index:
        i_last = index[report["host_last_frame_tick"]]
    else:               # the old report has no such field: the last setpoint the host
        sp = truth["setpoint"]      # scheduled acted HOST_LEAD - 2 ticks after its last frame
        i_last = max(i for i in range(1, i_stop) if truth["state"][i] == 1 and sp[i] != sp[i - 1])
        i_last -= HOST_LEAD - 2
    x1, v1, v2, force = truth["x1"], truth["v1"], truth["v2"], truth["force"]
    s = 1.0 if v1[i_last] >= 0 else -1.0
    p = cfg.plant.params
    M = p.m1 + p.m2
    com = [a + p.m2 * p.r / (M * p.L) * (b - a) for a, b in zip(v1, v2)]
    lim = cfg.drive.force_limit
    return {
        "v_last_frame": v1[i_last], "a_est": stop["a0"], "v_est": stop["v0"],
        "ticks_last_frame_to_stop": i_stop - i_last,
        "distance_from_last_frame": max(s * (x - x1[i_last]) for x in x1[i_last:]),
        "distance_from_stop": max(s * (x - x1[i_stop]) for x in x1[i_stop:]),
        "peak_force_stop": max(abs(f) for f in force[i_stop:]),
        "ticks_at_limit_stop": sum(1 for f in force[i_stop:] if abs(f) >= lim - 1e-9),
        "peak_force_from_last_frame": max(abs(f) for f in force[i_last:]),
        "ticks_at_limit_from_last_frame": sum(1 for f in force[i_last:] if abs(f) >= lim - 1e-9),
        "ticks_to_off": i_off - i_stop,
        "drift_after_off": max(abs(x - x1[i_off]) for x in x1[i_off:]),
        "linger_ticks": len(ticks) - 1 - i_off,
        "com_speed_off": com[i_off],
        "final_state": truth["state"][-1], "final_v1": v1[-1],
        "max_deflection_stop": max(abs(b - a) for a, b in zip(x1[i_stop:], truth["x2"][i_stop:])),
        "bound_from_stop": bound(cfg, stop["v0"], stop["a0"]),
    }


def _assert_truth_complete(path: Path, report: dict) -> dict:
    lines = path.read_text().splitlines()
    assert lines[0].startswith("tick,t,x1") and all(len(ln.split(",")) == len(lines[0].split(",")) for ln in lines)
    truth = read_truth(path)
    assert len(truth["tick"]) == report["truth_rows"] == report["ticks"]
    assert all(b == a + 1 for a, b in zip(truth["tick"], truth["tick"][1:]))
    return truth


def _assert_safe_stop(m: dict, report: dict) -> None:
    lim = load_config().drive.force_limit
    assert m["distance_from_stop"] <= m["bound_from_stop"]
    assert m["peak_force_stop"] <= lim and m["ticks_at_limit_stop"] <= 3
    assert m["final_state"] in OFF and abs(m["final_v1"]) < 1e-3
    assert report["safe_stop"]["at_rest"] is True
    assert m["linger_ticks"] >= 200 and m["drift_after_off"] < DRIFT_LIMIT
    assert abs(m["com_speed_off"]) < COM_SPEED_LIMIT


def test_host_killed_mid_move_the_drive_stops_safely_and_rasid_sim_exits(runs, tmp_path):
    run = runs(tmp_path)
    assert run.killed_at is not None, "".join(run.host_lines)[-2000:]
    run.wait_sim()
    assert run.sim.returncode == 0
    rep = run.report()
    assert rep["reason"] == "host disconnect" and rep["finish"]["complete"] is True
    assert rep["safe_stop"]["cause"] == "COMMS"                  # the port closed: at once
    truth = _assert_truth_complete(run.truth_path, rep)
    m = analyse(truth, rep)
    assert abs(m["v_last_frame"]) > 0.1, m                       # it was moving
    # the stop began in the tick the port closed (not after the schedule ran out)
    assert rep["safe_stop"]["tick"] == rep["finish"]["start_tick"]
    _assert_safe_stop(m, rep)
    # the emulated time from the kill to the exit is bounded by the stop itself
    d = load_config().drive
    assert rep["finish"]["ticks"] <= 1000 * (0.35 + d.stop_hold_max + 0.3) + 2


def test_host_killed_while_the_pty_stays_open_the_watchdog_stops_it_safely(runs, tmp_path):
    run = runs(tmp_path, hold_pty=True)        # something else keeps the pty open: no HUP
    assert run.killed_at is not None, "".join(run.host_lines)[-2000:]
    if os.getuid() != 0:  # only a privileged process can hold the daemon's tty open
        assert run.holder_error == errno.EBUSY
        return
    time.sleep(2.0)                            # long enough for the stop, not a speed claim
    assert run.sim.poll() is None              # nobody disconnected: it keeps serving
    run.terminate_sim()
    assert run.sim.returncode == 0
    rep = run.report()
    assert rep["safe_stop"]["cause"] == "WATCHDOG" and rep["state"] == "FAULT"
    truth = _assert_truth_complete(run.truth_path, rep)
    m = analyse(truth, rep)
    assert abs(m["v_last_frame"]) > 0.1, m
    cfg = with_changes(load_config(), drive={"watchdog_ticks": WATCHDOG_TICKS})
    assert m["distance_from_last_frame"] <= host_death_bound(cfg, m["v_last_frame"], 5.0, HOST_LEAD)
    # the watchdog window held the last target (protocol §9): the PD braked at
    # the force limit; the stop continues that braking and ramps it down to
    # stop_decel at stop_jerk -- only that ramp may still touch the limit
    d = load_config().drive
    ramp = max(0.0, abs(m["a_est"]) - d.stop_decel) / d.stop_jerk * 1000 + 3
    assert m["distance_from_stop"] <= m["bound_from_stop"]
    assert m["peak_force_stop"] <= d.force_limit and m["ticks_at_limit_stop"] <= ramp
    assert m["final_state"] == int(DriveState.FAULT) and abs(m["final_v1"]) < 1e-3
    assert rep["safe_stop"]["at_rest"] is True and abs(m["com_speed_off"]) < COM_SPEED_LIMIT


def test_host_killed_in_lockstep_the_drive_stops_free_running_and_rasid_sim_exits(runs, tmp_path):
    run = runs(tmp_path, clock="lockstep")
    assert run.killed_at is not None, "".join(run.host_lines)[-2000:]
    run.wait_sim()
    assert run.sim.returncode == 0
    rep = run.report()
    assert rep["clock"] == "lockstep" and rep["finish"]["complete"] is True
    assert rep["lockstep_timeouts"] == 0        # free-running: it waited for nobody
    truth = _assert_truth_complete(run.truth_path, rep)
    m = analyse(truth, rep)
    assert abs(m["v_last_frame"]) > 0.1, m
    _assert_safe_stop(m, rep)


def test_sigterm_to_rasid_sim_mid_move_completes_the_stop_then_exits(runs, tmp_path):
    run = runs(tmp_path, kill_window=None, sim_signal_window=KILL_WINDOW)
    assert run.killed_at is not None, "".join(run.host_lines)[-2000:]
    run.wait_sim()
    assert run.sim.returncode == 0
    rep = run.report()
    assert rep["reason"] == "sigterm" and rep["safe_stop"]["cause"] == "SHUTDOWN"
    assert rep["finish"]["complete"] is True and rep["state"] == "DISABLED"
    truth = _assert_truth_complete(run.truth_path, rep)
    m = analyse(truth, rep)
    assert abs(m["v_est"]) > 0.1, m
    _assert_safe_stop(m, rep)
    # bounded in emulated time: the profile (< 0.35 s at these speeds) + at most stop_hold_max + linger
    assert rep["finish"]["ticks"] <= 1000 * (0.35 + load_config().drive.stop_hold_max + 0.3) + 2
    run.host.wait(timeout=HANG)                # the host ends too (it lost its drive)
    assert run.host.returncode != 0


def measure(kind: str, sim_src: str | None = None) -> dict:  # pragma: no cover - a tool
    """One kill at the 55 mm preset's top speed (tip at 24-31 mm); the analysis as a dict.

    ``kind`` is ``closed`` (nothing else holds the pty) or ``held`` (the
    pty stays open: the watchdog path; rasid-sim is SIGTERMed 2 s later).
    ``sim_src``: run ``python -m sim_device`` from that source tree (a
    checkout from before the change, for the before/after table).
    """
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        run = Run(Path(tmp), hold_pty=kind == "held", kill_window=(24.0, 31.0), cwd=sim_src)
        try:
            if kind == "held":
                time.sleep(2.0)
                run.terminate_sim()
                exit_s = None
            else:
                try:
                    exit_s = run.wait_sim(timeout=2.0)
                except subprocess.TimeoutExpired:
                    run.terminate_sim()
                    exit_s = None
            rep = run.report()
            out = {"kind": kind, "reason": rep["reason"], "exit_after_kill_s": exit_s,
                   "truth_rows": rep["truth_rows"], "safe_stop": rep.get("safe_stop"),
                   "finish": rep.get("finish")}
            out.update(analyse(read_truth(run.truth_path), rep))
            return out
        finally:
            run.close()


if __name__ == "__main__":  # pragma: no cover
    import argparse

    ap = argparse.ArgumentParser(description="measure the drive's stop after a host SIGKILL")
    ap.add_argument("runs", nargs="?", type=int, default=3)
    ap.add_argument("--sim-src", help="source tree to run rasid-sim from (default: installed)")
    args = ap.parse_args()
    for _ in range(args.runs):
        for kind in ("closed", "held"):
            m = measure(kind, args.sim_src)
            print(json.dumps({k: (round(v, 6) if isinstance(v, float) else v) for k, v in m.items()}))
