"""deploy/rasidctl-foxglove.service: verifies, is loopback-only and hardened, and runs a valid bridge command."""

from __future__ import annotations

import re

import pytest
from test_deploy_unit import MAX_EXPOSURE, exposure_of, verify_quietly
from unitfile import DEPLOY, INSTALLED_BINARY, ROOT, exec_start, load_unit, service

from rasidctl.cli import build_parser
from rasidctl.service.foxglove_bridge import parse_listen
from rasidctl.service.server import DEFAULT_SOCKET

FOXGLOVE_UNIT = DEPLOY / "rasidctl-foxglove.service"
TELEMETRY = ROOT / "docs" / "telemetry.md"


@pytest.fixture(scope="module")
def unit():
    return load_unit(FOXGLOVE_UNIT)


def test_the_bridge_unit_verifies_without_a_single_warning(tmp_path):
    proc = verify_quietly(FOXGLOVE_UNIT, tmp_path)
    assert proc.returncode == 0 and proc.stdout.strip() == "" and proc.stderr.strip() == "", proc.stderr


def test_its_exposure_is_at_most_2_and_is_the_one_recorded_in_the_docs():
    score = exposure_of(FOXGLOVE_UNIT)
    assert score <= MAX_EXPOSURE
    recorded = re.findall(r"Overall exposure level for rasidctl-foxglove\.service: ([0-9.]+)", TELEMETRY.read_text())
    assert recorded == [f"{score:.1f}"]


def test_exec_start_subscribes_to_the_services_socket_and_listens_on_loopback_only(unit):
    argv = exec_start(unit, {})
    assert argv[0] == INSTALLED_BINARY
    args = build_parser().parse_args(argv[1:])
    assert args.command == "foxglove-bridge" and args.socket == DEFAULT_SOCKET
    assert parse_listen(args.listen)[0] == "127.0.0.1"
    assert service(unit, "IPAddressDeny") == "any" and service(unit, "IPAddressAllow") == "localhost"


def test_it_runs_beside_the_service_unprivileged_with_no_devices_and_no_real_time(unit):
    assert unit["Unit"]["After"] == ["rasidctl-serve.service"] and unit["Unit"]["PartOf"] == ["rasidctl-serve.service"]
    assert service(unit, "User") == "rasidctl" and "\nCapabilityBoundingSet=\n" in FOXGLOVE_UNIT.read_text()
    assert service(unit, "PrivateDevices") == "yes" and service(unit, "RestrictRealtime") == "yes"
    assert service(unit, "ProtectSystem") == "strict" and "PrivateNetwork" not in unit["Service"]
