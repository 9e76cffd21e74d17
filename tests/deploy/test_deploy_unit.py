"""deploy/: every unit verifies and is hardened (systemd-analyze), and the batch unit,
the udev rule, the example configuration and docs/operations.md agree with each other."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from unitfile import (
    EXAMPLE_CONFIG,
    INSTALLED_BINARY,
    INSTALLED_CONFIG,
    OPERATIONS,
    ROOT,
    RULES,
    UNIT,
    UNIT_DOCS,
    exec_start,
    load_unit,
    service,
)

from rasidctl.errors import ExitCode
from rasidctl.cli import build_parser
from rasidctl.config import load_config

#: The issue's bound on `systemd-analyze security` (0 = locked down, 10 = exposed).
MAX_EXPOSURE = 2.0


def systemd_analyze() -> str:
    """The tool's path; a missing tool fails (CI installs it in .ci/run), never skips."""
    path = shutil.which("systemd-analyze")
    if path is None:
        pytest.fail("systemd-analyze is not installed: `apt-get install -y systemd` (.ci/run does it when root)")
    return path


@pytest.fixture(scope="module")
def unit():
    return load_unit()


def installed_binary() -> str:
    """The venv's rasidctl: what /opt/rasidctl/bin/rasidctl is on the motion PC."""
    path = Path(sys.executable).with_name("rasidctl")
    assert path.is_file(), f"{path} missing: install the project (pip install -e .)"
    return str(path)


def verify_quietly(unit_path: Path, tmp_path: Path) -> subprocess.CompletedProcess:
    """``systemd-analyze verify`` of a unit with its ExecStart pointed at this installation
    (verify checks that the program exists; the only change to the file)."""
    text = unit_path.read_text()
    assert text.count(f"ExecStart={INSTALLED_BINARY} ") == 1
    copy = tmp_path / unit_path.name
    copy.write_text(text.replace(f"ExecStart={INSTALLED_BINARY} ", f"ExecStart={installed_binary()} "))
    return subprocess.run([systemd_analyze(), "verify", str(copy)], capture_output=True, text=True, timeout=120)


