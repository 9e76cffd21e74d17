"""The schema engine: layered YAML documents → frozen, validated dataclasses.

A schema is a tree of frozen dataclasses whose fields are declared with

* :func:`leaf` — a value checked by a parser of :mod:`yamlconf.values` (or
  the program's own), which raises :class:`~yamlconf.values.Invalid` naming
  what it expected;
* :func:`located` — a value whose parser reports its own errors and is told
  where the value came from (``"my.yaml: faults"``), for values with their
  own small language (a fault spec, a profile name);
* :func:`section` — a nested mapping held by another schema dataclass;
* :func:`mapping_of` — a mapping of user-chosen names to sections.

:class:`Layers` holds the documents, lowest first (the packaged defaults, a
user file, one mapping per command-line flag), deep-merges them key by key
and remembers which layer set each key. :meth:`Layers.build` validates the
merged document exactly once: an unknown key (with the closest known key
suggested), a missing key, a wrong value, and a cross-field rule (a
dataclass's ``_check(fail)`` method, called once the section is built) are
each one :class:`~yamlconf.errors.DocumentError` naming the layer that set
the key, the dotted key path and the problem::

    my.yaml: plant.m1: expected a number > 0 [kg], got -8

A ``null`` section in a layer changes nothing (a file with an empty or
commented-out section is the defaults); ``null`` for a leaf is the value
``None``, which only an :func:`~yamlconf.values.optional` parser accepts.

Both ``rasidctl`` (:mod:`rasidctl.config`) and the emulator
(:mod:`sim_device.config`) declare their schemas with this engine, so a
document means the same to both.
"""

from __future__ import annotations

import dataclasses
import difflib
from typing import Any, Callable, Iterable, Mapping

from yamlconf.errors import DocumentError
from yamlconf.reader import MAX_KEY_CHARS, brief, shorten
from yamlconf.values import Invalid, Parser

__all__ = ["Layers", "REQUIRED", "leaf", "located", "mapping_of", "section", "to_plain"]

#: ``missing=`` of a :func:`leaf` that every document must give.
REQUIRED = object()


def leaf(parser: Parser, doc: str, missing: Any = REQUIRED) -> Any:
    """Declare a leaf field: its parser, a one-line description and, if the
    key may be left out of every layer, the value it then takes."""
    return dataclasses.field(metadata={"parse": parser, "doc": doc, "missing": missing})


def located(parser: Callable[[Any, str], Any], doc: str) -> Any:
    """Declare a leaf whose ``parser(value, where)`` raises its own errors;
    ``where`` is ``"<source>: <dotted key>"``."""
    return dataclasses.field(metadata={"parse_at": parser, "doc": doc, "missing": REQUIRED})


def section(cls: type, doc: str) -> Any:
    """Declare a nested section held by schema dataclass ``cls``."""
    return dataclasses.field(metadata={"section": cls, "doc": doc})


def mapping_of(cls: type, doc: str) -> Any:
    """Declare a mapping of user-chosen names to sections of class ``cls``."""
    return dataclasses.field(metadata={"mapping_of": cls, "doc": doc})


def _dotted(path: Iterable) -> str:
    """The dotted key path for a message; odd keys (long, unprintable) are shortened."""
    return ".".join(shorten(str(p), MAX_KEY_CHARS) for p in path)


