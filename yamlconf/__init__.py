"""yamlconf — configuration files someone handed us: bounded reading and one schema engine.

No physics and no project imports: both ``rasidctl`` and the emulator
``sim_device`` read their YAML through it and declare their schemas with it,
so both read a document the same way (YAML 1.2 floats such as ``1.5e5``,
duplicate keys refused, every resource bounded, layers merged key by key,
errors one line naming the source, the key path and what was expected).

* :mod:`yamlconf.reader` — a file or text → a YAML mapping, within bounds;
* :mod:`yamlconf.values` — parsers of a raw value (numbers with bounds and
  units, whole numbers, choices, lists, paths);
* :mod:`yamlconf.schema` — dataclass schemas, :class:`~yamlconf.schema.Layers`.

Each program keeps its own schema and its own error root
(:mod:`yamlconf.errors` is this package's).
"""

from yamlconf.errors import DocumentError, FileRefused, YamlConfError
from yamlconf.reader import (MAX_CONFIG_BYTES, MAX_KEY_CHARS, QUOTE_CHARS, brief, lines, parse_yaml, read_text,
                             read_yaml_file, shorten)
from yamlconf.schema import REQUIRED, Layers, leaf, located, mapping_of, section, to_plain
from yamlconf.values import Invalid

__all__ = ["DocumentError", "FileRefused", "YamlConfError", "MAX_CONFIG_BYTES", "MAX_KEY_CHARS", "QUOTE_CHARS",
           "brief", "lines", "parse_yaml", "read_text", "read_yaml_file", "shorten",
           "REQUIRED", "Layers", "leaf", "located", "mapping_of", "section", "to_plain", "Invalid"]