def exposure_of(unit_path: Path) -> float:
    """``systemd-analyze security --offline``'s overall exposure of a unit."""
    proc = subprocess.run([systemd_analyze(), "security", "--offline=true", "--no-pager", str(unit_path)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    match = re.search(rf"Overall exposure level for {re.escape(unit_path.name)}: ([0-9.]+)", proc.stdout)
    assert match, proc.stdout[-2000:]
    return float(match.group(1))


# ------------------------------------------------------------- systemd-analyze
# (of every unit: the batch service, the motion service and the Foxglove bridge)

@pytest.mark.parametrize("unit_path", UNIT_DOCS, ids=lambda path: path.name)
def test_the_unit_verifies_without_a_single_warning(unit_path, tmp_path):
    proc = verify_quietly(unit_path, tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "" and proc.stderr.strip() == ""


def test_verify_would_catch_a_misspelt_option(tmp_path):
    # the test above means something: verify does report mistakes
    misspelt = tmp_path / "misspelt" / UNIT.name
    misspelt.parent.mkdir()
    misspelt.write_text(UNIT.read_text().replace("ProtectSystem=strict", "ProtectSytem=strict"))
    proc = verify_quietly(misspelt, tmp_path)
    assert "Unknown key" in proc.stderr and "ProtectSytem" in proc.stderr


@pytest.mark.parametrize("unit_path", UNIT_DOCS, ids=lambda path: path.name)
def test_the_exposure_score_is_at_most_2_and_is_the_one_recorded_in_the_docs(unit_path):
    score = exposure_of(unit_path)
    assert score <= MAX_EXPOSURE
    doc = UNIT_DOCS[unit_path]
    recorded = re.findall(rf"Overall exposure level for {re.escape(unit_path.name)}: ([0-9.]+)", doc.read_text())
    assert recorded == [f"{score:.1f}"], f"{doc.relative_to(ROOT)} must quote the measured score"


def test_the_threshold_option_agrees_with_the_score():
    proc = subprocess.run([systemd_analyze(), "security", "--offline=true", f"--threshold={int(MAX_EXPOSURE * 10)}",
                           "--no-pager", str(UNIT)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout[-1500:]


# --------------------------------------------------------------- the unit itself

def test_the_unit_is_type_notify_and_supervised_by_the_watchdog(unit):
    assert service(unit, "Type") == "notify"
    assert service(unit, "NotifyAccess") == "main"
    assert service(unit, "Restart") == "no"
    assert service(unit, "WatchdogSec") == "2s"
    assert service(unit, "KillMode") == "mixed"


def test_the_unit_is_bound_to_the_drive_device_but_never_started_by_it(unit):
    assert unit["Unit"]["BindsTo"] == ["dev-rasid.device"]
    assert unit["Unit"]["After"] == ["dev-rasid.device"]
    assert "Install" not in unit  # a person starts each run: no start when the drive (re)appears


def test_the_unit_restarts_only_where_nothing_has_moved_yet(unit):
    """A start clears the drive's latched fault and runs the move again, so
    only start-up failures before ENABLE restart by themselves; a crash, a
    watchdog kill, an enable failure or a trip wait for a person."""
    forced = {int(code) for code in service(unit, "RestartForceExitStatus").split()}
    assert forced == {ExitCode.DEVICE, ExitCode.HANDSHAKE_TIMEOUT}
    assert "RestartPreventExitStatus" not in unit["Service"]  # nothing else restarts (Restart=no)


def test_the_unit_runs_unprivileged_with_the_tty_group_only(unit):
    assert service(unit, "User") == "rasidctl" and service(unit, "Group") == "rasidctl"
    assert service(unit, "SupplementaryGroups") == "dialout"
    assert unit["Service"]["CapabilityBoundingSet"] == []  # present and empty: no capability at all
    assert service(unit, "NoNewPrivileges") == "yes"
    assert service(unit, "DevicePolicy") == "closed"
    assert set(unit["Service"]["DeviceAllow"]) == {"/dev/rasid rw", "char-ttyUSB rw", "char-ttyACM rw"}
    assert service(unit, "PrivateDevices") is None  # it would hide the drive


def test_the_unit_has_no_network(unit):
    assert service(unit, "PrivateNetwork") == "yes"
    assert service(unit, "RestrictAddressFamilies") == "AF_UNIX"
    assert service(unit, "IPAddressDeny") == "any"


def test_real_time_is_granted_and_matches_the_example_config(unit):
    realtime = load_config(EXAMPLE_CONFIG).runtime.realtime
    assert service(unit, "CPUSchedulingPolicy") == "fifo"
    assert service(unit, "CPUSchedulingResetOnFork") == "yes"
    limit = int(service(unit, "LimitRTPRIO"))
    assert int(service(unit, "CPUSchedulingPriority")) <= limit
    assert realtime.sched_priority is not None and realtime.sched_priority <= limit
    assert realtime.lock_memory and service(unit, "LimitMEMLOCK") == "infinity"
    assert service(unit, "RestrictRealtime") in (None, "no")  # SCHED_FIFO is the point
    # the syscall filter keeps what runtime.realtime calls
    filters = unit["Service"]["SystemCallFilter"]
    assert "@system-service" in filters and not any("@resources" in f or "@memlock" in f for f in filters)


def test_the_file_system_is_read_only_but_for_the_state_directory(unit):
    assert service(unit, "ProtectSystem") == "strict"
    assert service(unit, "ProtectHome") == "yes"
    assert service(unit, "StateDirectory") == "rasidctl"
    assert service(unit, "MemoryDenyWriteExecute") == "yes"


def test_exec_start_is_a_valid_run_command_recording_into_the_state_directory(unit):
    argv = exec_start(unit, {"STATE_DIRECTORY": "/var/lib/rasidctl"})
    assert argv[0] == INSTALLED_BINARY
    args = build_parser().parse_args(argv[1:])
    assert args.command == "run"
    assert args.config == INSTALLED_CONFIG
    assert args.record_dir == "/var/lib/rasidctl"
    assert args.json and args.device is None and not args.emulator  # the device comes from the config


# ------------------------------------------------------------- the udev rule

def rule_fields() -> dict:
    lines = [ln for ln in RULES.read_text().splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    assert len(lines) == 1, lines
    fields = {}
    for key, op, value in re.findall(r'([A-Z_]+(?:\{[^}]+\})?)\s*(==|\+=|=)\s*"([^"]*)"', lines[0]):
        fields[(key, op)] = value
    assert len(fields) == lines[0].count('"') // 2, "every assignment is KEY op \"value\""
    return fields


def test_the_udev_rule_names_groups_and_tags_the_drive_for_systemd(unit):
    fields = rule_fields()
    assert fields[("SUBSYSTEM", "==")] == "tty"
    for attribute in ("ATTRS{idVendor}", "ATTRS{idProduct}", "ATTRS{serial}"):
        assert (attribute, "==") in fields
    assert fields[("SYMLINK", "+=")] == "rasid"
    assert fields[("GROUP", "=")] == "dialout" == service(unit, "SupplementaryGroups")
    assert fields[("MODE", "=")] == "0660"
    assert fields[("TAG", "+=")] == "systemd"
    assert fields[("ENV{ID_MM_DEVICE_IGNORE}", "=")] == "1"


def test_the_udev_placeholders_are_documented_and_match_nothing_until_replaced():
    fields = rule_fields()
    placeholders = (fields[("ATTRS{idVendor}", "==")], fields[("ATTRS{idProduct}", "==")],
                    fields[("ATTRS{serial}", "==")])
    assert placeholders == ("VVVV", "PPPP", "SERIAL")
    docs = OPERATIONS.read_text()
    for placeholder in placeholders:
        assert placeholder in docs and placeholder in RULES.read_text().split("SUBSYSTEM")[0]


def test_the_device_name_is_the_same_in_rule_unit_and_config(unit):
    assert "/dev/" + rule_fields()[("SYMLINK", "+=")] == "/dev/rasid"
    assert load_config(EXAMPLE_CONFIG).runtime.device == "/dev/rasid"
    assert "/dev/rasid rw" in unit["Service"]["DeviceAllow"]
    assert unit["Unit"]["BindsTo"] == ["dev-rasid.device"]  # systemd's name for /dev/rasid


# --------------------------------------------------------- the example config

def test_the_example_config_is_valid_and_every_key_is_commented():
    load_config(EXAMPLE_CONFIG)
    for number, line in enumerate(EXAMPLE_CONFIG.read_text().splitlines(), 1):
        if re.match(r"\s*[A-Za-z_0-9]+:", line):
            assert "#" in line, f"{EXAMPLE_CONFIG.name}:{number}: key without a comment: {line.strip()}"


# ------------------------------------------------------------------- the docs

def test_the_operations_guide_explains_every_exit_code():
    docs = OPERATIONS.read_text()
    table = dict(re.findall(r"^\| (\d+) \| (.+) \|$", docs, flags=re.MULTILINE))
    codes = {int(code) for code in ExitCode}
    assert {int(code) for code in table} >= codes
    for code in codes:
        assert len(table[str(code)]) > 30  # says what happened and what to do


def test_the_operations_guide_has_the_operators_commands():
    docs = OPERATIONS.read_text()
    for command in ("journalctl -u rasidctl -o json", "systemctl start rasidctl",
                    "udevadm control --reload", "/var/lib/rasidctl", "rasidctl check-config",
                    "systemd-analyze security --offline=true", "--emulator"):
        assert command in docs, command
