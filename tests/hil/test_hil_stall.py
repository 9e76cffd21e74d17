"""Host stalls against the drive's plan (protocol 1.1, issue 17): real processes, a real pty.

* lockstep: the emulator holds the host's frames for 200 ms mid-move
  (``hostpause``); the run completes, the error bounded -- and without the
  plan (``runtime.plan_ticks: 0``, the 1.0 bridge) the same pause ends the run;
* realtime: the README's main command frozen with SIGSTOP three times for
  150 ms completes with exit 0;
* realtime: a host frozen for good mid-move leaves the drive on the plan for
  ``drive.host_silence``, then the drive's own safe stop, within
  :func:`sim_device.stopsweep.plan_death_bound`.

``python tests/hil/test_hil_stall.py N`` runs the SIGSTOP case N times and
prints one line per run (docs/reliability.md's figures come from
``tools/stall_study.py``).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from firmware_protocol import DriveState
from sim_device.config import load_config
from sim_device.stopsweep import bound, plan_death_bound
from sim_device.truth import read_truth

RASIDCTL = [sys.executable, "-m", "rasidctl"]
#: Generous timeouts that detect a hang, never a speed [s].
HANG = 120.0
OFF = (int(DriveState.DISABLED), int(DriveState.FAULT))


def _run(*args, config: Path | None = None) -> tuple[int, dict, str]:
    cmd = RASIDCTL + ["run", "--trajectory", "55mm", "--json", *args]
    if config is not None:
        cmd += ["--config", str(config)]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=HANG, stdin=subprocess.DEVNULL)
    return done.returncode, (json.loads(done.stdout) if done.stdout.strip() else {}), done.stderr


def test_a_200_ms_pause_of_the_hosts_frames_mid_move_costs_accuracy_not_the_run():
    code, summary, err = _run("--clock", "lockstep", "--sim-fault", "hostpause:at=1.2,ms=200")
    assert code == 0 and summary["exit_reason"] == "trajectory complete", err[-2000:]
    plan = summary["plan"]
    assert plan["stalls"] == 1 and 190 <= plan["longest_stall_ms"] <= 205, plan
    # bounded error: what feed-forward and the drive's PD give over 200 ms, then the loop again
    assert summary["max_tip_error_mm"] < 0.02 and summary["force_limit_ticks"] == 0, summary


def test_without_the_plan_the_same_pause_ends_the_run_in_the_drives_watchdog(tmp_path):
    config = tmp_path / "no-plan.yaml"
    config.write_text("runtime:\n  plan_ticks: 0\n")  # the 1.0 bridge: 15 ticks scheduled ahead
    code, summary, err = _run("--clock", "lockstep", "--sim-fault", "hostpause:at=1.2,ms=200", config=config)
    assert code == 21 and "WATCHDOG" in summary["exit_reason"], (code, summary.get("exit_reason"), err[-1500:])
    assert summary["plan"]["ticks_on_plan"] == 0


def _stall_run(stalls: int = 3, length: float = 0.15, spacing: float = 0.45) -> tuple[int, dict, str]:
    """The README's main command (realtime, default scheduling), SIGSTOPped ``stalls`` times mid-run."""
    proc = subprocess.Popen(RASIDCTL + ["run", "--trajectory", "55mm", "--json"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL)
    lines: list[str] = []
    for line in proc.stderr:
        lines.append(line)
        if '"event": "enabled"' in line:
            break
    drain = threading.Thread(target=lambda: lines.extend(proc.stderr), daemon=True)
    drain.start()
    time.sleep(0.5)  # settle (0.3 s) and into the move
    for _ in range(stalls):
        os.kill(proc.pid, signal.SIGSTOP)
        time.sleep(length)
        os.kill(proc.pid, signal.SIGCONT)
        time.sleep(spacing)
    out = proc.stdout.read()
    proc.wait(HANG)
    drain.join(5)
    return proc.returncode, (json.loads(out) if out.strip() else {}), "".join(lines)


def test_the_main_command_frozen_three_times_for_150_ms_completes_with_exit_0():
    code, summary, err = _stall_run()
    assert code == 0 and summary["exit_reason"] == "trajectory complete", err[-2000:]
    plan = summary["plan"]
    assert plan["stalls"] >= 3 and plan["longest_stall_ms"] >= 140, plan  # the freezes happened, on the plan
    assert summary["force_limit_ticks"] <= 3, summary


def frozen_host(tmp: Path, after: float = 0.7) -> dict:
    """rasid-sim + ``rasidctl run --device``, the host SIGSTOPped for good ``after`` s after
    ENABLE; rasid-sim SIGTERMed 2 s later. The drive's report and truth, measured."""
    cfg = load_config()
    truth_path = tmp / "truth.csv"
    sim = subprocess.Popen([sys.executable, "-m", "sim_device", "--clock", "realtime", "--truth", str(truth_path)],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL)
    host = None
    try:
        pty = sim.stdout.readline().strip()
        assert pty.startswith("/dev/"), sim.stderr.read()
        host = subprocess.Popen(RASIDCTL + ["run", "--device", pty, "--json", "--trajectory", "55mm"],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL)
        for line in host.stderr:
            if '"event": "enabled"' in line:
                break
        time.sleep(after)  # mid-move
        os.kill(host.pid, signal.SIGSTOP)
        time.sleep(2.0)  # the silence limit, the stop and its hold: long enough, not a speed claim
        sim.send_signal(signal.SIGTERM)
        _, sim_err = sim.communicate(timeout=HANG)
    finally:
        for proc in (host, sim):
            if proc is not None and proc.poll() is None:
                proc.kill()
                proc.communicate()
    report = json.loads([ln for ln in sim_err.splitlines() if ln.startswith("{")][-1])
    stop = report["safe_stop"]
    truth = read_truth(truth_path)
    index = {t: i for i, t in enumerate(truth["tick"])}
    i_last, i_stop = index[report["host_last_frame_tick"]], index[stop["tick"]]
    x1, sp, force = truth["x1"], truth["setpoint"], truth["force"]
    reach = max(abs(r - x1[i_last]) for r in sp[i_last:i_stop + 1])
    return {
        "report": report, "stop": stop, "truth": truth,
        "ticks_last_frame_to_stop": i_stop - i_last,
        "on_plan": sum(truth["on_plan"][i_last:i_stop]), "v_last_frame": truth["v1"][i_last],
        "plan_reach": reach, "travelled": max(abs(x - x1[i_last]) for x in x1[i_last:]),
        "stop_distance": max(abs(x - x1[i_stop]) for x in x1[i_stop:]),
        "stop_bound": bound(cfg, stop["v0"], stop["a0"]),
        "bound": plan_death_bound(cfg, reach, stop["v0"], stop["a0"]),
        "peak_force": max(abs(f) for f in force[i_last:]),
        "ticks_at_limit": sum(1 for f in force[i_last:] if abs(f) >= cfg.drive.force_limit - 1e-9),
    }


def test_a_host_frozen_for_good_leaves_the_drive_on_the_plan_then_its_safe_stop(tmp_path):
    cfg = load_config()
    m = frozen_host(tmp_path)
    report, stop, truth = m["report"], m["stop"], m["truth"]
    shown = {k: v for k, v in m.items() if k not in ("report", "truth")}
    assert stop["cause"] == "WATCHDOG" and report["state"] == "FAULT" and stop["at_rest"] is True, shown
    assert report["plan"]["host_silent_trips"] == 1 and report["plan"]["underruns"] == 0, report["plan"]
    silence = round(cfg.drive.host_silence * cfg.drive.tick_rate)
    # the silence limit, not the depth, ended it
    assert silence <= m["ticks_last_frame_to_stop"] <= silence + 5, shown
    # between the host's last frame and the stop the drive was on its plan (a few of its
    # last setpoints still acted first)
    assert m["on_plan"] >= m["ticks_last_frame_to_stop"] - 10, shown
    assert abs(m["v_last_frame"]) > 0.05, shown  # it was moving
    assert m["travelled"] <= m["bound"] and m["stop_distance"] <= m["stop_bound"], shown
    assert m["ticks_at_limit"] == 0, shown  # no stale target held at the force limit (the 1.0 window's 21-24 ticks)
    assert truth["state"][-1] in OFF and abs(truth["v1"][-1]) < 1e-3, shown

if __name__ == "__main__":  # pragma: no cover - a measurement, not a test
    import tempfile

    runs = int(sys.argv[1]) if len(sys.argv) > 1 else 3
    print("SIGSTOP 3 x 150 ms:")
    for _ in range(runs):
        rc, summary, _ = _stall_run()
        print(" ", rc, summary.get("exit_reason"), summary.get("max_tip_error_mm"), summary.get("peak_force_N"),
              summary.get("plan"))
    print("host frozen for good (mm, N):")
    for j in range(runs):
        m = frozen_host(Path(tempfile.mkdtemp()), after=0.55 + 0.1 * j)
        print(f"  v {m['v_last_frame']:+.3f} m/s, {m['ticks_last_frame_to_stop']} ticks to the stop, travelled "
              f"{1e3 * m['travelled']:.1f} (plan reach {1e3 * m['plan_reach']:.1f}, stop "
              f"{1e3 * m['stop_distance']:.2f} of {1e3 * m['stop_bound']:.2f}; bound {1e3 * m['bound']:.1f}), "
              f"peak {m['peak_force']:.1f} N, {m['ticks_at_limit']} ticks at the limit")
