"""The embedded emulator's flags, shared by ``run`` and ``serve``.

``--emulator``, ``--clock``, ``--true``, ``--sim-fault``, ``--sim-seed`` and
``--sim-profile`` choose and shape the built-in ``rasid-sim`` child that
stands in for the drive. They are checked with the emulator's own parsers
before anything starts, and refused next to a device (they would be
silently ignored there).
"""

from __future__ import annotations

import argparse

from rasidctl.commands.options import add_true_option, true_plant, whole_number
from rasidctl.config import Config
from rasidctl.errors import InputError
from rasidctl.runtime.connection import Emulated


def add_emulator_options(parser: argparse.ArgumentParser, title: str) -> None:
    group = parser.add_argument_group(title)
    group.add_argument("--emulator", action="store_true",
                       help="use the built-in emulator even if the configuration names a device (a dry run)")
    group.add_argument("--clock", choices=("realtime", "lockstep"), default="realtime",
                       help="emulator clock: realtime (default) or lockstep (deterministic)")
    add_true_option(group)
    group.add_argument("--sim-fault", action="append", metavar="SPEC", default=[],
                       help="inject an emulator fault, e.g. corrupt:rate=0.001 (see docs/emulator.md)")
    group.add_argument("--sim-seed", type=whole_number(0, 2**31 - 1), default=None, metavar="N",
                       help="the emulator's master random seed (noise, jitter, faults; default its own, 1)")
    group.add_argument("--sim-profile", metavar="NAME", default=None,
                       help="the emulated drive's model error: ideal (default, the paper's model), realistic "
                       "(friction, cogging, k_f, a second beam mode, accelerometer bias and low-pass, camera "
                       "delay jitter), or effect+effect; the controller is not told (docs/emulator.md)")


def check_device_choice(args: argparse.Namespace) -> None:
    if args.emulator and getattr(args, "device", None):
        raise InputError("--emulator and --device exclude each other")


def emulator_settings(args: argparse.Namespace, config: Config, device: str | None) -> Emulated:
    """The emulator's settings (:class:`rasidctl.runtime.connection.Emulated`), every flag
    checked; with a ``device``, a refusal if any of them was given."""
    if device is not None and (args.true or args.sim_fault or args.clock != "realtime"
                               or args.sim_profile is not None or args.sim_seed is not None):
        raise InputError("--clock, --true, --sim-fault, --sim-profile and --sim-seed apply to the emulator only, "
                         "not with a device")
    true_params = []
    if args.true:
        plant = true_plant(args)  # validates names and values
        true_params = [(name, getattr(plant, name)) for name, _ in args.true]
    _check_faults(args.sim_fault)
    return Emulated(clock=args.clock, true_params=tuple(true_params), faults=tuple(args.sim_fault),
                    profile=_profile(args.sim_profile), seed=args.sim_seed)


def _profile(text: str | None) -> str:
    """``--sim-profile`` by the emulator's own parser."""
    if text is None:
        return "ideal"
    from sim_device.errors import SimDeviceError
    from sim_device.profile import parse_profile

    try:
        return parse_profile(text, "--sim-profile").name
    except SimDeviceError as exc:
        raise InputError(str(exc)) from None


def _check_faults(specs: list) -> None:
    """``--sim-fault`` specs by the emulator's own parser."""
    if not specs:
        return
    from sim_device.errors import SimDeviceError
    from sim_device.faults import parse_fault

    for spec in specs:
        try:
            parse_fault(spec, f"--sim-fault {spec[:80]}")
        except SimDeviceError as exc:
            raise InputError(str(exc)) from None
