"""Flag parsers and the shared ``--config`` handling of the subcommands.

Flags that set configuration values are turned into override layers for
:func:`rasidctl.config.load_config`, one per flag, so a bad value is reported
with the flag that carried it and validated by the same rules as a file.
"""

from __future__ import annotations

import argparse
from typing import Any, Callable

from rasidctl.config import Config, load_config


def float_list(text: str) -> list[float]:
    """``"0,100,0.01"`` → ``[0.0, 100.0, 0.01]`` (argparse type)."""
    try:
        return [float(item) for item in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated numbers, e.g. 0,100,0.01, got {text!r}"
        ) from None


def complex_list(text: str) -> list[list[float]]:
    """``"0.9,0.7+0.2j,0.7-0.2j"`` → ``[[0.9, 0], [0.7, 0.2], [0.7, -0.2]]``."""
    try:
        values = [complex(item.replace(" ", "")) for item in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated real or complex numbers, e.g. 0.9,0.7+0.2j,0.7-0.2j, got {text!r}"
        ) from None
    return [[v.real, v.imag] for v in values]


#: The most worker processes a flag may ask for (far above any machine here; a bound, not a tuning).
MAX_JOBS = 1024


def whole_number(low: int, high: int):
    """An argparse type: a whole number in ``[low, high]`` (a flag is hostile input:
    every count a user sends is bounded before anything runs)."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f"expected {low} to {high}, got {text!r}")
        return value

    return parse


def positive_number(text: str) -> float:
    """An argparse type: a finite number > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not 0.0 < value < float("inf"):
        raise argparse.ArgumentTypeError(f"expected a value > 0, got {text!r}")
    return value


def add_log_level_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--log-level", choices=("debug", "info", "warning", "error"), default="info",
                        help="least severe log line written to stderr (default info)")


def add_record_format_option(parser: argparse.ArgumentParser) -> None:
    from rasidctl.runtime.recorders import FORMATS

    parser.add_argument("--record-format", choices=FORMATS, default="csv",
                        help="the format of --record-dir's recordings: csv (default: the CSV and its frame log) "
                             "or mcap (one MCAP file for Foxglove and PlotJuggler, docs/telemetry.md)")


def add_config_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--config", metavar="FILE", help="YAML file overriding the built-in defaults key by key"
    )


#: (flag, attribute on args, function building the nested override mapping)
FlagOverride = tuple[str, str, Callable[[Any], dict]]


def load_with_flags(args: argparse.Namespace, flags: list[FlagOverride]) -> Config:
    """Load ``--config`` and apply every given flag as its own override layer;
    with a law, that law's tuned parameters first (``tuned:``). A command that runs a law
    (``args.law_from_config``: run, check-config) and was given no ``--controller`` runs the
    configuration's ``control.law`` (else :data:`rasidctl.method.laws.DEFAULT_LAW`), and
    ``args.controller`` says which; the others (replay: the recorded law) keep ``None``."""
    layers = []
    for flag, attribute, build in flags:
        value = getattr(args, attribute, None)
        if value is not None:
            layers.append((f"command line ({flag})", build(value)))
    if getattr(args, "law_from_config", False) and args.controller is None:
        from rasidctl.method.laws import law_of

        args.controller = law_of(None, load_config(args.config, layers))
    return load_config(args.config, layers, law=getattr(args, "controller", None))


def true_assignment(text: str) -> tuple[str, float]:
    """``"m2=2.95"`` → ``("m2", 2.95)`` (argparse type for ``--true``)."""
    name, sep, value = text.partition("=")
    try:
        if not sep or not name:
            raise ValueError
        return name.strip(), float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, e.g. m2=2.95, got {text!r}") from None


def true_plant(args: argparse.Namespace):
    """The true plant parameters: the configured ones (``--config``'s ``plant:`` over the defaults;
    never a law's ``tuned:`` model, which is what the law believes, not the machine) with ``--true``
    applied.

    Validated by the same rules as the configuration's ``plant`` section, so
    ``--true m2=-1`` or ``--true mass=3`` are refused with the flag named.
    """
    assignments = getattr(args, "true", None) or []
    layers = [("command line (--true)", {"plant": dict(assignments)})] if assignments else []
    return load_config(args.config, layers).plant


def add_true_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--true", type=true_assignment, action="append", metavar="NAME=VALUE",
        help="a parameter of the true (simulated) plant, e.g. m2=2.95; repeatable",
    )


#: The design flags (every command that designs a controller), as configuration layers.
DESIGN_FLAGS = [
    ("--q", "q", lambda v: {"design": {"q": v}}),
    ("--r", "r", lambda v: {"design": {"r": v}}),
    ("--eps", "eps", lambda v: {"design": {"eps": v}}),
    ("--method", "method", lambda v: {"design": {"method": v}}),
    ("--surface", "surface", lambda v: {"design": {"surface": v}}),
    ("--poles", "poles", lambda v: {"design": {"sliding_poles": v, "surface": "poles"}}),
]


def add_design_options(parser: argparse.ArgumentParser) -> None:
    """Flags shared by every command that designs a controller."""
    add_config_option(parser)
    parser.add_argument("--q", type=float_list, metavar="Q1,Q2,Q3", help="diagonal of Q (order n-1)")
    parser.add_argument("--r", type=float, metavar="R", help="input weight r")
    parser.add_argument("--eps", type=float, metavar="EPS", help="Eq. 12 margin epsilon")
    parser.add_argument("--method", choices=("foh", "zoh"), help="discretisation of the design model")
    parser.add_argument("--surface", choices=("lqr", "poles"), help="surface design method")
    parser.add_argument(
        "--poles", type=complex_list, metavar="P1,P2,P3",
        help="z-plane sliding poles (implies --surface poles), e.g. 0.9,0.7+0.2j,0.7-0.2j",
    )


def add_trajectory_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--trajectory", default="55mm", metavar="NAME",
        help="preset (55mm), '<N>mm' with the default limits, or a CSV file t,x_d,v_d,a_d",
    )
    parser.add_argument("--cycles", type=int, metavar="N", help="number of 0 -> D -> 0 cycles")
