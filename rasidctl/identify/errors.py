"""The identification's own error (exit code 4, :class:`rasidctl.errors.ExitCode.IDENTIFY`)."""

from __future__ import annotations

from rasidctl.errors import ExitCode, RasidctlError


class IdentifyError(RasidctlError):
    """The experiment does not determine the model: too short, saturated, not
    exciting enough, a fit that did not converge or that explains the data badly.
    The message names which, with the numbers."""

    code = ExitCode.IDENTIFY
