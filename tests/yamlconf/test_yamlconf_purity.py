"""yamlconf knows no physics and no project package: both programs can use it."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import yamlconf

PACKAGE = Path(yamlconf.__file__).resolve().parent
FORBIDDEN = {"rasidctl", "sim_device", "firmware_protocol", "numpy", "scipy", "asyncio", "serial", "socket"}


def test_yamlconf_imports_no_project_package_and_no_numerics():
    modules = sorted(PACKAGE.glob("*.py"))
    assert len(modules) >= 3
    for path in modules:
        names = set()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                names |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module.split(".")[0])
        assert not names & FORBIDDEN, f"{path.name} imports {sorted(names & FORBIDDEN)}"


@pytest.mark.parametrize("text, value", [("kp: 1.5e5\n", 150000.0), ("kp: 1e4\n", 10000.0), ("kp: 150000\n", 150000)])
def test_yaml_1_2_floats_are_numbers(text, value):
    assert yamlconf.parse_yaml(text, "t.yaml") == {"kp": value}


def test_a_duplicate_key_is_refused_with_line_and_column_under_the_package_root():
    with pytest.raises(yamlconf.YamlConfError, match=r"t.yaml: invalid YAML: line 2, column 1: duplicate key 'kp'"):
        yamlconf.parse_yaml("kp: 1\nkp: 2\n", "t.yaml")


def test_both_programs_read_the_same_document_the_same_way(tmp_path):
    from rasidctl.config.files import read_yaml_file
    from sim_device.config import _read_yaml

    path = tmp_path / "c.yaml"
    path.write_text("drive:\n  kp: 1.5e5\n  kd: 1.2e3\n")
    assert read_yaml_file(path) == _read_yaml(path, str(path)) == {"drive": {"kp": 150000.0, "kd": 1200.0}}
