"""deploy/rasidctl-serve.service (verify and exposure: test_deploy_unit.py): is as hardened as the batch unit, and runs a valid serve command."""

from __future__ import annotations

from pathlib import Path

import pytest
from unitfile import INSTALLED_BINARY, INSTALLED_CONFIG, SERVE_UNIT, UNIT, exec_start, load_unit, service

from rasidctl.cli import build_parser
from rasidctl.service.server import DEFAULT_SOCKET


@pytest.fixture(scope="module")
def unit():
    return load_unit(SERVE_UNIT)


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
