"""Stop requests that arrived between two runs of one command (``rasidctl commission``).

A run takes SIGTERM and SIGINT while its event loop runs (:class:`rasidctl.runtime.daemon.Daemon`);
between runs the command that embeds them notes a signal here, and the next run, as soon as it
has taken the signals, finds it and stops before it enables the drive ("… before the drive was
enabled; nothing moved"). Signals are process-wide, and so is this list.
"""

from __future__ import annotations

_received: list = []


def note(name: str) -> None:
    """A stop was asked for (``name``: the signal's) while no run had the signals."""
    if len(_received) < 8:  # (the first is what counts; the list stays bounded)
        _received.append(name)


def pending() -> str | None:
    """The first stop asked for between runs, or ``None``."""
    return _received[0] if _received else None


def clear() -> None:
    _received.clear()
