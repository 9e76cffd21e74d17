"""deploy/rasidctl-foxglove.service (verify and exposure: test_deploy_unit.py): is loopback-only and hardened, and runs a valid bridge command."""

from __future__ import annotations

import pytest
from unitfile import FOXGLOVE_UNIT, INSTALLED_BINARY, exec_start, load_unit, service

from rasidctl.cli import build_parser
from rasidctl.service.foxglove_bridge import parse_listen
from rasidctl.service.server import DEFAULT_SOCKET


@pytest.fixture(scope="module")
def unit():
    return load_unit(FOXGLOVE_UNIT)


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
