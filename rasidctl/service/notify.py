"""A job's systemd notifications inside the service."""

from __future__ import annotations

from rasidctl.runtime.notify import Notifier


class JobNotifier:
    """A job's notifications inside the service: its status as ``STATUS=``, nothing else.

    A job's READY=1 and STOPPING=1 would tell systemd the *service* is ready
    or stopping; the service sends those itself, and its own watchdog (from a
    timer of the event loop, in a job too).
    """

    def __init__(self, notifier: Notifier, job_id: int) -> None:
        self.notifier, self.prefix = notifier, f"job {job_id}: "

    def status(self, text: str) -> None:
        self.notifier.status(self.prefix + text)

    def ready(self, status: str | None = None) -> None:
        if status:
            self.status(status)

    def stopping(self, status: str | None = None) -> None:
        if status:
            self.status(status)

    def watchdog(self) -> None:
        pass

    def barrier(self, timeout: float = 1.0) -> bool:
        return True
