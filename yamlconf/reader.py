"""Reading user files with bounded work: text files and YAML documents.

This module knows no physics; it is the one place where rasidctl and
``sim_device`` turn a file someone handed them into text or a YAML mapping,
and it bounds every resource that takes:

* :func:`read_text` stats the path before opening it, opens it with
  ``O_NONBLOCK`` (a FIFO or a tty never blocks the open), checks again with
  ``fstat`` that it is a *regular* file and reads at most ``max_bytes + 1``
  bytes — so a FIFO, ``/dev/zero`` or a growing file is refused at once;
* :func:`parse_yaml` is a SafeLoader that refuses duplicate keys, reads YAML
  1.2 floats (``1e4``) as numbers and refuses, with line and column, any
  document deeper than :data:`MAX_DEPTH` nodes, with more than
  :data:`MAX_ALIASES` aliases, expanding (through its aliases) to more than
  :data:`MAX_NODES` nodes, with a recursive alias, a key that is not a
  short printable scalar, a scalar longer than :data:`MAX_SCALAR_CHARS` or
  a number longer than :data:`MAX_NUMBER_CHARS` (so no integer beyond
  about 1e64 is ever converted, and ``float()`` of any integer is finite);
* :func:`brief` quotes a value in at most about 80 characters (never
  ``repr()`` of a whole value: one alias bomb renders to gigabytes).

Every refusal is a :class:`~yamlconf.errors.YamlConfError` whose message is
one line.
"""

from __future__ import annotations

import os
import re
import reprlib
import stat
from pathlib import Path
from typing import Any

import yaml

from yamlconf.errors import DocumentError, FileRefused

#: Largest YAML configuration file read [bytes]; ``defaults.yaml`` is ~7 KiB.
MAX_CONFIG_BYTES = 256 * 1024
#: Deepest nesting of YAML nodes (``defaults.yaml`` needs 4).
MAX_DEPTH = 20
#: Most aliases (``*name``) in one document.
MAX_ALIASES = 100
#: Most nodes a document may stand for once its aliases are expanded.
MAX_NODES = 20_000
#: Longest scalar [characters] (a path may be 4095 bytes on Linux).
MAX_SCALAR_CHARS = 4096
#: Longest mapping key [characters].
MAX_KEY_CHARS = 100
#: Longest number (a scalar resolved as int or float) [characters].
MAX_NUMBER_CHARS = 64
#: Characters of a value quoted in an error message (about).
QUOTE_CHARS = 80

_INT_TAG = "tag:yaml.org,2002:int"
_FLOAT_TAG = "tag:yaml.org,2002:float"
_UNPRINTABLE = re.compile(r"[\x00-\x1f\x7f-\x9f\u2028\u2029]")
_WHITESPACE = re.compile(r"[\t\n\r\x0b\x0c]+")

_repr = reprlib.Repr()
_repr.maxlevel = 2
_repr.maxstring = QUOTE_CHARS - 10
_repr.maxother = QUOTE_CHARS - 10
_repr.maxlong = 40
for _name in ("maxtuple", "maxlist", "maxarray", "maxdict", "maxset", "maxfrozenset", "maxdeque"):
    setattr(_repr, _name, 4)


def brief(value: Any, limit: int = QUOTE_CHARS) -> str:
    """A one-line representation of ``value`` of at most ``limit`` characters.

    Work is bounded whatever the value (nested, recursive or aliased
    structures, huge strings or integers): :mod:`reprlib` looks at no more
    than a few elements of each container, two levels deep.
    """
    try:
        text = _repr.repr(value)
    except Exception:  # noqa: BLE001 - e.g. an int beyond the str() digit limit
        text = f"<{type(value).__name__}>"
    text = _UNPRINTABLE.sub("?", _WHITESPACE.sub(" ", text))
    return text if len(text) <= limit else text[: limit - 3] + "..."


def shorten(text: str, limit: int = 160) -> str:
    """``text`` on one line, cut in the middle to at most ``limit`` characters
    (for file names and flag values that name their source in a message)."""
    text = _UNPRINTABLE.sub("?", _WHITESPACE.sub(" ", str(text)))
    if len(text) <= limit:
        return text
    half = (limit - 3) // 2
    return text[:half] + "..." + text[len(text) - half:]


_KINDS = (
    (stat.S_ISDIR, "is a directory"), (stat.S_ISFIFO, "is a FIFO (named pipe)"),
    (stat.S_ISCHR, "is a character device"), (stat.S_ISBLK, "is a block device"),
    (stat.S_ISSOCK, "is a socket"),
)


