"""yamlconf — reading configuration files someone handed us, with bounded work.

No physics and no project imports: both ``rasidctl`` and the emulator
``sim_device`` read their YAML through it, so both read a document the same
way (YAML 1.2 floats such as ``1.5e5``, duplicate keys refused, every
resource bounded, errors one line with line and column). Each keeps its own
schema and its own error root (:mod:`yamlconf.errors`).
"""

from yamlconf.errors import DocumentError, FileRefused, YamlConfError
from yamlconf.reader import (MAX_CONFIG_BYTES, MAX_KEY_CHARS, QUOTE_CHARS, brief, lines, parse_yaml, read_text,
                             read_yaml_file, shorten)

__all__ = ["DocumentError", "FileRefused", "YamlConfError", "MAX_CONFIG_BYTES", "MAX_KEY_CHARS", "QUOTE_CHARS",
           "brief", "lines", "parse_yaml", "read_text", "read_yaml_file", "shorten"]
