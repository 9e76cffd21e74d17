"""``rasidctl commission``: measure the machine, verify every law on it, write its best configuration.

1. the configuration and the device are checked, then ``identify``'s two
   experiments run (its small multisine, each motion through the pre-motion
   check) and the beam and the drive's effects are fitted (exit 4 when they
   cannot be);
2. each law of ``--controllers`` is configured with the identified plant and
   drive (:mod:`rasidctl.commission.candidates`) and verified in the loop on
   the drive, a short move and then the full trajectory
   (:mod:`rasidctl.commission.verify`);
3. the accepted law of the smallest tip MSE is chosen, and ``--out`` gets one
   configuration file: the identified sections, ``control.law`` and its tuned
   values, with a header saying when and how it was measured (never over an
   existing file; nothing written when no law was accepted or the
   commissioning was interrupted).

docs/commissioning.md.
"""

from __future__ import annotations

import argparse
import signal
import sys
import time
from pathlib import Path

from rasidctl.commands.emulator_options import add_emulator_options, check_device_choice, emulator_settings
from rasidctl.commands.options import (add_config_option, add_log_level_option, add_record_format_option,
                                       load_with_flags, whole_number)
from rasidctl.errors import ExitCode, InputError, RasidctlError
from rasidctl.output.plain import print_json
from rasidctl.runtime import stop_requests

FLAGS = [("--device", "device", lambda v: {"runtime": {"device": v}})]


class Interrupted(RasidctlError):
    """A signal stopped the commissioning (the run in progress made its controlled stop)."""

    code = ExitCode.INTERRUPTED


def add_parser(commands) -> None:
    parser = commands.add_parser(
        "commission",
        help="measure the machine, verify every law on it and write its best configuration",
        description="Identify the beam and the drive's effects, verify each law in the loop on the drive (a "
        "short move, then the full trajectory), choose the best by measured tip error and write one "
        "configuration file with control.law set. docs/commissioning.md.",
    )
    add_config_option(parser)
    parser.add_argument("--device", metavar="PATH", help="tty of the drive (default: the built-in emulator)")
    parser.add_argument("--out", metavar="F.yaml", help="write the chosen configuration here (a new file)")
    parser.add_argument("--controllers", metavar="LIST",
                        help="the laws to verify, comma-separated (default: every law but vsc-paper and pd-paper)")
    parser.add_argument("--trajectory", default="55mm", help="the full move each law is verified on (default 55mm)")
    parser.add_argument("--cycles", type=whole_number(1, 100), default=None, metavar="N",
                        help="its cycles (default: the configuration's trajectory.cycles)")
    parser.add_argument("--record-dir", metavar="DIR",
                        help="keep the identification's and every verification's recordings in DIR")
    parser.add_argument("--from", dest="source", metavar="RECORDING",
                        help="identify from this recording of an earlier identification (its estimation "
                             "experiment, as --record-dir keeps it) instead of running the experiments; the "
                             "laws are still verified on the drive")
    parser.add_argument("--validate", metavar="RECORDING",
                        help="with --from: the held-out recording (its validation experiment; default: the "
                             "last 30 %% of --from)")
    add_record_format_option(parser)
    parser.add_argument("--json", action="store_true", help="print the result as one JSON object")
    add_log_level_option(parser)
    add_emulator_options(parser, "embedded emulator (no --device)")
    # identify's own experiment options, at their defaults (commission runs its experiments as they are)
    parser.set_defaults(run=run, amplitude=None, periods=None, seed=None)


class _Signals:
    """SIGINT and SIGTERM between the runs: noted (:mod:`rasidctl.runtime.stop_requests`), so the
    next run stops before it enables the drive and the commissioning stops at its next step (a
    run in progress handles them itself: its controlled stop). The process's own handlers are
    given back at the end (:meth:`restore`)."""

    def __init__(self) -> None:
        self.received: list = []
        self._previous = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
        stop_requests.clear()
        for sig in self._previous:
            signal.signal(sig, self._note)

    def _note(self, number, _frame) -> None:
        name = signal.Signals(number).name
        self.received.append(name)
        stop_requests.note(name)

    def check(self, done: list) -> None:
        if self.received:
            raise Interrupted(f"{self.received[0]}: stopped after {', '.join(done) or 'nothing'}; nothing written")

    def restore(self) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        stop_requests.clear()


def commission(args: argparse.Namespace, progress) -> tuple:
    """Identify, then verify each law.

    Parameters
    ----------
    args : argparse.Namespace
        The command's flags (``identify``'s experiment options at their defaults).
    progress : callable
        Takes one line of progress (stderr).

    Returns
    -------
    tuple
        ``(Commissioning, the document the file is written over, its header lines)``.

    Raises
    ------
    RasidctlError
        Bad input (2), an identification that cannot determine the model (4) or a drive that
        cannot run it (its run's code), a signal (:class:`Interrupted`, 130): nothing written.
    """
    from rasidctl.commission.candidates import parse_controllers
    from rasidctl.config.files import read_yaml_file

    controllers = parse_controllers(args.controllers)
    if args.validate is not None and args.source is None:
        raise InputError("--validate needs --from")
    check_device_choice(args)
    config = load_with_flags(args, FLAGS)
    base = read_yaml_file(args.config) if args.config is not None else {}
    device = None if args.emulator else config.runtime.device
    emulated = emulator_settings(args, config, device)  # (every emulator flag checked; refused with a device)
    record_dir = Path(args.record_dir) if args.record_dir is not None else None
    if record_dir is not None and not record_dir.is_dir():
        raise InputError(f"--record-dir {args.record_dir}: not a directory")
    signals, done = _Signals(), []
    try:
        return _identify_and_verify(args, config, base, device, emulated, record_dir, controllers, signals, done,
                                    progress)
    finally:
        signals.restore()


