"""The exception hierarchy of :mod:`rasidctl`.

Every error the package raises on purpose derives from :class:`RasidctlError`,
so a caller (the CLI, the daemon) can catch the whole family in one place and
turn it into a one-line message and an exit code.  The subclasses also derive
from the matching builtin (``ValueError``) so generic code keeps working.
"""

from __future__ import annotations


class RasidctlError(Exception):
    """Root of every deliberate error raised by :mod:`rasidctl`."""


class InputError(RasidctlError, ValueError):
    """Bad input from the user: a file, a flag or a value (exit code 2)."""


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


class DesignError(RasidctlError, ValueError):
    """The controller design cannot be carried out (e.g. no stabilising surface)."""
