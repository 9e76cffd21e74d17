"""Which other processes hold a device open (Linux ``/proc``), for "busy" and "stolen".

The daemon holds the drive's tty with an advisory lock *and* ``TIOCEXCL``
(:meth:`rasidctl.runtime.link.SerialLink.open`), so an ordinary process
that opens it afterwards gets EBUSY. Two cases remain: a process that had
it open before us (a terminal program, ModemManager probing a new ttyACM),
and a privileged one (``TIOCEXCL`` does not stop CAP_SYS_ADMIN). Either
reads bytes meant for us: frames go missing and the run ends in a link
loss or a tick gap that says nothing of the cause. This module finds such
processes by the device number of each open file descriptor, so the
daemon can refuse to start (exit 10) or name the thief (exit 30).

The scan is bounded (:data:`MAX_ENTRIES` descriptors in all) and runs only
at open and after a run ended on a link problem, never in the tick. It sees
only what ``/proc`` shows this process: as root every process; under the
service's sandbox (``User=rasidctl``, ``ProtectProc=invisible``) only the
service user's own, so a holder running as another user (ModemManager, a
root terminal) goes unnamed there — the advisory lock and ``TIOCEXCL``
still keep later openers out (docs/reliability.md §13).
"""

from __future__ import annotations

import os

#: File descriptors examined at most in one scan (all processes together).
MAX_ENTRIES = 200_000


def other_holders(fd: int | None = None, path: str | None = None, limit: int = MAX_ENTRIES) -> list[str]:
    """Processes other than this one with the same character device open.

    Parameters
    ----------
    fd, path : optional
        The device, by an open descriptor of ours or by path.
    limit : int
        Descriptors examined at most.

    Returns
    -------
    list of str
        ``"PID 1234 (cat)"`` per process, at most 10; empty if none or if
        ``/proc`` cannot be read.
    """
    try:
        rdev = (os.fstat(fd) if fd is not None else os.stat(path)).st_rdev
    except (OSError, TypeError):
        return []
    if not rdev:
        return []
    me = os.getpid()
    found: list[str] = []
    seen = 0
    try:
        pids = [int(name) for name in os.listdir("/proc") if name.isdigit()]
    except OSError:
        return []
    for pid in pids:
        if pid == me or len(found) >= 10 or seen >= limit:
            continue
        folder = f"/proc/{pid}/fd"
        try:
            entries = os.listdir(folder)
        except OSError:
            continue
        for entry in entries:
            seen += 1
            if seen > limit:
                break
            try:
                info = os.stat(f"{folder}/{entry}")
            except OSError:
                continue
            if info.st_rdev == rdev and (info.st_mode & 0o170000) == 0o020000:  # S_IFCHR
                found.append(f"PID {pid} ({_command(pid)})")
                break
    return found


def _command(pid: int) -> str:
    try:
        with open(f"/proc/{pid}/comm", encoding="utf-8", errors="replace") as handle:
            text = handle.read(64).strip()
    except OSError:
        return "?"
    return "".join(c if c.isprintable() else "?" for c in text) or "?"