def _identify_and_verify(args, config, base, device, emulated, record_dir, controllers, signals, done, progress):
    """The identification, then each law's verification (:func:`commission`'s steps 1–3)."""
    from rasidctl.commands.identify import identify
    from rasidctl.commission.candidates import commissioned_document
    from rasidctl.commission.report import Commissioning
    from rasidctl.commission.verify import DriveAccess, stopping_signal, verify_law
    from rasidctl.identify.errors import IdentifyError

    if args.source is None:
        progress("identifying the beam and the drive (two experiments of about 17 s)")
    else:
        progress(f"identifying the beam and the drive from {_comment(args.source)} (no experiment runs)")
    try:
        ident, *_ = identify(args if args.source is None else _recorded(args))
    except IdentifyError as exc:
        reason = getattr(exc, "exit_reason", "")
        name = stopping_signal(reason) or (signals.received[0] if signals.received else None)
        if name is not None:  # a signal: the experiment stopped under control (or before it enabled the drive)
            raise Interrupted(f"{name}: stopped during the identification; nothing written") from None
        raise
    signals.check(["identification"])
    done.append("identification")
    found = ident.as_dict()
    plant = {**found["parameters"], **found["fixed"]}
    drive_effects = ident.drive_effects()
    progress(f"identified: clamped beam frequency {found['clamped_frequency_hz']:.2f} Hz, held-out accelerometer "
             f"fit {found['fit_percent']['accel']:.1f} %")
    document = commissioned_document(base, plant, drive_effects)
    access = DriveAccess(device, None if device is not None else emulated)
    laws = []
    for law in controllers:
        def between() -> None:
            signals.check(done)

        verification = verify_law(document, args.config or "commission", law, args.trajectory, args.cycles, access,
                                  record_dir, args.record_format, progress, between)
        if verification.interrupted:
            signals.received.append(stopping_signal(verification.exit_reason))
        signals.check(done)
        laws.append(verification)
        done.append(law)
        progress(f"{law}: {verification.exit_reason} (exit {verification.exit_code}), tip MSE "
                 f"{verification.tip_mse_mm2} mm², {verification.force_limit_ticks} ticks at the limit")
    measured_on = "emulator ground truth" if device is None else "estimate"
    result = Commissioning(plant, drive_effects, laws, config.actuator.force_limit, measured_on)
    where = f"device {device}" if device is not None else (
        f"the built-in emulator (profile {emulated.profile}, clock {emulated.clock}"
        + (f", true plant {', '.join(f'{n}={v:g}' for n, v in args.true)}" if args.true else "") + ")")
    header = [f"rasidctl commission, {time.strftime('%Y-%m-%d %H:%M:%S UTC', time.gmtime())}, on {where}",
              f"identified: {ident.estimation_source}; held out: {ident.validation_source}",
              "  held-out fit (NRMSE %): " + ", ".join(f"{c} {v:.1f}" for c, v in found["fit_percent"].items()),
              f"verified: each law of {', '.join(controllers)} on a {args.trajectory} move "
              f"({args.cycles or config.trajectory.cycles} cycles, after a 10 mm one), scored on the {measured_on}"]
    named = (base.get("runtime") or {}).get("device")
    if device is None and named:
        header.append(f"note: verified on the emulator only; runtime.device {named} below was not (commission it "
                      "there before running this file on it)")
    written = dict(base)
    if device is not None and (base.get("runtime") or {}).get("device") != device:  # (what it was verified on)
        written["runtime"] = {**(base.get("runtime") or {}), "device": device}
    if args.cycles is not None:
        written["trajectory"] = {**(base.get("trajectory") or {}), "cycles": args.cycles}
    return result, written, [_comment(line) for line in header]


def _recorded(args: argparse.Namespace) -> argparse.Namespace:
    """``args`` for ``identify --from``: the drive's and the emulator's flags, and ``--record-dir``,
    belong to the verifications then (identify refuses them with a recording)."""
    return argparse.Namespace(**{**vars(args), "emulator": False, "device": None, "true": [], "sim_fault": [],
                                 "sim_profile": None, "clock": "realtime", "sim_seed": None, "record_dir": None})


def _comment(text: str) -> str:
    """``text`` as one comment line: no character that could end it (a newline in a path)."""
    return "".join(ch if ch.isprintable() else repr(ch)[1:-1] for ch in text)


def run(args: argparse.Namespace) -> int:
    from rasidctl.files.writing import abandon, create_exclusive, fill_claimed
    from rasidctl.logs import configure

    configure(level=args.log_level)

    def progress(line: str) -> None:
        sys.stderr.write(f"commission: {line}\n")
        sys.stderr.flush()

    out_fd = create_exclusive(args.out, "--out") if args.out is not None else None  # never over a file
    try:
        result, base, header = commission(args, progress)
    except BaseException:
        if out_fd is not None:
            abandon(out_fd, args.out)
        raise
    chosen = result.chosen
    if chosen is None:
        if out_fd is not None:
            abandon(out_fd, args.out)
        code = next((v.exit_code for v in result.laws if v.exit_code != ExitCode.OK), ExitCode.SATURATION)
    else:
        code = ExitCode.OK
        if out_fd is not None:
            try:
                text = result.config_text(base, header)
            except BaseException:
                abandon(out_fd, args.out)
                raise
            fill_claimed(out_fd, args.out, text.encode())
            result.out = args.out
    if args.json:
        print_json(result.as_dict(), sys.stdout)
    else:
        print(result.text())
        if result.out is not None:
            print(f"\n  wrote {result.out} (rasidctl run --config {result.out} runs {chosen})")
    return int(code)
