"""Exceptions of the emulated drive.

Everything ``sim_device`` raises on purpose derives from :class:`SimDeviceError`;
where a builtin describes the failure too, the exception also derives from it.
"""

from __future__ import annotations

import yamlconf

__all__ = ["SimDeviceError", "ConfigError", "FaultSpecError", "LinkError",
           "HostDisconnected", "quote", "cut"]

#: Characters of a value quoted in an error message.
QUOTE = 80


def cut(text: str, limit: int = QUOTE) -> str:
    """``text`` on one line, cut to ``limit`` characters (``...`` marks a cut)."""
    return yamlconf.shorten(text, limit)


def quote(value) -> str:
    """``value`` quoted in at most :data:`QUOTE` characters, whatever its size
    (:func:`yamlconf.brief`: bounded work, never a whole repr)."""
    return yamlconf.brief(value, QUOTE)


class SimDeviceError(Exception):
    """Root of every exception raised by :mod:`sim_device`."""


class ConfigError(SimDeviceError, ValueError):
    """Bad configuration: unknown key, wrong type or impossible value.

    The message is one line and names the source and the key path, e.g.
    ``bad.yaml: plant.m2: expected a number > 0 [kg], got -1``.
    """


class FaultSpecError(ConfigError):
    """A malformed fault-injection spec (``--fault`` or ``faults:`` entry)."""


class LinkError(SimDeviceError, OSError):
    """The pseudo-terminal could not be created or used."""


class HostDisconnected(SimDeviceError):
    """The host closed its end of the pty (EIO / HUP on the master)."""
