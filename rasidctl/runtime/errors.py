"""Why the daemon stops: every cause carries its exit code."""

from __future__ import annotations

from typing import NamedTuple

from rasidctl.errors import ExitCode
from rasidctl.errors import RasidctlError


class RuntimeStop(RasidctlError):
    """The daemon must stop; ``cause`` names why, ``code`` is the exit code.

    Raised for bad starts (device, handshake, incompatible drive) and used
    as the record of a trip during the run.
    """

    def __init__(self, cause: str, code: int, detail: str) -> None:
        self.cause = cause
        self.code = int(code)
        self.detail = detail
        super().__init__(f"{cause}: {detail}")


def device_error(detail: str) -> RuntimeStop:
    return RuntimeStop("device", ExitCode.DEVICE, detail)


class Trip(NamedTuple):
    """A reason to stop found by a part of the loop, handed to the loop that ends the run.

    ``can_command``: whether the loop may still command a controlled stop
    (a following error, a limit); ``False`` when nothing it computes can be
    trusted (the drive's own state, a failed sensor, the estimator, a tick
    gap, the link): the loop ends at once and the drive stops itself.
    """

    stop: RuntimeStop
    can_command: bool
