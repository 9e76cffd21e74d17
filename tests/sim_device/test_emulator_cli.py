"""``rasid-sim`` as a process: one-line refusals with exit 2, SIGTERM and host
disconnect exit 0 with a complete truth file, the pty symlink, realtime mode."""

from __future__ import annotations

import ast
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import sim_device
from sim_device.truth import HEADER, read_truth

from emulator_host import SIM, Sim


@pytest.mark.parametrize("args, expected", [
    (["--true", "mass=3"], "unknown parameter 'mass'"),
    (["--true", "m2=-1"], "expected a number > 0 [kg]"),
    (["--true", "m1=0"], "expected a number > 0 [kg]"),
    (["--fault", "drop:rate=1.5"], "out of range"),
    (["--fault", "explode:at=1"], "unknown fault kind"),
    (["--fault", "stall:at=1"], "stall needs ms"),
    (["--clock", "fast"], "invalid choice"),
    (["--bogus"], "unrecognized arguments"),
    (["--config", "/nonexistent/x.yaml"], "cannot read"),
    (["--seed", "-3"], "--seed"),
    # validated at start-up: these used to pass and crash at session open
    (["--fault", "stall:at=inf,ms=10"], "--fault stall:at=inf,ms=10: at='inf' out of range"),
    (["--fault", "disconnect:at=1e400"], "out of range"),
    (["--fault", "drop:rate=0.1,from=inf"], "from='inf' out of range"),
])
def test_bad_input_exits_2_with_one_line_and_no_traceback(args, expected):
    p = subprocess.run(SIM + args, capture_output=True, text=True, timeout=60)
    assert p.returncode == 2
    assert p.stdout == ""
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rasid-sim: error: "), p.stderr
    assert expected in lines[0] and "Traceback" not in p.stderr


def test_bad_config_key_exit_2_names_the_key_path(tmp_path):
    f = tmp_path / "bad.yaml"
    f.write_text("drive:\n  watchdog: 5\n")
    p = subprocess.run(SIM + ["--config", str(f)], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and f"{f}: drive.watchdog: unknown key" in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1


def test_sigterm_exits_0_with_a_complete_truth_file_and_removes_the_link(tmp_path):
    truth, link = tmp_path / "truth.csv", tmp_path / "rasid"
    s = Sim(["--clock", "realtime", "--truth", str(truth), "--pty-link", str(link)], tmp_path)
    assert os.path.realpath(link) == s.pty and s.pty.startswith("/dev/pts/")
    time.sleep(0.5)
    assert s.terminate() == 0
    rep = s.report()
    assert rep["event"] == "rasid-sim exit" and rep["reason"] == "sigterm"
    text = truth.read_text()
    assert text.startswith(HEADER + "\n") and text.endswith("\n")
    cols = read_truth(truth)
    assert len(cols["tick"]) == rep["truth_rows"] == rep["ticks"] > 100
    assert cols["tick"] == list(range(len(cols["tick"])))
    assert not link.exists() and not link.is_symlink()
    assert {"p50_us", "p99_us", "max_us", "late_ticks", "freezes"} <= set(rep["lateness"])


def test_realtime_mode_streams_to_a_host_and_exits_0_when_it_disconnects(tmp_path, host):
    s = Sim([], tmp_path)                       # defaults: realtime
    h = host(s.pty)
    ack = h.handshake()
    assert ack.accepted == 1
    seen = h.run(300, setpoint=lambda i, _s: 0)
    assert len(seen) == 300
    ticks = [x.tick for x in seen]
    assert ticks == sorted(ticks) and len(set(ticks)) == 300   # never replayed or reordered
    h.close()
    assert s.wait() == 0 and s.report()["reason"] == "host disconnect"


def test_python_dash_m_and_the_console_script_serve_a_pty(tmp_path):
    exe = shutil.which("rasid-sim")
    cmds = [SIM] + ([[exe]] if exe else [])
    for cmd in cmds:
        p = subprocess.Popen(cmd + ["--clock", "lockstep"], stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
        path = p.stdout.readline().strip()
        assert path.startswith("/dev/pts/") and os.path.exists(path)
        p.send_signal(signal.SIGTERM)
        _, err = p.communicate(timeout=30)
        assert p.returncode == 0, err


#: The rule: the emulator is its own program and imports nothing of rasidctl
#: (the host it stands in for); it shares only the wire protocol and the
#: bounded YAML reader yamlconf, which know no physics.
PROJECT_PACKAGES_SIM_DEVICE_MAY_IMPORT = {"firmware_protocol", "yamlconf"}


def test_sim_device_imports_nothing_of_rasidctl_only_the_protocol_and_the_yaml_reader():
    code = ("import sys, sim_device, sim_device.cli, sim_device.clocks, sim_device.reference, "
            "sim_device.stop, sim_device.stopsweep, sim_device.hostqueue; "
            "print(sorted(m for m in sys.modules if m.split('.')[0] == 'rasidctl'))")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    assert ast.literal_eval(p.stdout) == []
    # and in the source: of the project's packages, only those two
    project = {"rasidctl", "firmware_protocol", "yamlconf", "sim_device"}
    seen = set()
    for path in Path(sim_device.__file__).parent.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                seen.add(node.module.split(".")[0])
            elif isinstance(node, ast.Import):
                seen |= {a.name.split(".")[0] for a in node.names}
    assert (seen & project) - {"sim_device"} == PROJECT_PACKAGES_SIM_DEVICE_MAY_IMPORT
