"""The exit codes and the error classes in one place (rasidctl.errors)."""

from __future__ import annotations

import importlib
import pkgutil
import subprocess
import sys

import rasidctl
from rasidctl import cli
from rasidctl.errors import ExitCode, RasidctlError


def _error_classes() -> set:
    for module in pkgutil.walk_packages(rasidctl.__path__, "rasidctl."):
        if not module.name.endswith("__main__"):  # that one runs the CLI
            importlib.import_module(module.name)
    found, todo = set(), [RasidctlError]
    while todo:
        cls = todo.pop()
        found.add(cls)
        todo.extend(cls.__subclasses__())
    return found


def test_every_error_class_of_the_package_carries_an_exit_code_of_the_enum():
    classes = _error_classes()
    assert len(classes) > 10  # the walk found the package's classes, not only the root
    for cls in classes:
        assert cls.code in set(ExitCode), cls


def test_bad_input_exits_2_an_impossible_design_3_and_any_other_deliberate_error_1(monkeypatch, capsys):
    from rasidctl.errors import DesignError, InputError
    from rasidctl.method.trajectory import TrajectoryError

    for error, code in ((TrajectoryError("no such move"), 2), (InputError("x"), 2), (DesignError("y"), 3),
                        (RasidctlError("z"), 1)):
        def fail(args, error=error):
            raise error
        parser = cli.build_parser()
        args = parser.parse_args(["design"])
        monkeypatch.setattr(cli, "build_parser", lambda args=args: type("P", (), {"parse_args": lambda self, a: args})())
        monkeypatch.setattr(args, "run", fail, raising=False)
        assert cli.main(["design"]) == code
        assert capsys.readouterr().err.strip() == f"rasidctl design: error: {error}"


def test_star_import_gives_every_name_of_all():
    namespace: dict = {}
    exec("from rasidctl import *", namespace)
    assert set(rasidctl.__all__) <= set(namespace)
    assert namespace["ExitCode"].USAGE == 2


def test_an_exit_code_reaches_the_shell_as_its_number():
    proc = subprocess.run([sys.executable, "-m", "rasidctl.cli", "design", "--r", "-1"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1
