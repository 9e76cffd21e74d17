"""What the service says of itself: the ``status`` method's answer and the one-line status
(systemd's STATUS=), from the service's parts (docs/api.md)."""

from __future__ import annotations

import os
import time

from rasidctl import __version__
from rasidctl.service import rpc


def status_of(service) -> dict:
    """``status``: the service, its drive, its job, its queue and what it carries (docs/api.md)."""
    current = service.current
    execution = service.execution
    drive = service.drive.describe()
    if execution is not None and execution.moving:
        drive["state"] = "ENABLED"  # the loop trips on any other state: the job's frames say so
        drive["in_job"] = True
    return {
        "api": rpc.API_VERSION,
        "version": __version__,
        "pid": os.getpid(),
        "uptime_s": round(time.monotonic() - service.started, 3),
        "state": ("running" if current is not None else "commissioning" if service.commissioning_now()
                  else "fault" if service.latch.reason
                  else "disconnected" if not service.drive.connected else "idle"),
        "latched_fault": service.latch.reason,
        "job": current.describe() if current is not None else None,
        "phase": execution.phase if execution is not None else None,
        "queue": [job.id for job in service.queue],
        "checking": service.checking,
        "drive": drive,
        "tick": service.hub.latest(),
        "timing": execution.last_stats if execution is not None else None,
        "subscribers": service.hub.describe(),
        "learned": service.learned.describe(),
        "commission": service.commissioning.describe() if service.commissioning is not None else None,
    }


def status_line(service) -> str:
    """The one line of systemd's STATUS=."""
    if service.commissioning_now():
        return "commissioning the drive"
    if service.current is not None:
        return f"job {service.current.id} running"
    if service.latch.reason:
        return f"fault latched: {service.latch.reason} (clear_fault to go on)"
    if not service.drive.connected:
        return f"waiting for the drive: {service.drive.lost}"
    return f"idle, drive {service.drive.describe()['name']} connected, disabled"
