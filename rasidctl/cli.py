"""The ``rasidctl`` command line: parse, dispatch, turn errors into exit codes.

Each subcommand lives in :mod:`rasidctl.commands` and provides
``add_parser(subparsers)``; the parser stores the command's ``run`` function,
which returns the exit code.  Every deliberate error (a
:class:`~rasidctl.errors.RasidctlError`) becomes one line on stderr and the
exit code from :class:`rasidctl.errors.ExitCode`; bad flags exit with 2 as well.
"""

from __future__ import annotations

import argparse
import sys
from typing import Sequence

from rasidctl import __version__
from rasidctl.commands import service_client as service_client_commands
from yamlconf import shorten
from rasidctl.errors import ExitCode, RasidctlError


class OneLineErrorParser(argparse.ArgumentParser):
    """An ArgumentParser whose usage errors are one line and exit with 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        # argparse quotes the whole bad value ('invalid int value: ...'): a flag
        # may be 128 KiB long, a message quotes at most a few hundred characters
        message = shorten(message, 300)
        sys.stderr.write(f"{self.prog}: error: {message} (see '{self.prog} --help')\n")
        raise SystemExit(ExitCode.USAGE)


def _root_parser() -> tuple:
    parser = OneLineErrorParser(
        prog="rasidctl",
        description="Sliding-mode tip control of a flexible beam on a RASID drive.",
    )
    parser.add_argument("--version", action="version", version=f"rasidctl {__version__}")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=OneLineErrorParser)
    commands.required = True
    return parser, commands


def build_parser() -> argparse.ArgumentParser:
    """Every command (the controller's modules are imported here, not at import time)."""
    from rasidctl.commands import (check_config, commission, design, foxglove_bridge, identify, plot, replay,
                                   reproduce, run, serve, simulate, sweep, tune)

    parser, commands = _root_parser()
    for command in (run, design, simulate, sweep, plot, check_config, reproduce, tune, replay, serve, identify,
                    commission, foxglove_bridge):
        command.add_parser(commands)
    service_client_commands.add_parsers(commands)  # status, history, stop, estop, clear-fault, watch
    return parser


def build_client_parser() -> argparse.ArgumentParser:
    """Only the commands that talk to a running service (:data:`CLIENT_COMMANDS`): they
    start without the controller: 0.29 s against 0.87 s for a ``run`` up to its device
    (``benchmarks/bench_startup.py``)."""
    parser, commands = _root_parser()
    service_client_commands.add_parsers(commands)
    return parser


#: Parsed by :func:`build_client_parser` when they come first on the command line.
CLIENT_COMMANDS = service_client_commands.COMMANDS


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``rasidctl`` console script; returns the exit code."""
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_client_parser() if argv and argv[0] in CLIENT_COMMANDS else build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.run(args))
    except RasidctlError as exc:
        sys.stderr.write(f"rasidctl {args.command}: error: {exc}\n")
        return int(exc.code)
    except KeyboardInterrupt:
        sys.stderr.write(f"rasidctl {args.command}: interrupted\n")
        return ExitCode.INTERRUPTED
    except BrokenPipeError:
        # The reader went away (e.g. `| head`); nothing useful left to do.
        return ExitCode.OK


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
