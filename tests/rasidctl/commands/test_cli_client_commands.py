"""The service's client commands start without the controller: same parser, a fraction of the start-up."""

from __future__ import annotations

import subprocess
import sys

import pytest

from rasidctl import cli


def _subcommands(parser) -> set:
    (action,) = [a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction"]
    return set(action.choices)


def test_the_client_parser_holds_exactly_the_client_commands_of_the_full_parser():
    full = cli.build_parser()
    clients = cli.build_client_parser()
    assert _subcommands(clients) == cli.CLIENT_COMMANDS
    assert cli.CLIENT_COMMANDS <= _subcommands(full)
    for name in cli.CLIENT_COMMANDS:  # the same flags either way
        a = [sorted(o for act in p._subparsers._actions[-1].choices[name]._actions for o in act.option_strings)
             for p in (full, clients)]
        assert a[0] == a[1], name


def test_a_client_command_loads_neither_scipy_nor_the_controller():
    code = ("import sys\nfrom rasidctl.cli import main\n"
            "rc = main(['status', '--socket', '/nonexistent/rasidctl.sock'])\n"
            "print(rc, 'scipy' in sys.modules, 'rasidctl.method.design' in sys.modules)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.stdout.split() == ["14", "False", "False"], done.stderr  # 14: no service
    assert "no service on /nonexistent/rasidctl.sock" in done.stderr


def test_any_other_command_is_parsed_by_the_full_parser(monkeypatch, capsys):
    monkeypatch.setattr(cli, "build_client_parser", lambda: pytest.fail("the client parser for another command"))
    with pytest.raises(SystemExit) as leaving:
        cli.main(["design", "--help"])
    assert leaving.value.code == 0 and "usage: rasidctl design" in capsys.readouterr().out
