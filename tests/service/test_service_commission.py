"""``commission`` as a method of the service: the drive given to ``rasidctl commission`` and taken
back; refused while a job runs or waits; its progress as events; stopped under control by ``stop``."""

from __future__ import annotations

import time

import pytest

from rasidctl.service.client import ServiceRefused


def _wait_commission(s, timeout: float = 300.0) -> dict:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        commission = s.call("status")["commission"]
        if commission is not None and commission["state"] not in ("starting", "running"):
            return commission
        time.sleep(0.2)
    raise AssertionError("the commissioning did not end")


def test_commission_identifies_verifies_and_answers_the_chosen_configuration_with_progress_events(service):
    s = service(extra=("--sim-profile", "realistic", "--true", "m2=2.953"))
    watcher = s.client(timeout=60)
    watcher.call("subscribe", telemetry_hz=10, telemetry=False)
    started = s.call("commission", controllers="lqr,pd")
    assert started["commission"] == "starting" and started["params"]["controllers"] == "lqr,pd"
    lines, states = [], []
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline:
        params = watcher.notification()["params"]
        if params.get("kind") != "commission":
            continue
        states.append(params["state"])
        if "line" in params:
            lines.append(params["line"])
        if params["state"] not in ("starting", "running"):
            break
    watcher.close()
    assert states[0] == "starting" and states[-1] == "done", (states, lines)
    assert any(line.startswith("commission: identifying") for line in lines)
    assert any(line.startswith("commission: lqr: full move") for line in lines)
    commission = s.call("status")["commission"]
    assert commission["exit_code"] == 0 and commission["chosen"] == "lqr"
    assert [law["controller"] for law in commission["result"]["laws"]] == ["lqr", "pd"]
    assert "law: lqr" in commission["config"] and commission["config"].startswith("# rasidctl commission")
    status = s.call("status")
    assert status["state"] == "idle" and status["drive"]["connected"]  # the drive taken back
    job = s.call("queue", cycles=1)["job"]
    assert s.wait_job(job)["exit_code"] == 0  # and jobs run again


def test_commission_is_refused_while_a_job_waits_and_a_job_while_it_commissions(service):
    s = service()
    job = s.call("queue", cycles=4)["job"]
    with pytest.raises(ServiceRefused, match="running or waiting"):
        s.call("commission", controllers="lqr")
    s.wait_job(job)
    s.call("commission", controllers="lqr")
    with pytest.raises(ServiceRefused, match="being commissioned"):
        s.call("queue", cycles=1)
    with pytest.raises(ServiceRefused, match="being commissioned"):
        s.call("commission", controllers="lqr")
    deadline = time.monotonic() + 60
    while not s.call("status")["commission"]["lines"] and time.monotonic() < deadline:
        time.sleep(0.1)  # until the child identifies: its experiment under way
    s.call("stop")
    commission = _wait_commission(s)
    assert commission["state"] == "stopped" and commission["exit_code"] == 130 and commission["config"] is None, commission
    assert commission["lines"][-1].startswith("rasidctl commission: error: SIGINT: stopped during the identification")
    assert s.call("status")["state"] == "idle"
    s.call("commission", controllers="lqr")
    s.call("stop")  # at once: the child may not even have taken its signals; nothing moved either way
    assert _wait_commission(s)["state"] == "stopped"


@pytest.mark.parametrize("params, words", [
    ({"trajectory": "/etc/passwd"}, "trajectory must be"),
    ({"trajectory": "55mm; rm -rf"}, "trajectory must be"),
    ({"controllers": "--device=/dev/x"}, "controllers must be"),
    ({"cycles": 0}, "cycles must be"),
    ({"cycles": "3"}, "cycles must be"),
    ({"out": "/tmp/x"}, "unknown parameter"),
])
def test_hostile_commission_parameters_are_refused_before_anything_moves(service, params, words):
    s = service()
    with pytest.raises(ServiceRefused, match=words):
        s.call("commission", **params)
    assert s.call("status")["commission"] is None


def test_an_estop_while_commissioning_kills_the_commissioning_and_latches_the_fault(service):
    s = service()
    s.call("commission", controllers="lqr")
    deadline = time.monotonic() + 60
    while not s.call("status")["commission"]["lines"] and time.monotonic() < deadline:
        time.sleep(0.1)
    answer = s.call("estop")
    assert answer["job"] is None
    commission = _wait_commission(s)
    assert commission["state"] == "killed" and commission["config"] is None
    status = s.call("status")
    assert status["state"] == "fault" and status["latched_fault"] == "estop request"
    with pytest.raises(ServiceRefused, match="fault latched"):
        s.call("commission", controllers="lqr")
