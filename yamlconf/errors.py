"""The exception root of :mod:`yamlconf`.

Every refusal is a :class:`YamlConfError` (a ``ValueError``) whose message is
one line. Each user of the package turns it into its own error at its
boundary (``rasidctl.config.files``: a ``ConfigError``, exit 2;
``sim_device.config``: its ``ConfigError``), so each package keeps one root.
"""

from __future__ import annotations


class YamlConfError(ValueError):
    """Root of every refusal of :mod:`yamlconf`."""


class FileRefused(YamlConfError):
    """A user file cannot be read within bounds; ``problem`` says why."""

    def __init__(self, source: str, problem: str) -> None:
        self.source = source
        self.problem = problem
        super().__init__(f"{source}: {problem}")


class DocumentError(YamlConfError):
    """A YAML document that is not a mapping within the bounds: ``source``, ``path``
    (empty: the whole document), ``problem``."""

    def __init__(self, source: str, path: str, problem: str) -> None:
        self.source = source
        self.path = path
        self.problem = problem
        where = f"{source}: {path}" if path else source
        super().__init__(f"{where}: {problem}")
