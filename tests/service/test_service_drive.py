"""The service and its drive: the drive comes and goes, the service waits, reconnects, and moves nothing by itself."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import pytest

from rasidctl.service.client import ServiceRefused
from rasidctl.service.rpc import NO_DRIVE
from service_host import RASIDCTL, Service, until


def _drive(link, tmp_path, name):
    """An external rasid-sim (the 'real' drive) serving ``link``."""
    return subprocess.Popen([sys.executable, "-m", "sim_device", "--clock", "realtime", "--pty-link", str(link)],
                            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=(tmp_path / f"{name}.stderr").open("wb"))


def test_the_service_waits_for_the_drive_reconnects_when_it_comes_back_and_never_moves_by_itself(tmp_path):
    link = tmp_path / "rasid"
    proc = subprocess.Popen(RASIDCTL + ["serve", "--device", str(link), "--socket", str(tmp_path / "s.sock")],
                            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=(tmp_path / "serve.stderr").open("wb"))
    drives = []
    try:
        service = Service.__new__(Service)  # attach the helpers to this service
        service.socket, service.stderr_path = str(tmp_path / "s.sock"), tmp_path / "serve.stderr"
        # no drive yet: up, serving, waiting
        status = until(lambda: _status(service))
        assert status["state"] == "disconnected" and not status["drive"]["connected"]
        with pytest.raises(ServiceRefused) as refused:
            service.call("run", cycles=1)
        assert refused.value.rpc_code == NO_DRIVE
        drives.append(_drive(link, tmp_path, "drive1"))
        until(lambda: (_status(service) or {}).get("state") == "idle")
        job = service.call("queue", cycles=1)["job"]
        assert service.wait_job(job)["state"] == "done"
        # a job whose configuration the drive's constants do not match is refused up front (pd has its own gains)
        with pytest.raises(ServiceRefused) as refused:
            service.call("queue", cycles=1, controller="pd")
        assert refused.value.code == 12 and "kp: drive announces" in str(refused.value)
        # the drive goes away between jobs, and comes back
        drives[0].terminate()
        drives[0].wait(10)
        until(lambda: (_status(service) or {}).get("state") == "disconnected")
        drives.append(_drive(link, tmp_path, "drive2"))
        status = until(lambda: (s := _status(service)) and s["state"] == "idle" and s)
        assert status["drive"]["connects"] == 2
        time.sleep(0.5)
        assert service.events("enabled") and len(service.events("enabled")) == 1  # only the job enabled it
        job = service.call("queue", cycles=1)["job"]
        assert service.wait_job(job)["state"] == "done"
        lines = [json.loads(l) for l in service.stderr().splitlines() if l.startswith("{")]
        assert [r["event"] for r in lines].count("drive connected") >= 2
        assert any(r["event"] == "drive lost" for r in lines)
    finally:
        proc.terminate()
        assert proc.wait(30) == 0
        for drive in drives:
            if drive.poll() is None:
                drive.terminate()
                drive.wait(10)


def _status(service):
    try:
        return service.call("status")
    except Exception:  # noqa: BLE001 - not up yet
        return None
