"""``rasidctl identify``: measure the beam's parameters on the drive (or from a recording).

Without ``--from`` it runs two experiments on the drive through its PD
(:mod:`rasidctl.identify.experiment`): a multisine for the fit and a second
one, with other phases, held out to check it. With ``--from RECORDING`` it
fits a recording made earlier (an experiment's or a normal run's) and holds
out ``--validate RECORDING``, or else the last 30 % of the same recording.
It prints the parameters with their standard errors and the held-out fit,
and writes ``--out plant.yaml`` (a ``plant:`` section ``--config`` takes as
it is), ``--json`` and ``--plot F.png``. docs/identification.md.
"""

from __future__ import annotations

import argparse
import dataclasses
import shutil
import sys
import tempfile
import time
from pathlib import Path

from rasidctl.commands.emulator_options import add_emulator_options, check_device_choice, emulator_settings
from rasidctl.commands.options import add_config_option, add_log_level_option, add_record_format_option, load_with_flags, positive_number, whole_number
from rasidctl.config import PDGains
from rasidctl.config.schema import MAX_ACCEL_BIAS
from rasidctl.identify.errors import IdentifyError
from rasidctl.errors import InputError
from rasidctl.output.plain import print_json
from rasidctl.runtime.connection import Device

FLAGS = [("--device", "device", lambda v: {"runtime": {"device": v}})]
#: The share of a single recording held out when no --validate is given.
HELD_OUT_SHARE = 0.3


def add_parser(commands) -> None:
    parser = commands.add_parser(
        "identify",
        help="measure the beam's parameters (m1, m2, I, k, b) on the drive or from a recording",
        description="Run a small multisine through the drive's PD, fit the pendulum model (Eq. 1-5) to the "
        "encoder, accelerometer, camera and force, check it on a second, held-out experiment, and print a "
        "plant: section for --config. docs/identification.md.",
    )
    add_config_option(parser)
    parser.add_argument("--device", metavar="PATH", help="tty of the drive (default: the built-in emulator)")
    parser.add_argument("--from", dest="source", metavar="RECORDING",
                        help="fit this recording (its CSV or frame log) instead of running experiments")
    parser.add_argument("--validate", metavar="RECORDING",
                        help="with --from: the held-out recording (default: the last 30 %% of --from)")
    parser.add_argument("--out", metavar="PLANT.yaml", help="write the plant: section here (a new file)")
    parser.add_argument("--json", action="store_true", help="print the result as one JSON object")
    parser.add_argument("--plot", metavar="F.png", help="draw measured against predicted outputs and the "
                        "frequency response (needs matplotlib)")
    parser.add_argument("--record-dir", metavar="DIR",
                        help="keep the experiments' recordings in DIR (default: a temporary directory)")
    add_record_format_option(parser)
    parser.add_argument("--amplitude", type=positive_number, default=None, metavar="MM",
                        help="largest base excursion of the excitation [mm] (default 1)")
    parser.add_argument("--periods", type=whole_number(1, 20), default=None,
                        help="multisine periods of 2 s in each experiment (default 8)")
    parser.add_argument("--seed", type=whole_number(0, 2**31 - 2), default=None,
                        help="the phases of the fit's experiment (default 1; the held-out one uses seed + 1)")
    add_log_level_option(parser)
    add_emulator_options(parser, "embedded emulator (no --device)")
    parser.set_defaults(run=run)


def _connection(device: str | None, emulator, role: str):
    """The drive of an experiment: the device, or the emulator with its seed: ``--sim-seed``
    (default 1) for the fit's experiment, the next for the held-out one, so the two have their
    own noise, as two experiments on a machine have."""
    if device is not None:
        return Device(device)
    seed = emulator.seed if emulator.seed is not None else 1
    return dataclasses.replace(emulator, seed=seed if role == "estimation" else seed + 1)


def _experiments(args, config, device, emulator, record_dir: Path, keep: bool = True) -> tuple:
    from rasidctl.identify.data import read_experiment
    from rasidctl.identify.excitation import ExcitationSpec, design_excitation
    from rasidctl.identify.experiment import run_experiment

    stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
    out = []
    excitation_info = {}
    defaults = ExcitationSpec()
    amplitude = defaults.amplitude if args.amplitude is None else args.amplitude * 1e-3
    periods = defaults.periods if args.periods is None else args.periods
    first_seed = defaults.seed if args.seed is None else args.seed
    for role, seed in (("estimation", first_seed), ("validation", first_seed + 1)):
        spec = ExcitationSpec(amplitude=amplitude, periods=periods, seed=seed)
        excitation = design_excitation(config, spec)
        if role == "estimation":
            excitation_info = {"lines": int(excitation.frequencies.size),
                               "band_hz": [float(excitation.frequencies[0]), float(excitation.frequencies[-1])],
                               "amplitude_mm": 1e3 * excitation.scale, "limited_by": excitation.limited_by,
                               "duration_s": spec.duration, "seeds": [first_seed, first_seed + 1]}
        recording = record_dir / f"identify-{stamp}-{role}.{args.record_format}"
        run = run_experiment(config, excitation, recording, connection=_connection(device, emulator, role), keep=keep)
        out.append(read_experiment(run.recording))
    return out[0], out[1], excitation_info


