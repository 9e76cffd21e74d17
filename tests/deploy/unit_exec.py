"""Start a command inside an approximation of deploy/rasidctl.service's sandbox.

    python unit_exec.py UNIT STATE_DIRECTORY -- COMMAND [ARG ...]

CI has no systemd as PID 1, so the tests cannot start the unit itself.  This
launcher (run as root) applies what the unit asks for with the same kernel
mechanisms systemd uses, then ``execv``s the command:

* ``PrivateNetwork=yes`` — a new network namespace (only a down ``lo``);
* ``ProtectSystem=strict`` — in a private mount namespace every mount is
  read-only except ``/dev``, ``/proc``, ``/sys`` and the StateDirectory;
* ``ProtectProc=invisible`` + ``ProcSubset=pid`` — a new procfs with
  ``hidepid=invisible,subset=pid``;
* ``CPUSchedulingPolicy=`` / ``CPUSchedulingPriority=`` /
  ``CPUSchedulingResetOnFork=`` — ``sched_setscheduler``;
* ``UMask=`` — ``umask``;
* ``NoNewPrivileges=yes`` — ``PR_SET_NO_NEW_PRIVS``;
* ``CapabilityBoundingSet=`` (empty) — every capability dropped from the
  bounding set, so the command runs without any — except CAP_SYS_NICE and
  CAP_IPC_LOCK, which stand in for ``LimitRTPRIO=`` and
  ``LimitMEMLOCK=infinity``: this container may not raise hard rlimits;
* ``MemoryDenyWriteExecute=yes`` — ``PR_SET_MDWE`` (what systemd ≥ 257 uses;
  older versions use a seccomp filter with the same effect on mmap/mprotect).

Not reproduced: ``User=``/``SupplementaryGroups=`` (the test interpreter
lives under /root, which an unprivileged user cannot enter), the seccomp
``SystemCallFilter=``, ``RestrictAddressFamilies=``, ``DevicePolicy=``.

Any step that fails is fatal (exit 125 with the reason on stderr): a test
must not pass on a sandbox that was not applied.
"""

from __future__ import annotations

import ctypes
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from unitfile import load_unit, service  # noqa: E402 (after the path it needs)

CLONE_NEWNS = 0x00020000
CLONE_NEWNET = 0x40000000
MS_RDONLY, MS_NOSUID, MS_NODEV, MS_NOEXEC = 1, 2, 4, 8
MS_REMOUNT, MS_BIND, MS_REC, MS_PRIVATE = 32, 4096, 16384, 1 << 18
PR_CAPBSET_DROP, PR_SET_NO_NEW_PRIVS, PR_SET_MDWE = 24, 38, 65
PR_MDWE_REFUSE_EXEC_GAIN = 1
CAP_IPC_LOCK, CAP_SYS_NICE, CAP_LAST = 14, 23, 63
API_FILESYSTEMS = ("/dev", "/proc", "/sys")

libc = ctypes.CDLL(None, use_errno=True)


def fail(message: str) -> None:
    sys.stderr.write(f"unit_exec: {message}\n")
    os._exit(125)


def check(result: int, what: str) -> None:
    if result != 0:
        fail(f"{what}: {os.strerror(ctypes.get_errno())}")


def _bytes(text):
    return None if text is None else os.fsencode(text)


def mount(source, target, fstype, flags, data=None) -> int:
    return libc.mount(_bytes(source), _bytes(target), _bytes(fstype), ctypes.c_ulong(flags), _bytes(data))


def mount_points() -> list:
    with open("/proc/self/mountinfo", encoding="utf-8") as info:
        points = [line.split()[4].encode().decode("unicode_escape") for line in info]
    return sorted(set(points), key=len)


def protect_system_strict(writable: str) -> None:
    check(mount(writable, writable, None, MS_BIND), f"bind {writable}")
    for point in mount_points():
        if point == writable or any(point == a or point.startswith(a + "/") for a in API_FILESYSTEMS):
            continue
        if mount(None, point, None, MS_REMOUNT | MS_BIND | MS_RDONLY) != 0 and point == "/":
            fail("cannot remount / read-only")
    probe = os.path.join(os.path.dirname(writable), f".unit_exec-probe-{os.getpid()}")
    try:
        os.close(os.open(probe, os.O_CREAT | os.O_WRONLY, 0o600))
    except OSError:
        pass  # read-only, as it should be
    else:
        os.unlink(probe)
        fail(f"{os.path.dirname(writable)} is still writable: ProtectSystem=strict not applied")


def main(argv: list) -> None:
    if "--" not in argv or argv.index("--") != 2:
        fail("usage: unit_exec.py UNIT STATE_DIRECTORY -- COMMAND [ARG ...]")
    unit_path, state = argv[0], os.path.abspath(argv[1])
    command = argv[3:]
    if os.geteuid() != 0:
        fail("must run as root (it builds namespaces and mounts)")
    unit = load_unit(__import__("pathlib").Path(unit_path))
    before = os.readlink("/proc/self/ns/mnt")
    flags = CLONE_NEWNS | (CLONE_NEWNET if service(unit, "PrivateNetwork") == "yes" else 0)
    check(libc.unshare(flags), "unshare")
    if os.readlink("/proc/self/ns/mnt") == before:
        fail("no new mount namespace: refusing to remount anything")
    check(mount(None, "/", None, MS_REC | MS_PRIVATE), "make / private")
    if service(unit, "ProtectSystem") == "strict":
        protect_system_strict(state)
    if service(unit, "ProcSubset") == "pid" or service(unit, "ProtectProc") == "invisible":
        options = ",".join(filter(None, (
            "hidepid=invisible" if service(unit, "ProtectProc") == "invisible" else "",
            "subset=pid" if service(unit, "ProcSubset") == "pid" else "",
        )))
        check(mount("proc", "/proc", "proc", MS_NOSUID | MS_NODEV | MS_NOEXEC, options), f"mount proc {options}")
    policy = service(unit, "CPUSchedulingPolicy")
    if policy == "fifo":
        flag = os.SCHED_RESET_ON_FORK if service(unit, "CPUSchedulingResetOnFork") == "yes" else 0
        os.sched_setscheduler(0, os.SCHED_FIFO | flag, os.sched_param(int(service(unit, "CPUSchedulingPriority"))))
    umask = service(unit, "UMask")
    if umask is not None:
        os.umask(int(umask, 8))
    if service(unit, "NoNewPrivileges") == "yes":
        check(libc.prctl(PR_SET_NO_NEW_PRIVS, 1, 0, 0, 0), "no_new_privs")
    if "CapabilityBoundingSet" in unit["Service"] and not unit["Service"]["CapabilityBoundingSet"]:
        keep = {CAP_SYS_NICE, CAP_IPC_LOCK}  # stand-ins for LimitRTPRIO= and LimitMEMLOCK=
        for cap in range(CAP_LAST + 1):
            if cap not in keep and libc.prctl(PR_CAPBSET_DROP, cap, 0, 0, 0) != 0 and ctypes.get_errno() != 22:
                fail(f"cannot drop capability {cap}: {os.strerror(ctypes.get_errno())}")
    if service(unit, "MemoryDenyWriteExecute") == "yes":
        check(libc.prctl(PR_SET_MDWE, PR_MDWE_REFUSE_EXEC_GAIN, 0, 0, 0), "PR_SET_MDWE")
    env = dict(os.environ, STATE_DIRECTORY=state)
    os.execve(command[0], command, env)


if __name__ == "__main__":
    try:
        main(sys.argv[1:])
    except OSError as exc:
        fail(str(exc))
