"""The protocol package is a pure codec: no I/O, no asyncio, no project deps."""

import ast
from pathlib import Path

import firmware_protocol

PACKAGE = Path(firmware_protocol.__file__).resolve().parent
FORBIDDEN = {"asyncio", "serial", "socket", "select", "threading", "rasidctl",
             "sim_device", "numpy", "logging", "structlog"}


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return names


def test_package_imports_no_io_asyncio_or_other_project_package():
    modules = sorted(PACKAGE.glob("*.py"))
    assert len(modules) >= 10
    for path in modules:
        bad = _imports(path) & FORBIDDEN
        assert not bad, f"{path.name} imports {sorted(bad)}"
