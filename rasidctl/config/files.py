"""rasidctl's side of :mod:`yamlconf`: the same bounded reader, rasidctl's errors.

Every file rasidctl reads goes through :mod:`yamlconf` (which the emulator
uses too, so both read YAML identically); here its refusals become
rasidctl's: a :class:`~rasidctl.errors.ConfigError` for a configuration,
:class:`FileRefused` (an ``InputError``) for any other file. Both exit 2.
"""

from __future__ import annotations

from pathlib import Path

import yamlconf
from yamlconf import MAX_CONFIG_BYTES, MAX_KEY_CHARS, QUOTE_CHARS, brief, lines, shorten

from rasidctl.errors import ConfigError, InputError

__all__ = ["ConfigError", "FileRefused", "MAX_CONFIG_BYTES", "MAX_KEY_CHARS", "QUOTE_CHARS", "brief", "lines",
           "parse_yaml", "read_text", "read_yaml_file", "shorten"]


class FileRefused(InputError):
    """A user file cannot be read within bounds; ``problem`` says why."""

    def __init__(self, source: str, problem: str) -> None:
        self.source = source
        self.problem = problem
        super().__init__(f"{source}: {problem}")


def read_text(path: str | Path, max_bytes: int, expected: str = "a text file") -> str:
    """:func:`yamlconf.read_text`; a refusal is :class:`FileRefused`."""
    try:
        return yamlconf.read_text(path, max_bytes, expected)
    except yamlconf.FileRefused as exc:
        raise FileRefused(exc.source, exc.problem) from None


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
