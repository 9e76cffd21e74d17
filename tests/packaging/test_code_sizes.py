"""The packages stay made of small parts: no class sets more than 30 attributes, no function
is longer than 80 lines (issue 26; the tests, the benchmarks and the tools aside)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("rasidctl", "sim_device", "firmware_protocol", "yamlconf")
MAX_ATTRIBUTES = 30
MAX_LINES = 80


def _sources():
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            yield path, ast.parse(path.read_text(), str(path))


def _attributes(cls: ast.ClassDef) -> set:
    """The ``self.<name>`` a class's methods assign (plain, annotated or augmented)."""
    names = set()
    for node in ast.walk(cls):
        targets = node.targets if isinstance(node, ast.Assign) else (
            [node.target] if isinstance(node, (ast.AnnAssign, ast.AugAssign)) else [])
        for target in targets:
            for part in ast.walk(target):
                if isinstance(part, ast.Attribute) and isinstance(part.value, ast.Name) and part.value.id == "self":
                    names.add(part.attr)
    return names


def test_the_size_rules_see_the_packages():
    files = list(_sources())
    assert len(files) > 150 and any(path.name == "loop.py" for path, _ in files)


def test_no_class_sets_more_than_30_attributes():
    big = {f"{path.relative_to(ROOT)}:{node.name}": len(_attributes(node))
           for path, tree in _sources() for node in ast.walk(tree) if isinstance(node, ast.ClassDef)}
    assert max(big.values()) > 10  # the rule measures something
    assert {name: n for name, n in big.items() if n > MAX_ATTRIBUTES} == {}


def test_no_function_is_longer_than_80_lines():
    long = {f"{path.relative_to(ROOT)}:{node.name}": node.end_lineno - node.lineno + 1
            for path, tree in _sources() for node in ast.walk(tree)
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef))}
    assert max(long.values()) > 40
    assert {name: n for name, n in long.items() if n > MAX_LINES} == {}


@pytest.mark.parametrize("source, attributes", [
    ("class A:\n    def __init__(self):\n        self.a = 1\n        self.b: int = 2\n        self.a += 1\n", 2),
    ("class A:\n    def f(self, other):\n        other.x = 1\n        self.y, self.z = 1, 2\n", 2),
])
def test_the_attribute_count_counts_what_a_class_assigns_to_itself(source, attributes):
    cls = next(node for node in ast.walk(ast.parse(source)) if isinstance(node, ast.ClassDef))
    assert len(_attributes(cls)) == attributes