def identify(args: argparse.Namespace):
    """Do the work; returns the :class:`rasidctl.identify.report.Identification`."""
    from rasidctl.identify.data import read_experiment
    from rasidctl.identify.fit import (MAX_FIT_TICKS, MIN_HELD_OUT_CAMERA_FRAMES, MIN_HELD_OUT_TICKS,
                                       WARN_FIT_PERCENT, check_experiment, check_held_out, fit, fit_percent)
    from rasidctl.identify.report import Identification, move_force

    check_device_choice(args)
    config = load_with_flags(args, FLAGS)
    device = None if args.emulator else config.runtime.device
    notes = []
    excitation = None
    holdout_start = 0
    if args.source is not None:
        if args.emulator or args.device:
            raise InputError("--from fits a recording: --device and --emulator do not apply")
        if (args.true or args.sim_fault or args.sim_profile is not None or args.clock != "realtime"
                or args.sim_seed is not None):
            raise InputError("--from fits a recording: the emulator's flags do not apply")
        given = [flag for flag, value in (("--amplitude", args.amplitude), ("--periods", args.periods),
                                          ("--seed", args.seed), ("--record-dir", args.record_dir))
                 if value is not None]
        if given:
            raise InputError(f"--from fits a recording: {', '.join(given)} set(s) the experiments it does not run")
        whole = read_experiment(args.source)
        if args.validate is not None:
            estimation, validation = whole, read_experiment(args.validate)
            validation_source = validation.source
        else:
            cut = int(len(whole) * (1.0 - HELD_OUT_SHARE))
            estimation, validation, holdout_start = whole.window(0, cut), whole, cut
            validation_source = f"{whole.source} [ticks {cut}…{len(whole) - 1}, not fitted]"
            notes.append(f"no --validate: the fit used the first {100 * (1 - HELD_OUT_SHARE):.0f} % of the "
                         "recording and is checked on the rest")
        for exp in (estimation, validation):
            notes.extend(exp.notes)
        if len(estimation) > MAX_FIT_TICKS:
            notes.append(f"the fit used the first {MAX_FIT_TICKS} ticks of {len(estimation)} (the longest it fits)")
            estimation = estimation.window(0, MAX_FIT_TICKS)
    else:
        emulator = emulator_settings(args, config, device)
        if args.record_dir is not None:
            record_dir = Path(args.record_dir)
            if not record_dir.is_dir():
                raise InputError(f"--record-dir {args.record_dir}: not a directory")
            estimation, validation, excitation = _experiments(args, config, device, emulator, record_dir)
        else:
            temporary = Path(tempfile.mkdtemp(prefix="rasidctl-identify-"))
            try:
                estimation, validation, excitation = _experiments(args, config, device, emulator, temporary, keep=False)
            finally:
                shutil.rmtree(temporary, ignore_errors=True)
            seeds = excitation["seeds"]
            estimation.source = f"experiment 1 (seed {seeds[0]}; not kept: --record-dir keeps it)"
            validation.source = f"experiment 2 (seed {seeds[1]}; not kept)"
        validation_source = validation.source
    check_experiment(validation.window(holdout_start, len(validation)) if holdout_start else validation,
                     MIN_HELD_OUT_TICKS, MIN_HELD_OUT_CAMERA_FRAMES)
    result = fit(estimation, config.plant)
    percent = fit_percent(validation, result.plant, result.nuisance, start=holdout_start)
    nominal_percent = fit_percent(validation, config.plant, start=holdout_start)
    check_held_out(percent)
    if abs(result.nuisance["accel_bias"]) > MAX_ACCEL_BIAS:
        offset = result.nuisance["accel_bias"]
        raise IdentifyError(f"the accelerometer's offset comes out {offset:+.3g} m/s², beyond the "
                            f"±{MAX_ACCEL_BIAS:g} m/s² an offset may be: check its scale (HELLO_ACK's "
                            "accel_ng_per_lsb) and its mounting before identifying again")
    if percent["accel"] < WARN_FIT_PERCENT:
        notes.append(f"the held-out accelerometer fit is {percent['accel']:.1f} % (below {WARN_FIT_PERCENT:g} %): "
                     "the model misses part of this machine (friction with stiction, a second mode, the "
                     "accelerometer's low-pass), and the parameters may be off by several times their standard "
                     "errors; on the realistic emulated drive they were off by up to 7 % with standard errors "
                     "of 0.3 % (docs/identification.md section 5)")
    return Identification(fit=result, nominal=config.plant, pd=PDGains(kp=config.pd.kp, kd=config.pd.kd),
                          fit_percent=percent, nominal_fit_percent=nominal_percent,
                          estimation_source=estimation.source, validation_source=validation_source,
                          notes=notes, excitation=excitation, move_force=move_force(config, result.plant, result.nuisance)), \
        estimation, validation, holdout_start


def run(args: argparse.Namespace) -> int:
    from rasidctl.logs import configure
    from rasidctl.files.writing import abandon, create_exclusive, fill_claimed

    configure(level=args.log_level)
    if args.validate is not None and args.source is None:
        raise InputError("--validate needs --from")
    if args.plot is not None:
        from rasidctl.output.plots import check_figure_path, pyplot

        check_figure_path(args.plot)
        pyplot()  # matplotlib missing: said before the experiments, not after
    out_fd = create_exclusive(args.out, "--out") if args.out is not None else None
    try:
        ident, estimation, validation, holdout_start = identify(args)
    except BaseException:
        if out_fd is not None:
            abandon(out_fd, args.out)
        raise
    if out_fd is not None:
        fill_claimed(out_fd, args.out, ident.yaml_fragment().encode())
    if args.plot is not None:
        from rasidctl.identify.figure import identification_figure

        identification_figure(ident, estimation, validation, args.plot, holdout_start)
    if args.json:
        print_json(ident.as_dict(), sys.stdout)
    else:
        print(ident.text())
        if args.out is not None:
            print(f"\n  wrote {args.out} (use it with --config)")
    return 0
