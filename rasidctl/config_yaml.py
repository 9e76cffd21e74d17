"""Reading YAML configuration documents (used by :mod:`rasidctl.config`).

A SafeLoader that refuses duplicate keys and reads YAML 1.2 floats (``1e4``)
as numbers; errors become :class:`~rasidctl.errors.ConfigError` with line and
column.
"""

from __future__ import annotations

import re
from pathlib import Path

import yaml

from rasidctl.errors import ConfigError

class _UniqueKeyLoader(yaml.SafeLoader):
    """A SafeLoader that refuses duplicate keys instead of keeping the last."""


def _construct_unique_mapping(loader: _UniqueKeyLoader, node: yaml.MappingNode, deep: bool = False):
    seen: dict = {}
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        if key in seen:
            raise yaml.constructor.ConstructorError(
                None, None, f"duplicate key {key!r}", key_node.start_mark
            )
        seen[key] = True
    return loader.construct_mapping(node, deep=deep)


_UniqueKeyLoader.add_constructor(
    yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_unique_mapping
)
# YAML 1.1 (PyYAML) reads 1e4 or 3.2e-7 without a dot or sign as *strings*;
# engineers write them everywhere, so resolve YAML 1.2 floats as floats too.
_UniqueKeyLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*)?(?:\.[0-9_]*)?(?:[eE][-+]?[0-9]+)$"),
    list("-+0123456789."),
)


def parse_yaml(text: str, source: str) -> dict:
    """Parse a YAML document into a mapping.

    Raises
    ------
    ConfigError
        On a syntax error (with line and column), a duplicate key, or a
        top-level value that is not a mapping.  An empty document is ``{}``.
    """
    try:
        document = yaml.load(text, Loader=_UniqueKeyLoader)  # noqa: S506 - SafeLoader subclass
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark else ""
        raise ConfigError(source, "", f"invalid YAML: {where}{exc.problem or exc}") from None
    except yaml.YAMLError as exc:
        raise ConfigError(source, "", f"invalid YAML: {exc}") from None
    if document is None:
        return {}
    if not isinstance(document, dict):
        raise ConfigError(
            source, "", f"expected a mapping of sections at the top level, got {type(document).__name__}"
        )
    return document


def read_yaml_file(path: str | Path) -> dict:
    """Read and parse a YAML configuration file.

    Raises
    ------
    ConfigError
        If the file is missing, unreadable, not UTF-8 text or not valid YAML.
    """
    path = Path(path)
    source = str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(source, "", "no such file") from None
    except IsADirectoryError:
        raise ConfigError(source, "", "is a directory, expected a YAML file") from None
    except PermissionError:
        raise ConfigError(source, "", "permission denied") from None
    except UnicodeDecodeError:
        raise ConfigError(source, "", "not UTF-8 text") from None
    except OSError as exc:
        raise ConfigError(source, "", f"cannot read: {exc.strerror or exc}") from None
    return parse_yaml(text, source)
