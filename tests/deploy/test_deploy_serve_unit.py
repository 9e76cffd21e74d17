"""deploy/rasidctl-serve.service: verifies, is as hardened as the batch unit, and runs a valid serve command."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from test_deploy_unit import MAX_EXPOSURE, exposure_of, verify_quietly
from unitfile import DEPLOY, INSTALLED_BINARY, INSTALLED_CONFIG, ROOT, UNIT, exec_start, load_unit, service

from rasidctl.cli import build_parser
from rasidctl.service.server import DEFAULT_SOCKET

SERVE_UNIT = DEPLOY / "rasidctl-serve.service"
OPERATIONS = ROOT / "docs" / "operations.md"


@pytest.fixture(scope="module")
def unit():
    return load_unit(SERVE_UNIT)


def test_the_service_unit_verifies_without_a_single_warning(tmp_path):
    proc = verify_quietly(SERVE_UNIT, tmp_path)
    assert proc.returncode == 0 and proc.stdout.strip() == "" and proc.stderr.strip() == "", proc.stderr


def test_its_exposure_is_at_most_2_and_is_the_one_recorded_in_the_docs():
    score = exposure_of(SERVE_UNIT)
    assert score <= MAX_EXPOSURE
    recorded = re.findall(r"Overall exposure level for rasidctl-serve\.service: ([0-9.]+)", OPERATIONS.read_text())
    assert recorded == [f"{score:.1f}"]


def test_it_keeps_every_hardening_line_of_the_batch_unit(unit):
    batch = load_unit(UNIT)["Service"]
    for key in ("User", "Group", "SupplementaryGroups", "UMask", "PrivateNetwork", "RestrictAddressFamilies",
                "IPAddressDeny", "ProtectSystem", "DevicePolicy", "DeviceAllow", "NoNewPrivileges",
                "CapabilityBoundingSet", "MemoryDenyWriteExecute", "SystemCallFilter", "CPUSchedulingPolicy",
                "CPUSchedulingPriority", "LimitRTPRIO", "LimitMEMLOCK", "StateDirectory"):
        assert unit["Service"].get(key) == batch.get(key), key
    assert service(unit, "PrivateNetwork") == "yes" and service(unit, "RestrictAddressFamilies") == "AF_UNIX"


def test_it_is_a_supervised_notify_service_that_may_restart_because_a_start_moves_nothing(unit):
    assert service(unit, "Type") == "notify" and service(unit, "WatchdogSec") == "2s"
    assert service(unit, "Restart") == "on-failure"
    assert unit["Unit"]["Conflicts"] == ["rasidctl.service"] and "BindsTo" not in unit["Unit"]
    assert unit["Install"]["WantedBy"] == ["multi-user.target"]


def test_exec_start_is_a_valid_serve_command_on_the_runtime_directorys_socket(unit):
    argv = exec_start(unit, {"STATE_DIRECTORY": "/var/lib/rasidctl"})
    assert argv[0] == INSTALLED_BINARY
    args = build_parser().parse_args(argv[1:])
    assert args.command == "serve" and args.config == INSTALLED_CONFIG
    assert args.socket == DEFAULT_SOCKET and args.record_dir == "/var/lib/rasidctl"
    assert Path(DEFAULT_SOCKET).parent == Path("/run") / service(unit, "RuntimeDirectory")
    assert not args.emulator and args.device is None  # the device comes from the config
