"""The exit codes and the exception hierarchy of :mod:`rasidctl`, in one place.

Every error the package raises on purpose derives from :class:`RasidctlError`,
so a caller (the CLI, the daemon) can catch the whole family in one place and
turn it into a one-line message and its exit code: every error class carries
its :class:`ExitCode` as ``code`` (a daemon trip, :class:`rasidctl.runtime.errors.RuntimeStop`,
carries its own per instance).  The subclasses also derive from the matching
builtin (``ValueError``) so generic code keeps working.

The exit codes are part of the user interface (systemd, scripts and operators
rely on them); ``docs/operations.md`` explains each, and a test holds the two
equal.
"""

from __future__ import annotations

from enum import IntEnum


class ExitCode(IntEnum):
    """Process exit codes of the ``rasidctl`` command."""

    #: The command did what was asked.
    OK = 0
    #: An unexpected internal error (a bug): the message names it.
    INTERNAL = 1
    #: Bad input: a malformed or invalid configuration, a bad flag value.
    USAGE = 2
    #: The requested design cannot be computed (e.g. Riccati equation unsolvable).
    DESIGN = 3
    #: ``rasidctl identify``: the experiment does not determine the model (too
    #: short, saturated, not exciting enough, no convergence, a poor fit).
    IDENTIFY = 4

    # The daemon (`rasidctl run`): a bad start, then a trip by its cause.
    #: The device path does not exist, is busy, is not a tty, or cannot be opened.
    DEVICE = 10
    #: The drive did not answer the handshake in time.
    HANDSHAKE_TIMEOUT = 11
    #: The drive speaks an incompatible protocol or announces other constants
    #: (tick rate, PD gains, force limit) than the configuration.
    INCOMPATIBLE = 12
    #: The emulator could not be started (embedded default).
    EMULATOR = 13
    #: No ``rasidctl serve`` answers on the socket, or it went away (its clients).
    NO_SERVICE = 14
    #: No SENSOR frame within the link-loss timeout, or the device vanished.
    LINK_LOST = 20
    #: The drive reported a FAULT (watchdog, limit, estop, ...).
    DRIVE_FAULT = 21
    #: Tip or base following error beyond its limit.
    FOLLOWING_ERROR = 22
    #: Base position outside the travel limits.
    TRAVEL_LIMIT = 23
    #: Base speed beyond the speed limit.
    SPEED_LIMIT = 24
    #: The force stayed at the amplifier limit longer than allowed.
    SATURATION = 25
    #: The estimator diverged or its innovations stayed out of bounds.
    ESTIMATOR = 26
    #: The camera stayed silent longer than allowed (policy: trip).
    CAMERA_STALE = 27
    #: The drive did not reach the expected state (enable/disable) in time.
    DRIVE_STATE = 28
    #: The drive's tick stream broke: its counter jumped or stalled by more than
    #: ``runtime.max_sensor_gap``, or ran backwards.
    SENSOR_GAP = 29
    #: Another process opened or read the drive's device during the run.
    DEVICE_STOLEN = 30
    #: Interrupted: Ctrl-C before a run's event loop took the signals, or a multi-run
    #: command (``commission``) stopped by a signal (the run under way made its controlled stop).
    INTERRUPTED = 130


class RasidctlError(Exception):
    """Root of every deliberate error raised by :mod:`rasidctl` (an unexpected one: exit 1)."""

    code: int = ExitCode.INTERNAL


class InputError(RasidctlError, ValueError):
    """Bad input from the user: a file, a flag or a value (exit code 2)."""

    code = ExitCode.USAGE


class ConfigError(InputError):
    """A configuration value (file, flag or default) is invalid.

    Parameters
    ----------
    source : str
        Where the value came from: a file name, ``"command line (--q)"`` or
        ``"defaults"``.
    path : str
        Dotted key path of the offending value, e.g. ``"plant.m1"``; empty
        when the problem concerns the whole document.
    problem : str
        What is wrong and what is expected, in one line.
    """

    def __init__(self, source: str, path: str, problem: str) -> None:
        self.source = source
        self.path = path
        self.problem = problem
        where = f"{source}: {path}" if path else source
        super().__init__(f"{where}: {problem}")


class FileRefused(InputError):
    """A user file cannot be read within bounds; ``problem`` says why (exit 2)."""

    def __init__(self, source: str, problem: str) -> None:
        self.source = source
        self.problem = problem
        super().__init__(f"{source}: {problem}")


class RecordingError(InputError):
    """A recording cannot be written or read (exit 2)."""


class DesignError(RasidctlError, ValueError):
    """The controller design cannot be carried out (e.g. no stabilising surface): exit 3."""

    code = ExitCode.DESIGN
