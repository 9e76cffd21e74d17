"""The daemon against the emulator over a real pty (lockstep clock): runs,
faults, signals, bad starts."""

from __future__ import annotations

import json
import os
import pty
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from replaying import assert_replays_exactly, run_replay

from rasidctl.errors import ExitCode
from rasidctl.runtime.framelog import FrameLogReader
from rasidctl.output.recording import read_csv

LOCKSTEP = ("--clock", "lockstep")


def assert_complete_recording(path, minimum_rows=10):
    data = read_csv(path)
    assert len(data["tick"]) >= minimum_rows
    assert all(len(v) == len(data["tick"]) for v in data.values())
    return data


def test_55mm_trajectory_completes_and_the_tip_follows_within_band(daemon, tmp_path):
    record = tmp_path / "run.csv"
    code, summary, err = daemon("--trajectory", "55mm", *LOCKSTEP, "--record", str(record))
    assert code == 0, err[-2000:]
    assert summary["exit_reason"] == "trajectory complete"
    assert summary["scored_on"] == "emulator ground truth"
    # lockstep, vsc with its tuned values (1.22e-7 mm^2, 0.00122 mm; a loaded machine can move the
    # start by a tick: 2 %): the band is +-20 %, so a regression to the paper's law (0.014 mm^2), to
    # the untuned law (2.59e-7 mm^2, 0.00177 mm) or any real loss fails
    assert 0.00097 < summary["max_tip_error_mm"] < 0.00146
    assert 0.98e-7 < summary["tip_mse_mm2"] < 1.46e-7
    assert summary["peak_force_N"] <= 100.0
    assert summary["missed_ticks"] == 0
    assert summary["ticks"] > 2500
    data = assert_complete_recording(record, 2500)
    assert data["x2"].max() == pytest.approx(0.055, abs=1e-3)  # reached the far end
    # the recording draws as a paper-style figure
    png = tmp_path / "run.png"
    proc = subprocess.run([sys.executable, "-m", "rasidctl", "plot", str(record), "-o", str(png)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # plot scores exactly as the summary: the same ticks, the true tip, the same definition
    assert f"max tip error {summary['max_tip_error_mm']:.12g} mm" in proc.stdout
    assert f"tip MSE {summary['tip_mse_mm2']:.12g} mm^2 (true tip, {summary['scored_ticks']} ticks)" in proc.stdout
    # every column of a row is its own tick's: the estimate follows the reference of that tick
    run = data["scored"] == 1
    assert 1e3 * np.max(np.abs(data["x2"][run] - data["x_d"][run])) < 1.0
    assert np.max(np.abs(data["force"])) <= 100.0 and np.max(np.abs(data["force"])) == pytest.approx(
        summary["peak_force_N"], abs=5.0)  # applied (reported), not the command


def test_sim_seed_picks_the_emulators_noise_and_its_default_is_the_emulators_own(daemon):
    runs = {}
    for seed in (None, "1", "2"):
        code, summary, stderr = daemon("--trajectory", "10mm", "--cycles", "1", *LOCKSTEP,
                                       *(["--sim-seed", seed] if seed else []))
        assert code == 0, stderr[-2000:]
        runs[seed] = summary["tip_mse_mm2"]
    assert runs["1"] == runs[None]  # bit for bit: the emulator's default seed is 1
    assert runs["2"] != runs["1"]


def test_pd_paper_baseline_runs_the_same_trajectory(daemon):
    code, summary, err = daemon("--trajectory", "55mm", "--cycles", "1", *LOCKSTEP, "--controller", "pd-paper")
    assert code == 0, err[-2000:]
    assert 0.2 < summary["max_tip_error_mm"] < 2.0


def test_byte_corruption_is_counted_and_survived(daemon):
    code, summary, err = daemon("--cycles", "1", *LOCKSTEP, "--sim-fault", "corrupt:rate=0.0005")
    assert code == 0, err[-2000:]
    assert summary["link"]["crc_errors"] > 0


def test_dropped_sensor_frames_are_counted_as_missed_ticks(daemon):
    code, summary, err = daemon("--cycles", "1", *LOCKSTEP, "--sim-fault", "drop:type=SENSOR,rate=0.01")
    assert code == 0, err[-2000:]
    assert summary["missed_ticks"] > 0


def test_a_stall_beyond_the_link_timeout_trips_link_lost(daemon, tmp_path):
    record = tmp_path / "run.csv"
    code, summary, err = daemon("--cycles", "1", *LOCKSTEP, "--sim-fault", "stall:at=0.6,ms=600",
                                "--record", str(record))
    assert code == ExitCode.LINK_LOST, err[-2000:]
    assert "link lost" in summary["exit_reason"]
    assert '"event": "trip"' in err and "post-mortem" in err
    assert_complete_recording(record)


def test_a_disconnect_trips_link_lost(daemon, tmp_path):
    record = tmp_path / "run.csv"
    code, summary, err = daemon("--cycles", "1", *LOCKSTEP, "--sim-fault", "disconnect:at=0.8", "--record", str(record))
    assert code == ExitCode.LINK_LOST, err[-2000:]
    assert_complete_recording(record)


def test_a_drive_fault_trips_with_its_code_and_name(daemon, tmp_path):
    record = tmp_path / "run.csv"
    code, summary, err = daemon("--cycles", "1", *LOCKSTEP, "--sim-fault", "fault:at=0.7,code=OVERCURRENT",
                                "--record", str(record))
    assert code == ExitCode.DRIVE_FAULT, err[-2000:]
    assert any("OVERCURRENT" in fault for fault in summary["faults"])
    assert_complete_recording(record)


def test_a_far_too_heavy_tip_trips_a_safety_monitor_not_a_crash(daemon):
    code, summary, err = daemon("--cycles", "1", *LOCKSTEP, "--controller", "vsc-paper", "--true", "m2=3.6")
    assert code in (ExitCode.FOLLOWING_ERROR, ExitCode.SATURATION, ExitCode.ESTIMATOR,
                    ExitCode.TRAVEL_LIMIT, ExitCode.SPEED_LIMIT), (code, summary, err[-2000:])
    assert "Traceback" not in err


def test_sigterm_mid_move_stops_in_a_controlled_way_and_exits_0(tmp_path):
    record = tmp_path / "run.csv"
    proc = subprocess.Popen(
        [sys.executable, "-m", "rasidctl", "run", "--json", "--clock", "lockstep", "--cycles", "3",
         "--record", str(record)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:  # wait until it is moving
        time.sleep(0.2)
        if record.exists() and len(record.read_text().splitlines()) > 900:
            break
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err[-2000:]
    summary = json.loads(out)
    assert summary["exit_reason"] == "stopped by SIGTERM"
    data = assert_complete_recording(record, 900)
    # the last rows are the controlled stop (phase code of 'stopping' = 3) and at rest
    assert 3 in set(data["phase"][-50:].astype(int))
    # jerk-limited and tracked by the law: the true tip stays on the stop's reference,
    # and the stop ends with base and tip at rest (docs/reliability.md)
    stopping = data["phase"] == 3
    assert 1e3 * np.max(np.abs(data["true_x2"][stopping] - data["x_d"][stopping])) < 0.2
    assert summary["stop"]["abandoned"] is None and summary["peak_force_N"] < 100.0
    assert abs(data["true_x1"][-1] - data["true_x1"][-11]) < 5e-6  # at rest over the last 10 ms
    # the summary and plot score the trajectory up to where the signal left it, on the same ticks
    from rasidctl.commands.plot import score

    scores, source, ticks = score(data)
    assert source == "true tip" and ticks == summary["scored_ticks"]
    assert scores["max_tip_error_mm"] == summary["max_tip_error_mm"] and scores["tip_mse_mm2"] == summary["tip_mse_mm2"]
    assert not np.any(data["scored"][stopping] == 1)  # the stop itself is not scored as tracking
    assert abs(data["v1"][~np.isnan(data["v1"])][-1]) < 0.05
    # its frame log replays exactly, through the stop the signal asked for
    code, result, err = run_replay(record)
    assert code == 0, err[-2000:]
    assert_replays_exactly(result, summary)
    assert result["exit_reason"] == "stopped by SIGTERM"
    with FrameLogReader(record.with_suffix(".frames")) as log:
        assert sum(kind == "Q" for kind, _ in log.records()) == 1


# ---------------------------------------------------------------- bad starts

def test_a_missing_device_is_refused_with_code_10(daemon):
    code, summary, err = daemon("--device", "/dev/does-not-exist")
    assert code == ExitCode.DEVICE
    assert "no such device" in summary["exit_reason"]
    assert "Traceback" not in err


def test_a_regular_file_as_device_is_refused_with_code_10(daemon, tmp_path):
    path = tmp_path / "not-a-tty"
    path.write_text("x")
    code, summary, err = daemon("--device", str(path))
    assert code == ExitCode.DEVICE and "not a character device" in summary["exit_reason"]


def test_a_silent_device_times_out_the_handshake_with_code_11(daemon, tmp_path):
    master, slave = pty.openpty()
    name = os.ttyname(slave)
    os.close(slave)  # only the master stays open: the daemon is the tty's one user
    try:
        config = tmp_path / "c.yaml"
        config.write_text("runtime:\n  handshake_timeout: 0.5\n")
        code, summary, err = daemon("--device", name, "--config", str(config))
    finally:
        os.close(master)
    assert code == ExitCode.HANDSHAKE_TIMEOUT
    assert "no HELLO_ACK" in summary["exit_reason"]


def test_a_device_another_process_has_open_is_refused_busy_with_code_10_naming_it(daemon, tmp_path):
    master, slave = pty.openpty()  # this test process holds the slave open, like a terminal program would
    try:
        code, summary, err = daemon("--device", os.ttyname(slave))
    finally:
        os.close(master)
        os.close(slave)
    assert code == ExitCode.DEVICE and "busy" in summary["exit_reason"]
    assert f"PID {os.getpid()}" in summary["exit_reason"]
    assert "Traceback" not in err


def test_a_drive_with_other_pd_gains_is_refused_with_code_12(daemon, tmp_path):
    """A drive set up on its own (rasid-sim with its default gains, as a real drive is set up
    by its own tool) against a host configured for other gains: refused before ENABLE.
    (The built-in emulator is given the host's gains, so it cannot disagree.)"""
    config = tmp_path / "c.yaml"
    config.write_text("pd:\n  kp: 120000\n")
    sim = subprocess.Popen(
        [sys.executable, "-m", "sim_device", "--clock", "lockstep"],
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, start_new_session=True,
    )
    try:
        pty_path = sim.stdout.readline().strip()
        code, summary, err = daemon("--config", str(config), "--device", pty_path)
    finally:
        sim.terminate()
        sim.wait(timeout=30)
    assert code == ExitCode.INCOMPATIBLE, err[-2000:]
    assert "kp: drive announces 150000 N/m, configuration says 120000 N/m" in summary["exit_reason"]
    assert "Traceback" not in err


def test_an_invalid_config_is_refused_with_code_2_and_nothing_started(daemon, tmp_path):
    config = tmp_path / "c.yaml"
    config.write_text("runtime:\n  link_timeout: -1\n")
    code, summary, err = daemon("--config", str(config))
    assert code == ExitCode.USAGE and summary is None
    assert err.strip().endswith("runtime.link_timeout: expected a number > 0 [s], got -1")


def test_emulator_options_with_a_device_are_refused(daemon):
    code, summary, err = daemon("--device", "/dev/ttyS0", "--true", "m2=3")
    assert code == ExitCode.USAGE and "emulator only" in err


# ------------------------------------------------- each monitor on its cause

def _config(tmp_path, text):
    path = tmp_path / "limits.yaml"
    path.write_text(text)
    return str(path)


def test_a_move_beyond_the_travel_is_refused_before_anything_starts(daemon, tmp_path):
    """The planned motion with its worst-case stops is checked first (the travel
    monitor itself trips in-process: tests/rasidctl/runtime/test_runtime_loop.py)."""
    config = _config(tmp_path, "runtime:\n  travel: [-0.02, 0.03]\n")
    code, summary, err = daemon("--cycles", "1", *LOCKSTEP, "--config", config)
    assert code == ExitCode.USAGE and summary is None, err[-2000:]
    assert "beyond the travel limit +30 mm (runtime.travel" in err
    assert "emulator started" not in err


def test_the_trajectory_100mm_is_refused_naming_the_first_tick_and_the_limit(daemon):
    code, summary, err = daemon("--trajectory", "100mm", *LOCKSTEP)
    assert code == ExitCode.USAGE and "at tick 347 (0.347 s into the move)" in err
    assert "+80 mm" in err and "Traceback" not in err


def test_a_move_faster_than_the_speed_limit_is_refused_before_anything_starts(daemon, tmp_path):
    config = _config(tmp_path, "runtime:\n  speed_limit: 0.2\n")
    code, summary, err = daemon("--cycles", "1", *LOCKSTEP, "--config", config)
    assert code == ExitCode.USAGE and "exceeds runtime.speed_limit 0.2 m/s" in err


def test_the_saturation_monitor_trips_when_the_real_base_is_heavier_than_the_model(daemon, tmp_path):
    """The plan needs 57.5 N on the model; a base of 20 kg instead of 8 needs about twice
    that, beyond the 100 N amplifier: the plan passes, the force saturates, the monitor trips."""
    config = _config(tmp_path, "runtime:\n  saturation_limit: 0.005\n  tip_error_limit: 0.05\n"
                               "  base_error_limit: 0.01\n")
    code, summary, err = daemon("--cycles", "1", *LOCKSTEP, "--config", config, "--true", "m1=20")
    assert code == ExitCode.SATURATION, err[-2000:]
    assert "force at the 100 N limit" in summary["exit_reason"]


def test_a_silent_camera_trips_when_the_policy_says_so(daemon, tmp_path):
    config = _config(tmp_path, "runtime:\n  camera_stale: 0.2\n  camera_stale_policy: trip\n")
    code, summary, err = daemon("--cycles", "1", *LOCKSTEP, "--config", config, "--sim-fault", "nodetect:rate=1")
    assert code == ExitCode.CAMERA_STALE, err[-2000:]


def test_the_run_survives_the_drive_tick_counter_wrapping_past_2_to_the_32(daemon, tmp_path):
    """The drive's uint32 tick wraps ~1.3 s into the run (49 days of uptime)."""
    config = tmp_path / "wrap.yaml"
    config.write_text("drive:\n  start_tick: 4294966000\nclock:\n  lockstep_timeout: 2.0\n")
    sim = subprocess.Popen(
        [sys.executable, "-m", "sim_device", "--clock", "lockstep", "--config", str(config)],
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, start_new_session=True,
    )
    try:
        pty_path = sim.stdout.readline().strip()
        code, summary, err = daemon("--device", pty_path, "--cycles", "1")
    finally:
        sim.terminate()
        sim.wait(timeout=30)
    assert code == 0, err[-2000:]
    assert summary["exit_reason"] == "trajectory complete"
    assert summary["missed_ticks"] == 0 and summary["ticks"] > 1300  # past the wrap


@pytest.mark.parametrize("spec", ["bogus", "stall:at=0.1", "drop:rate=2", "corrupt:rate=0.1,dir=sideways"])
def test_a_malformed_sim_fault_is_bad_input_2_before_the_emulator_starts(daemon, spec):
    code, summary, err = daemon("--sim-fault", spec, *LOCKSTEP)
    assert code == ExitCode.USAGE and summary is None
    assert len(err.strip().splitlines()) == 1 and "--sim-fault" in err
    assert "emulator started" not in err and "Traceback" not in err
