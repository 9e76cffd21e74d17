"""The unit's own ExecStart= command line drives the emulator to the end.

``rasid-sim --clock lockstep --pty-link PATH`` stands in for the drive at
/dev/rasid; the example production configuration is used as installed,
with only its device path pointed at that link; the command line is read
from deploy/rasidctl.service and expanded as systemd would, with the
environment systemd gives it (STATE_DIRECTORY, NOTIFY_SOCKET, WATCHDOG_USEC)
and, as root, inside the approximation of the unit's sandbox that
``unit_exec.py`` builds (no network, read-only file system but the state
directory, /proc subset, no capabilities but the two standing in for the
unit's rlimits, MemoryDenyWriteExecute, SCHED_FIFO 50, UMask).
"""

from __future__ import annotations

import json
import os
import socket
import stat
import subprocess
import threading
import sys
import time
from pathlib import Path

import pytest
from unitfile import EXAMPLE_CONFIG, INSTALLED_BINARY, INSTALLED_CONFIG, UNIT, exec_start, load_unit

from rasidctl.output.recording import read_csv

HERE = Path(__file__).resolve().parent


@pytest.fixture
def drive(tmp_path):
    """rasid-sim in lockstep on a pty, reachable as ``tmp_path/rasid`` (like /dev/rasid)."""
    link = tmp_path / "rasid"
    config = tmp_path / "sim.yaml"
    config.write_text("clock:\n  lockstep_timeout: 2.0\n")  # a scoring run on a shared machine
    sim = subprocess.Popen([sys.executable, "-m", "sim_device", "--clock", "lockstep", "--config", str(config),
                            "--pty-link", str(link)], stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, text=True)
    assert sim.stdout.readline().startswith("/dev/pts/")  # the pty is there once it prints it
    yield link
    if sim.poll() is None:
        sim.terminate()
    sim.communicate(timeout=30)


def installed_layout(tmp_path, drive) -> dict:
    """The motion PC's paths, in tmp_path: the config with its device pointed at the emulator."""
    text = EXAMPLE_CONFIG.read_text()
    assert text.count("device: /dev/rasid ") == 1
    config = tmp_path / "etc-rasidctl-config.yaml"
    config.write_text(text.replace("device: /dev/rasid ", f"device: {drive} "))
    state = tmp_path / "var-lib-rasidctl"
    state.mkdir(mode=0o750)
    binary = str(Path(sys.executable).with_name("rasidctl"))
    return {"config": str(config), "state": state, "binary": binary}


def unit_command(layout: dict) -> list:
    argv = exec_start(load_unit(), {"STATE_DIRECTORY": str(layout["state"])})
    assert argv[0] == INSTALLED_BINARY and INSTALLED_CONFIG in argv
    return [layout["binary"] if a == INSTALLED_BINARY else layout["config"] if a == INSTALLED_CONFIG else a
            for a in argv]


def test_the_units_exec_start_runs_the_example_config_to_completion_in_its_sandbox(tmp_path, drive):
    layout = installed_layout(tmp_path, drive)
    command = unit_command(layout)
    notify_path = str(tmp_path / "notify")
    notify = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    notify.bind(notify_path)
    notify.settimeout(0.05)
    sandboxed = os.geteuid() == 0
    if not sandboxed and os.environ.get("CI"):
        pytest.fail("CI runs as root; the sandbox needs it")
    if sandboxed:
        command = [sys.executable, str(HERE / "unit_exec.py"), str(UNIT), str(layout["state"]), "--", *command]
    env = {**os.environ, "NOTIFY_SOCKET": notify_path, "WATCHDOG_USEC": "2000000"}
    # read the socket while the unit runs, as systemd does: a datagram socket
    # queues only net.unix.max_dgram_qlen (10) messages, and a sender finding
    # it full loses the message (the final BARRIER=1 first)
    received: list = []
    done = threading.Event()

    def listen() -> None:
        while not done.is_set():
            try:
                received.append(notify.recv(4096).decode())
            except TimeoutError:
                pass

    listener = threading.Thread(target=listen, daemon=True)
    listener.start()
    try:
        proc = subprocess.run(command, env=env, capture_output=True, text=True, timeout=180,
                              stdin=subprocess.DEVNULL)
    finally:
        time.sleep(0.2)  # the last datagrams
        done.set()
        listener.join(5)
        notify.close()
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = json.loads(proc.stdout)  # --json: one object, into the journal
    assert summary["exit_reason"] == "trajectory complete"
    assert summary["ticks"] > 2500 and summary["missed_ticks"] == 0
    # the example config's real-time settings are all granted by the unit
    assert summary["realtime"]["refused"] == [], summary["realtime"]
    assert summary["realtime"]["scheduling"] == "SCHED_FIFO 50"
    assert summary["realtime"]["locked_kib"] > 0
    # telemetry: one recording and one summary per run in the StateDirectory
    record = Path(summary["record"])
    assert record.parent == layout["state"] and record.name.startswith("run-") and record.suffix == ".csv"
    assert len(read_csv(record)["tick"]) == summary["telemetry_rows"] == summary["ticks"]
    assert json.loads(record.with_suffix(".json").read_text())["exit_reason"] == "trajectory complete"
    if sandboxed:
        assert stat.S_IMODE(record.stat().st_mode) == 0o640  # UMask=0027
    # systemd heard the whole story
    assert any(m.startswith("READY=1") for m in received) and "WATCHDOG=1" in received
    assert received[-2:] == ["STATUS=exit: trajectory complete (code 0)", "BARRIER=1"]


def test_a_second_run_keeps_the_first_runs_telemetry(tmp_path, drive):
    layout = installed_layout(tmp_path, drive)
    first = layout["state"] / "run-20000101T000000Z.csv"
    first.write_text("kept\n")
    command = unit_command(layout) + ["--cycles", "1"]
    proc = subprocess.run(command, capture_output=True, text=True, timeout=180, stdin=subprocess.DEVNULL,
                          env={**os.environ, "NOTIFY_SOCKET": ""})
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert first.read_text() == "kept\n"
    assert len(list(layout["state"].glob("run-*.csv"))) == 2


def test_the_dry_run_of_the_operations_guide_runs_the_installed_config_on_the_emulator(tmp_path):
    # docs/operations.md, "Dry run": the production config, --emulator, nothing else changed
    start = time.monotonic()
    proc = subprocess.run([sys.executable, "-m", "rasidctl", "run", "--config", str(EXAMPLE_CONFIG), "--emulator",
                           "--clock", "lockstep", "--json"], capture_output=True, text=True, timeout=180,
                          stdin=subprocess.DEVNULL)
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = json.loads(proc.stdout)
    assert summary["exit_reason"] == "trajectory complete"
    assert summary["scored_on"] == "emulator ground truth" and summary["max_tip_error_mm"] < 1.0
    assert time.monotonic() - start < 120


def test_emulator_and_device_flags_exclude_each_other():
    proc = subprocess.run([sys.executable, "-m", "rasidctl", "run", "--emulator", "--device", "/dev/rasid"],
                          capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL)
    assert proc.returncode == 2
    assert proc.stderr.strip() == "rasidctl run: error: --emulator and --device exclude each other"