def _not_regular(mode: int, expected: str) -> str | None:
    if stat.S_ISREG(mode):
        return None
    kind = next((text for test, text in _KINDS if test(mode)), "is not a regular file")
    return f"{kind}, expected {expected}"


def read_text(path: str | Path, max_bytes: int, expected: str = "a text file") -> str:
    """Read a regular UTF-8 text file of at most ``max_bytes`` bytes.

    The path is checked with ``stat`` before it is opened (a device is never
    opened), opened with ``O_NONBLOCK | O_NOCTTY``, checked again with
    ``fstat`` and read up to ``max_bytes + 1`` bytes, so the work is bounded
    by ``max_bytes`` whatever the path names.

    Raises
    ------
    FileRefused
        One line: no such file, not a regular file (directory, FIFO, device,
        socket), permission denied, larger than ``max_bytes``, not UTF-8.
    """
    source = shorten(str(path))
    try:
        info = os.stat(path)
        problem = _not_regular(info.st_mode, expected)
        if problem is None:
            fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_NOCTTY | os.O_CLOEXEC)
    except FileNotFoundError:
        raise FileRefused(source, "no such file") from None
    except PermissionError:
        raise FileRefused(source, "permission denied") from None
    except ValueError:
        raise FileRefused(source, "the file name contains a NUL character") from None
    except OSError as exc:
        raise FileRefused(source, f"cannot read: {exc.strerror or exc}") from None
    if problem is not None:
        raise FileRefused(source, problem)
    try:
        problem = _not_regular(os.fstat(fd).st_mode, expected)  # it may have changed since the stat
        if problem is not None:
            raise FileRefused(source, problem)
        chunks, size = [], 0
        while size <= max_bytes:
            chunk = os.read(fd, max_bytes + 1 - size)
            if not chunk:
                break
            chunks.append(chunk)
            size += len(chunk)
    except OSError as exc:
        raise FileRefused(source, f"cannot read: {exc.strerror or exc}") from None
    finally:
        os.close(fd)
    if size > max_bytes:
        raise FileRefused(source, f"larger than {max_bytes} bytes, the most read from {expected}")
    try:
        return b"".join(chunks).decode("utf-8")
    except UnicodeDecodeError as exc:
        raise FileRefused(source, f"not UTF-8 text (byte {exc.start})") from None


def lines(text: str):
    """The lines of ``text`` with their endings, one at a time (for
    :func:`csv.reader`, without a second copy of a large text in memory)."""
    start, size = 0, len(text)
    while start < size:
        end = text.find("\n", start)
        end = size if end < 0 else end + 1
        yield text[start:end]
        start = end


class _Refused(yaml.MarkedYAMLError):
    """A document beyond the reader's bounds (reported like a syntax error)."""

    def __init__(self, problem: str, mark) -> None:
        super().__init__(problem=problem, problem_mark=mark)


class _BoundedLoader(yaml.SafeLoader):
    """A SafeLoader that bounds depth and aliases while it composes."""

    def __init__(self, stream) -> None:
        super().__init__(stream)
        self._depth = 0
        self._aliases = 0

    def compose_node(self, parent, index):  # noqa: D401 - PyYAML hook
        if self.check_event(yaml.AliasEvent):
            self._aliases += 1
            if self._aliases > MAX_ALIASES:
                raise _Refused(f"more than {MAX_ALIASES} aliases", self.peek_event().start_mark)
            return super().compose_node(parent, index)
        self._depth += 1
        try:
            if self._depth > MAX_DEPTH:
                raise _Refused(f"nested deeper than {MAX_DEPTH} levels", self.peek_event().start_mark)
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1


def _construct_unique_mapping(loader: _BoundedLoader, node: yaml.MappingNode, deep: bool = False):
    seen: set = set()
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        if key in seen:
            raise yaml.constructor.ConstructorError(
                None, None, f"duplicate key {brief(key)}", key_node.start_mark
            )
        seen.add(key)
    return loader.construct_mapping(node, deep=deep)


_BoundedLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_unique_mapping)
# YAML 1.1 (PyYAML) reads 1e4 or 3.2e-7 without a dot or sign as *strings*;
# engineers write them everywhere, so resolve YAML 1.2 floats as floats too.
_BoundedLoader.add_implicit_resolver(
    _FLOAT_TAG,
    re.compile(r"^[-+]?(?:[0-9][0-9_]*)?(?:\.[0-9_]*)?(?:[eE][-+]?[0-9]+)$"),
    list("-+0123456789."),
)


