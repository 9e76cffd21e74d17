"""User files read with bounds: the engine of :mod:`yamlconf`, rasidctl's refusal.

Every file rasidctl reads (a trajectory CSV, a recording, a configuration)
goes through :mod:`yamlconf`'s bounded reader, which the emulator uses too,
so both programs read files alike: a regular file, at most ``max_bytes``,
never a FIFO or a device that would hang or never end. Its refusal becomes
:class:`rasidctl.errors.FileRefused` (exit 2), one line naming the file.
"""

from __future__ import annotations

from pathlib import Path

import yamlconf

from rasidctl.errors import FileRefused


def read_text(path: str | Path, max_bytes: int, expected: str = "a text file") -> str:
    """:func:`yamlconf.read_text`; a refusal is :class:`~rasidctl.errors.FileRefused`."""
    try:
        return yamlconf.read_text(path, max_bytes, expected)
    except yamlconf.FileRefused as exc:
        raise FileRefused(exc.source, exc.problem) from None
