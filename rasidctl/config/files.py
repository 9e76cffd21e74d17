"""rasidctl's side of :mod:`yamlconf` for configurations: the same bounded YAML reader, rasidctl's error.

A configuration is read by :mod:`yamlconf` (which the emulator uses too, so
both read YAML identically); its refusal becomes a
:class:`~rasidctl.errors.ConfigError` (exit 2). Other user files are read by
:mod:`rasidctl.files.reading`.
"""

from __future__ import annotations

from pathlib import Path

import yamlconf

from rasidctl.errors import ConfigError


def parse_yaml(text: str, source: str) -> dict:
    """:func:`yamlconf.parse_yaml`; a refusal is :class:`~rasidctl.errors.ConfigError`."""
    try:
        return yamlconf.parse_yaml(text, source)
    except yamlconf.DocumentError as exc:
        raise ConfigError(exc.source, exc.path, exc.problem) from None


def read_yaml_file(path: str | Path) -> dict:
    """:func:`yamlconf.read_yaml_file`; a refusal is :class:`~rasidctl.errors.ConfigError`."""
    try:
        return yamlconf.read_yaml_file(path)
    except yamlconf.DocumentError as exc:
        raise ConfigError(exc.source, exc.path, exc.problem) from None