def _check_graph(root: yaml.Node) -> None:
    """Refuse a composed document beyond the bounds, in work linear in its nodes.

    Counts the nodes the document stands for with its aliases expanded (each
    distinct node is visited once; its expanded size is memoised), finds a
    recursive alias, and checks every key and scalar.
    """
    size: dict[int, int] = {}
    active: set[int] = set()
    stack: list[tuple[yaml.Node, bool]] = [(root, False)]
    while stack:
        node, done = stack.pop()
        ident = id(node)
        if done:
            active.discard(ident)
            children = _children(node)
            size[ident] = 1 + sum(size[id(child)] for child in children)
            if size[ident] > MAX_NODES:
                raise _Refused(f"stands for more than {MAX_NODES} values (each alias counted expanded)",
                               node.start_mark)
            continue
        if ident in size:
            continue
        if ident in active:
            raise _Refused("a recursive alias (a node that contains itself)", node.start_mark)
        if isinstance(node, yaml.ScalarNode):
            _check_scalar(node)
            size[ident] = 1
            continue
        if isinstance(node, yaml.MappingNode):
            for key, _ in node.value:
                _check_key(key)
        active.add(ident)
        stack.append((node, True))
        stack.extend((child, False) for child in _children(node) if id(child) not in size)


def _children(node: yaml.Node) -> list:
    if isinstance(node, yaml.MappingNode):
        return [child for pair in node.value for child in pair]
    if isinstance(node, yaml.SequenceNode):
        return list(node.value)
    return []


def _check_scalar(node: yaml.ScalarNode) -> None:
    if len(node.value) > MAX_SCALAR_CHARS:
        raise _Refused(f"a value longer than {MAX_SCALAR_CHARS} characters", node.start_mark)
    if node.tag in (_INT_TAG, _FLOAT_TAG) and len(node.value) > MAX_NUMBER_CHARS:
        raise _Refused(f"a number longer than {MAX_NUMBER_CHARS} characters", node.start_mark)


def _check_key(node: yaml.Node) -> None:
    if not isinstance(node, yaml.ScalarNode):
        kind = "a list" if isinstance(node, yaml.SequenceNode) else "a mapping"
        raise _Refused(f"a key must be a name or a number, not {kind}", node.start_mark)
    if len(node.value) > MAX_KEY_CHARS or _UNPRINTABLE.search(node.value):
        raise _Refused(f"a key must be printable and at most {MAX_KEY_CHARS} characters, "
                       f"got {brief(node.value)}", node.start_mark)


def _yaml_problem(exc: yaml.YAMLError) -> str:
    """One line describing a PyYAML error, quoting at most a few characters."""
    if isinstance(exc, yaml.MarkedYAMLError):
        mark = exc.problem_mark or exc.context_mark
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark else ""
        what = exc.problem or exc.context or "malformed"
        return f"{where}{shorten(what, 120)}"
    if isinstance(exc, yaml.reader.ReaderError):
        char = exc.character if isinstance(exc.character, int) else -1
        return f"character #x{char:04x} at position {exc.position}: {shorten(str(exc.reason), 60)}"
    return shorten(str(exc), 120)


def parse_yaml(text: str, source: str) -> dict:
    """Parse a YAML document into a mapping, within the module's bounds.

    Raises
    ------
    DocumentError
        On a syntax error (with line and column), a document beyond the
        bounds, a duplicate key, or a top-level value that is not a mapping.
        An empty document is ``{}``.
    """
    loader = None
    try:
        loader = _BoundedLoader(text)  # (its reader refuses unprintable characters here)
        node = loader.get_single_node()
        if node is None:
            return {}
        _check_graph(node)
        document = loader.construct_document(node)
    except yaml.YAMLError as exc:
        raise DocumentError(source, "", f"invalid YAML: {_yaml_problem(exc)}") from None
    except RecursionError:  # cannot happen within MAX_DEPTH; kept as a last line of defence
        raise DocumentError(source, "", f"invalid YAML: nested deeper than {MAX_DEPTH} levels") from None
    finally:
        if loader is not None:
            loader.dispose()
    if not isinstance(document, dict):
        raise DocumentError(
            source, "", f"expected a mapping of sections at the top level, got {type(document).__name__}"
        )
    return document


def read_yaml_file(path: str | Path) -> dict:
    """Read and parse a YAML configuration file (at most :data:`MAX_CONFIG_BYTES`).

    Raises
    ------
    DocumentError
        If the file is missing, not a regular file, unreadable, too large,
        not UTF-8 text, not valid YAML or beyond the bounds of
        :func:`parse_yaml`; the message is one line.
    """
    try:
        text = read_text(path, MAX_CONFIG_BYTES, "a YAML file")
    except FileRefused as exc:
        raise DocumentError(exc.source, "", exc.problem) from None
    return parse_yaml(text, shorten(str(path)))
