"""The test environment is pinned, and the pin is the one the README's test command and CI install.

``constraints.txt`` holds every distribution ``pip install -e '.[test]'``
brings, each at one version (``name==version``): the environment the
committed results were measured in. A dependency added to ``pyproject.toml``
without being pinned fails here.
"""

from __future__ import annotations

import re
import tomllib
from importlib import metadata
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PIN = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==([A-Za-z0-9.+!_-]+)$")
#: What a virtual environment has before anything is installed, and the project itself.
NOT_PINNED = {"pip", "setuptools", "wheel", "rasidctl"}


def _canonical(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _pins() -> dict:
    pins = {}
    for line in (ROOT / "constraints.txt").read_text(encoding="utf-8").splitlines():
        if not line.strip() or line.startswith("#"):
            continue
        match = PIN.match(line.strip())
        assert match, f"constraints.txt: {line!r} is not name==version"
        pins[_canonical(match.group(1))] = match.group(2)
    return pins


def test_every_distribution_of_the_test_environment_is_pinned_once():
    pins = _pins()
    installed = {_canonical(d.metadata["Name"]) for d in metadata.distributions()} - NOT_PINNED
    assert installed <= set(pins), f"not in constraints.txt: {sorted(installed - set(pins))}"


def test_every_dependency_and_test_extra_of_pyproject_is_pinned():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    wanted = project["dependencies"] + project["optional-dependencies"]["test"]
    names = {_canonical(re.match(r"[A-Za-z0-9._-]+", spec).group(0)) for spec in wanted}
    assert names <= set(_pins()), sorted(names - set(_pins()))


def test_the_readme_test_command_and_ci_install_with_the_constraints():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    command = re.search(r"^python3 -m venv \.venv && \.venv/bin/pip install -q -e '\.\[test\]' .*pytest.*$",
                        readme, re.MULTILINE)
    assert command and "-c constraints.txt" in command.group(0), "README's test command"
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    assert 'constraints=(-c constraints.txt)' in ci and '"${constraints[@]}"' in ci
    # the same pytest invocation in both
    assert command.group(0).split("&& ")[-1] in ci
