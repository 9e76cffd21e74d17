"""``rasidctl check-config [FILE]``: is this configuration ready to run, without moving anything.

Validates the configuration exactly as ``rasidctl run`` loads it (defaults ←
FILE ← flags), designs the controller, plans the trajectory and checks the
whole planned motion with its worst-case stops against the travel, speed,
acceleration and force limits (:mod:`rasidctl.method.motion_check`; the drive's
absolute travel is checked by ``run`` once the drive reports where it is), and checks
the device path: it exists, is a character device of the tty class, and
this user may read and write it.  The device is *not* opened: opening a
USB serial port raises its modem lines, which some drives treat as a reset.

Exit 0 with one ``OK`` line on stdout; exit 2 with one line naming the
first problem.  Real-time settings this process could not apply are printed
as warnings (the unit's limits apply only under systemd) and do not fail
the check.
"""

from __future__ import annotations

import argparse
import grp
import os
import stat
import sys

from rasidctl.errors import ExitCode
from rasidctl.commands.options import load_with_flags
from rasidctl.errors import DesignError, InputError
from rasidctl.method.laws import LAWS

FLAGS = [("--device", "device", lambda v: {"runtime": {"device": v}})]


def add_parser(commands) -> None:
    parser = commands.add_parser(
        "check-config",
        help="validate a configuration and the device path without moving anything",
        description="Validate a configuration as 'rasidctl run' would load it (the built-in defaults "
        "overridden by FILE), design the controller, plan the trajectory and check the device path "
        "(exists, a tty, readable and writable by this user) without opening it. Exit 0 if OK, 2 if not.",
    )
    parser.add_argument("file", nargs="?", metavar="FILE", help="configuration file (default: the built-in defaults)")
    parser.add_argument("--device", metavar="PATH", help="check this device instead of runtime.device")
    parser.add_argument("--trajectory", default="55mm", metavar="NAME", help="trajectory to plan (default 55mm)")
    parser.add_argument("--cycles", type=int, metavar="N", help="number of 0 -> D -> 0 cycles (as run takes it)")
    parser.add_argument("--controller", choices=LAWS, default=None,
                        help="control law to design (default: the configuration's control.law, else vsc)")
    parser.set_defaults(run=run, law_from_config=True)


def _tty_drivers() -> dict | None:
    """Character-device majors → driver names from /proc/devices (None if unreadable)."""
    try:
        with open("/proc/devices", encoding="ascii") as devices:
            lines = devices.read().split("\n\n")[0].splitlines()[1:]
    except OSError:
        return None
    drivers: dict = {}
    for line in lines:
        number, _, name = line.strip().partition(" ")
        if number.isdigit():
            drivers.setdefault(int(number), []).append(name.strip())
    return drivers


def check_device(path: str) -> str:
    """Describe a usable drive device, or raise :class:`InputError` naming the problem.

    Parameters
    ----------
    path : str
        The configured device, e.g. ``/dev/rasid`` (a udev symlink).

    Returns
    -------
    str
        E.g. ``"/dev/rasid -> /dev/ttyACM0: tty (ttyACM), root:dialout 0660, read/write"``.
    """
    if os.path.islink(path) and not os.path.exists(path):
        raise InputError(f"device {path}: a dangling symlink to {os.readlink(path)} (drive unplugged?)")
    try:
        info = os.stat(path)
    except FileNotFoundError:
        raise InputError(f"device {path}: no such device "
                         "(drive unplugged, or the udev rule does not match it?)") from None
    except OSError as exc:
        raise InputError(f"device {path}: cannot stat: {exc.strerror or exc}") from None
    if not stat.S_ISCHR(info.st_mode):
        raise InputError(f"device {path}: not a character device (a tty is expected)")
    major = os.major(info.st_rdev)
    drivers = _tty_drivers()
    driver = None
    if drivers is not None:
        names = drivers.get(major, [])
        ttys = [n for n in names if n.startswith("tty") or n == "pts"]
        driver = ttys[-1] if ttys else None  # major 4 is "tty" and "ttyS": the specific one
        if driver is None:
            raise InputError(f"device {path}: character device {major}:{os.minor(info.st_rdev)} "
                             f"({', '.join(names) or 'unknown driver'}) is not a tty")
    try:
        group = grp.getgrgid(info.st_gid).gr_name
    except KeyError:
        group = str(info.st_gid)
    owner = f"group {group} mode {stat.S_IMODE(info.st_mode):04o}"
    if not os.access(path, os.R_OK | os.W_OK):
        raise InputError(f"device {path}: permission denied for uid {os.getuid()} ({owner}; is the user in "
                         f"group {group}?)")
    real = os.path.realpath(path)
    shown = f"{path} -> {real}" if real != path else path
    kind = f"tty ({driver})" if driver else "character device (tty class not checked: /proc/devices unreadable)"
    return f"{shown}: {kind}, {owner}, read/write"


def run(args: argparse.Namespace) -> int:
    from rasidctl.runtime.realtime import realtime_permitted

    from rasidctl.runtime.job import plan_job

    args.config = args.file
    config = load_with_flags(args, FLAGS)
    try:  # the job as run would plan it, relative to the start (the drive's absolute travel: at run)
        planned = plan_job(config, args.trajectory, args.controller, cycles=args.cycles,
                           embedded=config.runtime.device is None)
    except DesignError as exc:
        raise InputError(f"{args.file or 'defaults'}: design: {exc}") from None
    trajectory, motion = planned.trajectory, planned.report
    device = config.runtime.device
    where = check_device(device) if device is not None else "none configured, the built-in emulator would be used"
    for problem in realtime_permitted(config.runtime.realtime):
        sys.stderr.write(f"rasidctl check-config: warning: {problem}\n")
    plan = f"trajectory {trajectory.name} ({trajectory.duration:.2f} s: {motion.describe()})"
    print(f"OK: {args.file or 'defaults'}: valid; controller {args.controller}, {plan}; device: {where}")
    return ExitCode.OK
