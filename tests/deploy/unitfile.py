"""Reading deploy/rasidctl.service the way systemd does, for the tests.

Only what the tests need: sections, ``Key=value`` lines (a key may repeat;
an empty assignment resets the list), comments, and the ``ExecStart=``
command line with systemd's variable expansion (``${VAR}`` stays one word,
``$VAR`` is split on whitespace; systemd.service(5), "Command lines").
"""

from __future__ import annotations

import re
import shlex
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
DEPLOY = ROOT / "deploy"
UNIT = DEPLOY / "rasidctl.service"
SERVE_UNIT = DEPLOY / "rasidctl-serve.service"
FOXGLOVE_UNIT = DEPLOY / "rasidctl-foxglove.service"
OPERATIONS = ROOT / "docs" / "operations.md"
TELEMETRY = ROOT / "docs" / "telemetry.md"
#: Every unit, and the document that quotes its ``systemd-analyze security`` score.
UNIT_DOCS = {UNIT: OPERATIONS, SERVE_UNIT: OPERATIONS, FOXGLOVE_UNIT: TELEMETRY}
RULES = DEPLOY / "99-rasid.rules"
EXAMPLE_CONFIG = DEPLOY / "rasidctl.yaml"
#: Where docs/operations.md installs things (the unit refers to them).
INSTALLED_BINARY = "/opt/rasidctl/bin/rasidctl"
INSTALLED_CONFIG = "/etc/rasidctl/config.yaml"


def parse_unit(text: str) -> dict:
    """``{section: {key: [values]}}`` of a unit file."""
    sections: dict = {}
    current = None
    for raw in text.splitlines():
        line = raw.strip()
        if not line or line[0] in "#;":
            continue
        if line.startswith("[") and line.endswith("]"):
            current = sections.setdefault(line[1:-1], {})
            continue
        key, sep, value = line.partition("=")
        if not sep or current is None:
            raise ValueError(f"not a unit line: {raw!r}")
        values = current.setdefault(key.strip(), [])
        if value.strip() == "":
            values.clear()
        else:
            values.append(value.strip())
    return sections


def load_unit(path: Path = UNIT) -> dict:
    return parse_unit(path.read_text(encoding="utf-8"))


def service(unit: dict, key: str, default=None):
    """The last value of ``[Service] key`` (or ``default``)."""
    values = unit.get("Service", {}).get(key)
    return values[-1] if values else default


def exec_start(unit: dict, environment: dict) -> list:
    """The ``ExecStart=`` argv with systemd's ``${VAR}`` / ``$VAR`` expansion."""
    (line,) = unit["Service"]["ExecStart"]
    line = line.lstrip("@-:+!")  # prefixes (none expected, but harmless)
    argv = []
    for word in shlex.split(line):
        whole = re.fullmatch(r"\$\{(\w+)\}", word)
        if whole:
            argv.append(environment[whole.group(1)])
            continue
        split = re.fullmatch(r"\$(\w+)", word)
        if split:
            argv.extend(environment[split.group(1)].split())
            continue
        argv.append(re.sub(r"\$\{(\w+)\}", lambda m: environment[m.group(1)], word))
    return argv
