"""``rasidctl commission`` end to end on the lockstep emulator, the true plant not told to the host.

The realistic drive (friction, k_f, a second mode, the accelerometer's bias and low-pass) with a
heavier tip (m2 2.953 kg, +15.8 %): identify, verify each law on it, write the best; the written
file runs the chosen law as verified, bit for bit. And the hostile ends: an existing --out, no law
accepted, a signal in the middle.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys

import pytest

from rasidctl.config import load_config

from daemon_process import run_daemon

DRIVE = ["--emulator", "--clock", "lockstep", "--sim-profile", "realistic", "--true", "m2=2.953"]
RASIDCTL = [sys.executable, "-m", "rasidctl"]


def _commission(*args, timeout=600):
    done = subprocess.run(RASIDCTL + ["commission", *DRIVE, *args], capture_output=True, text=True,
                          timeout=timeout, stdin=subprocess.DEVNULL)
    return done.returncode, (json.loads(done.stdout) if done.stdout.startswith("{") else None), done.stderr


@pytest.fixture(scope="module")
def commissioned(tmp_path_factory):
    work = tmp_path_factory.mktemp("commission")
    code, result, stderr = _commission("--controllers", "vsc,lqr,pd,shaper-ei", "--out", str(work / "machine.yaml"),
                                       "--json")
    assert code == 0, stderr[-3000:]
    return work, result, stderr


def test_commission_identifies_verifies_each_law_and_chooses_the_accepted_one_of_least_tip_error(commissioned):
    work, result, stderr = commissioned
    laws = {law["controller"]: law for law in result["laws"]}
    assert list(laws) == ["vsc", "lqr", "pd", "shaper-ei"] and result["measured_on"] == "emulator ground truth"
    accepted = {name: law for name, law in laws.items() if law["accepted"]}
    assert result["chosen"] == min(accepted, key=lambda name: accepted[name]["tip_mse_mm2"])
    for law in accepted.values():
        assert law["exit_code"] == 0 and law["force_limit_ticks"] == 0 and law["peak_force_N"] < 100.0
    assert result["drive"]["accel_bias"] == pytest.approx(0.1, rel=0.15)  # the drive's, not the beam's
    assert result["out"] == str(work / "machine.yaml")
    assert "commission: identifying" in stderr and "commission: lqr: full move (55mm)" in stderr


def test_the_written_file_runs_the_chosen_law_without_controller_exactly_as_verified(commissioned):
    work, result, _ = commissioned
    path = work / "machine.yaml"
    text = path.read_text()
    assert text.startswith("# rasidctl commission, ") and f"# chosen: {result['chosen']}" in text
    config = load_config(path)
    assert config.control.law == result["chosen"]
    assert config.plant.m2 == result["plant"]["m2"] and config.drive.accel_bias == result["drive"]["accel_bias"]
    code, summary, stderr = run_daemon("--trajectory", "55mm", *DRIVE[1:], "--config", str(path))
    assert code == 0, stderr[-2000:]
    chosen = next(law for law in result["laws"] if law["controller"] == result["chosen"])
    assert summary["controller"] == result["chosen"] and summary["tip_mse_mm2"] == chosen["tip_mse_mm2"]


def test_commission_never_writes_over_a_file_and_says_so_before_anything_moves(tmp_path):
    out = tmp_path / "taken.yaml"
    out.write_text("mine\n")
    code, result, stderr = _commission("--controllers", "lqr", "--out", str(out))
    assert code == 2 and out.read_text() == "mine\n"
    assert "taken.yaml" in stderr and "commission: identifying" not in stderr


def test_when_no_law_is_accepted_nothing_is_written_and_the_exit_code_says_why(tmp_path):
    out = tmp_path / "none.yaml"
    code, result, stderr = _commission("--controllers", "vsc", "--out", str(out), "--json")
    assert result["chosen"] is None and not out.exists()
    (vsc,) = result["laws"]
    assert not vsc["accepted"] and code == (vsc["exit_code"] or 25)  # a trip's code, else 25: at the limit


def test_a_signal_during_a_verification_stops_it_under_control_and_writes_nothing(tmp_path):
    out = tmp_path / "interrupted.yaml"
    proc = subprocess.Popen(RASIDCTL + ["commission", *DRIVE, "--controllers", "lqr,pd", "--cycles", "20",
                                        "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL)
    lines = []
    for line in proc.stderr:
        lines.append(line)
        if '"event": "enabled"' in line and '"controller": "lqr"' in line and '"trajectory": "55mm"' in line:
            os.kill(proc.pid, signal.SIGINT)  # lqr's full move is under way (enabled, in its loop)
            break
    stdout, rest = proc.communicate(timeout=120)
    stderr = "".join(lines) + rest
    assert proc.returncode == 130, stderr[-2000:]
    assert not out.exists() and "Traceback" not in stderr
    assert "SIGINT: stopped after identification; nothing written" in stderr
    ends = [json.loads(line) for line in stderr.splitlines() if line.startswith("{") and '"run end"' in line]
    # the run it interrupted made its controlled stop (or, signalled before its loop ran, ended unstarted)
    assert ends[-1]["cause"].startswith("stopped by SIGINT") or "SIGINT before" in ends[-1]["cause"], ends[-1]
    assert ends[-1]["exit_code"] == 0


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_during_the_identification_stops_its_experiment_under_control_and_writes_nothing(tmp_path, sig):
    out = tmp_path / "identifying.yaml"
    proc = subprocess.Popen(RASIDCTL + ["commission", *DRIVE, "--controllers", "lqr", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL)
    lines = []
    for line in proc.stderr:
        lines.append(line)
        if '"event": "enabled"' in line and '"controller": "pd-paper"' in line:  # the first experiment moves
            os.kill(proc.pid, sig)
            break
    _, rest = proc.communicate(timeout=120)
    stderr = "".join(lines) + rest
    assert proc.returncode == 130, stderr[-2000:]
    assert f"{sig.name}: stopped during the identification; nothing written" in stderr
    assert not out.exists() and "Traceback" not in stderr
    ends = [json.loads(line) for line in stderr.splitlines() if line.startswith("{") and '"run end"' in line]
    assert len(ends) == 1 and ends[0]["cause"] == f"stopped by {sig.name}" and ends[0]["exit_code"] == 0


def test_a_file_commissioned_on_the_emulator_over_a_named_device_says_the_device_was_not_verified(tmp_path):
    base = tmp_path / "production.yaml"
    base.write_text("runtime:\n  device: /dev/rasid\n")
    out = tmp_path / "machine.yaml"
    code, result, stderr = _commission("--config", str(base), "--controllers", "lqr", "--out", str(out), "--json")
    assert code == 0 and result["chosen"] == "lqr", stderr[-2000:]
    text = out.read_text()
    assert "# note: verified on the emulator only; runtime.device /dev/rasid below was not" in text
    assert load_config(out).runtime.device == "/dev/rasid"  # (the user's own value, kept)


def test_a_lost_link_during_a_verification_is_that_laws_verdict_and_nothing_is_written(tmp_path):
    # each run starts its own emulator, which closes the pty 20 s in: only the full move (22 cycles) gets there
    out = tmp_path / "lost.yaml"
    code, result, stderr = _commission("--controllers", "lqr", "--cycles", "22", "--sim-fault",
                                       "disconnect:at=20", "--out", str(out), "--json")
    assert code == 20, stderr[-2000:]  # no law accepted: the first one's trip code, link lost
    assert result["chosen"] is None and not out.exists() and "Traceback" not in stderr
    assert [(law["controller"], law["stage"], law["exit_code"]) for law in result["laws"]] == [("lqr", "full", 20)]
    assert result["laws"][0]["exit_reason"].startswith("link lost")
    assert "commission: lqr: link lost" in stderr


def test_a_lost_link_during_the_identification_ends_it_saying_so_and_nothing_is_written(tmp_path):
    out = tmp_path / "lost.yaml"
    code, result, stderr = _commission("--controllers", "lqr", "--sim-fault", "disconnect:at=5", "--out", str(out))
    assert code == 20 and not out.exists() and "Traceback" not in stderr
    last = stderr.strip().splitlines()[-1]
    assert last.startswith("rasidctl commission: error: the experiment did not complete: link lost"), last
    assert "its recording was not kept (--record-dir keeps it)" in last  # (not a path that is gone)


def test_a_signal_as_the_identification_starts_before_its_drive_is_enabled_is_a_stop_not_a_failed_fit(tmp_path):
    # (a review found it: the experiment's run ended "signal: SIGINT before the drive was enabled", which
    # commission took for an identification that failed, exit 4)
    out = tmp_path / "early.yaml"
    proc = subprocess.Popen(RASIDCTL + ["commission", *DRIVE, "--controllers", "lqr", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL)
    lines = []
    for line in proc.stderr:
        lines.append(line)
        if line.startswith("commission: identifying"):
            os.kill(proc.pid, signal.SIGINT)  # before (or as) the first experiment enables the drive
            break
    _, rest = proc.communicate(timeout=120)
    stderr = "".join(lines) + rest
    assert proc.returncode == 130, stderr[-2000:]
    assert "SIGINT: stopped during the identification; nothing written" in stderr
    assert not out.exists() and "Traceback" not in stderr