class Layers:
    """Documents merged key by key, lowest first, each remembered by its source.

    Parameters
    ----------
    base : mapping
        The lowest layer (the packaged defaults): it must hold every
        required key.
    source : str
        Its name in messages; a cross-field rule broken by the base alone
        is blamed on it, otherwise on a layer that set a key of the section.
    """

    def __init__(self, base: Mapping, source: str) -> None:
        self.base_source = source
        self.document: dict = dict(base)
        self._sources: dict[tuple, str] = {}

    def apply(self, layer: Mapping, source: str) -> None:
        """Merge ``layer`` over the document; ``source`` names it in messages."""
        self.document = self._merge(self.document, layer, source, ())

    def _merge(self, base: Mapping, override: Mapping, source: str, prefix: tuple) -> dict:
        merged = dict(base)
        for key, value in override.items():
            path = prefix + (key,)
            below = merged.get(key)
            if value is None and isinstance(below, Mapping):
                continue  # an empty section changes nothing
            if isinstance(value, Mapping) and isinstance(below, Mapping):
                merged[key] = self._merge(below, value, source, path)
            else:
                merged[key] = value
                self._sources[path] = source
        return merged

    def source_of(self, path: tuple) -> str:
        """The layer that set ``path`` (or the nearest enclosing key)."""
        for cut in range(len(path), 0, -1):
            if path[:cut] in self._sources:
                return self._sources[path[:cut]]
        return self.base_source

    def build(self, cls: type) -> Any:
        """Validate the merged document against schema ``cls`` and construct it.

        Raises
        ------
        DocumentError
            The first problem found, naming its source and key path.
        """
        return self._build(cls, self.document, ())

    def _fail(self, path: tuple, problem: str, source: str | None = None) -> None:
        raise DocumentError(self.source_of(path) if source is None else source, _dotted(path), problem)

    def _build(self, cls: type, raw: Any, path: tuple) -> Any:
        if not isinstance(raw, Mapping):
            self._fail(path, f"expected a mapping (section), got {brief(raw)}")
        fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
        for key in raw:
            if key not in fields:
                hint = difflib.get_close_matches(str(key), list(fields), n=1)
                suggestion = f"; did you mean '{hint[0]}'?" if hint else f"; known keys: {', '.join(fields)}"
                self._fail(path + (key,), f"unknown key{suggestion}")
        values = {name: self._field(spec, raw, path + (name,)) for name, spec in fields.items()}
        instance = cls(**values)
        check = getattr(instance, "_check", None)
        if check is not None:
            check(lambda key, problem: self._broken_rule(path, key, problem))
        return instance

    def _field(self, spec: dataclasses.Field, raw: Mapping, key_path: tuple) -> Any:
        meta = spec.metadata
        name = key_path[-1]
        if name not in raw:
            if "mapping_of" in meta:
                return {}
            if meta.get("missing", REQUIRED) is not REQUIRED:
                return meta["missing"]
            self._fail(key_path, "missing required key", self.source_of(key_path[:-1]))
        value = raw[name]
        if "section" in meta:
            return self._build(meta["section"], value, key_path)
        if "mapping_of" in meta:
            if not isinstance(value, Mapping):
                self._fail(key_path, f"expected a mapping of names, got {brief(value)}")
            return {str(item): self._build(meta["mapping_of"], sub, key_path + (str(item),))
                    for item, sub in value.items()}
        if "parse_at" in meta:
            return meta["parse_at"](value, f"{self.source_of(key_path)}: {_dotted(key_path)}")
        try:
            return meta["parse"](value)
        except Invalid as exc:
            self._fail(key_path, f"expected {exc}, got {brief(value)}")

    def _broken_rule(self, path: tuple, key: str, problem: str) -> None:
        """A cross-field rule of the section at ``path`` failed at ``key`` (dotted
        keys reach into subsections): blame the key's own source, or else
        whichever layer set a value in this section (the base alone is fine)."""
        key_path = path + tuple(key.split("."))
        source = self.source_of(key_path)
        if source == self.base_source:
            source = next((src for p, src in self._sources.items() if p[: len(path)] == path), self.base_source)
        self._fail(key_path, problem, source)


def to_plain(value: Any) -> Any:
    """Plain data (JSON/YAML-ready) of a built schema object."""
    if dataclasses.is_dataclass(value):
        return {f.name: to_plain(getattr(value, f.name)) for f in dataclasses.fields(value) if f.init}
    if isinstance(value, Mapping):
        return {k: to_plain(v) for k, v in value.items()}
    if isinstance(value, tuple):
        return [to_plain(v) for v in value]
    if isinstance(value, complex):
        return [value.real, value.imag]
    return value
