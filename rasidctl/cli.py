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
from rasidctl.commands import check_config as check_config_command
from rasidctl.commands import design as design_command
from rasidctl.commands import plot as plot_command
from rasidctl.commands import replay as replay_command
from rasidctl.commands import reproduce as reproduce_command
from rasidctl.commands import run as run_command
from rasidctl.commands import serve as serve_command
from rasidctl.commands import service_client as service_client_commands
from rasidctl.commands import simulate as simulate_command
from rasidctl.commands import sweep as sweep_command
from rasidctl.commands import tune as tune_command
from rasidctl.config.files import shorten
from rasidctl.errors import ExitCode, RasidctlError


class OneLineErrorParser(argparse.ArgumentParser):
    """An ArgumentParser whose usage errors are one line and exit with 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        # argparse quotes the whole bad value ('invalid int value: ...'): a flag
        # may be 128 KiB long, a message quotes at most a few hundred characters
        message = shorten(message, 300)
        sys.stderr.write(f"{self.prog}: error: {message} (see '{self.prog} --help')\n")
        raise SystemExit(ExitCode.USAGE)


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineErrorParser(
        prog="rasidctl",
        description="Sliding-mode tip control of a flexible beam on a RASID drive.",
    )
    parser.add_argument("--version", action="version", version=f"rasidctl {__version__}")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=OneLineErrorParser)
    commands.required = True
    for command in (
        run_command, design_command, simulate_command, sweep_command, plot_command, check_config_command,
        reproduce_command, tune_command, replay_command, serve_command,
    ):
        command.add_parser(commands)
    service_client_commands.add_parsers(commands)  # status, history, stop, estop, clear-fault, watch
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``rasidctl`` console script; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.run(args))
    except RasidctlError as exc:
        sys.stderr.write(f"rasidctl {args.command}: error: {exc}\n")
        return int(exc.code)
    except KeyboardInterrupt:
        sys.stderr.write(f"rasidctl {args.command}: interrupted\n")
        return 130
    except BrokenPipeError:
        # The reader went away (e.g. `| head`); nothing useful left to do.
        return ExitCode.OK


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
