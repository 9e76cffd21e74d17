"""Optional real-time hardening of the daemon: SCHED_FIFO, CPU affinity, mlockall.

Each measure is opt-in (``runtime.realtime`` in the configuration) and is
applied once at start-up, after every start-up allocation and before the
drive is enabled (:mod:`rasidctl.runtime.daemon`).  A measure the system
does not permit is *not* fatal: :func:`apply_realtime` returns a report with
one clear sentence per refusal, naming the cause and the unit setting or
privilege that would permit it, and the daemon logs it and runs without.

What each measure covers (Linux semantics):

* ``sched_priority`` — ``sched_setscheduler(SCHED_FIFO | SCHED_RESET_ON_FORK)``
  on the calling (main, control-loop) thread.  Threads started later and
  child processes do not inherit it.  Needs ``CAP_SYS_NICE`` or an
  ``RLIMIT_RTPRIO`` of at least the priority (``LimitRTPRIO=`` in the unit).
* ``cpu_affinity`` — ``sched_setaffinity`` of the main thread (threads
  already running, e.g. the telemetry writer, keep theirs).
* ``lock_memory`` — ``mlockall(MCL_CURRENT | MCL_FUTURE)``: every page now
  and later stays in RAM, so a tick never waits for a page-in.  Needs
  ``CAP_IPC_LOCK`` or an unlimited ``RLIMIT_MEMLOCK`` (``LimitMEMLOCK=
  infinity``): with a finite limit, ``MCL_FUTURE`` would make any later
  allocation beyond it fail in the middle of a run, so that case is refused
  up front.

The report also says what the process runs at in the end (scheduling
policy and priority, CPUs, locked memory), whoever set it — e.g.
``CPUSchedulingPolicy=fifo`` in the unit.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import resource
from dataclasses import dataclass, field

#: ``mlockall`` flags (linux/mman.h).
MCL_CURRENT = 1
MCL_FUTURE = 2
#: Capability numbers (linux/capability.h).
CAP_IPC_LOCK = 14
CAP_SYS_NICE = 23

_POLICY_NAMES = {
    getattr(os, name): name for name in ("SCHED_OTHER", "SCHED_FIFO", "SCHED_RR", "SCHED_BATCH", "SCHED_IDLE")
    if hasattr(os, name)
}


@dataclass
class RealtimeReport:
    """What was asked, applied and refused, and the state that results.

    Attributes
    ----------
    applied : list of str
        One sentence per measure applied.
    refused : list of str
        One sentence per measure refused, with the cause and the remedy.
    state : dict
        ``scheduling`` (e.g. ``"SCHED_FIFO 50"``), ``cpus`` (list) and
        ``locked_kib`` (``VmLck``, or ``None`` if unknown).
    """

    applied: list = field(default_factory=list)
    refused: list = field(default_factory=list)
    state: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        return {"applied": list(self.applied), "refused": list(self.refused), **self.state}


def has_capability(number: int) -> bool:
    """Whether the effective capability set holds capability ``number``."""
    try:
        with open("/proc/self/status", encoding="ascii") as status:
            for line in status:
                if line.startswith("CapEff:"):
                    return bool(int(line.split()[1], 16) >> number & 1)
    except (OSError, ValueError):
        pass
    return os.geteuid() == 0


def scheduling() -> str:
    """The calling thread's policy and priority, e.g. ``"SCHED_FIFO 50"``."""
    policy = os.sched_getscheduler(0) & ~getattr(os, "SCHED_RESET_ON_FORK", 0)
    name = _POLICY_NAMES.get(policy, f"policy {policy}")
    priority = os.sched_getparam(0).sched_priority
    return f"{name} {priority}" if priority else name


def locked_kib() -> int | None:
    """``VmLck`` of this process [KiB], or ``None`` if /proc does not say."""
    try:
        with open("/proc/self/status", encoding="ascii") as status:
            for line in status:
                if line.startswith("VmLck:"):
                    return int(line.split()[1])
    except (OSError, ValueError, IndexError):
        pass
    return None


def _limit_text(value: int) -> str:
    return "unlimited" if value == resource.RLIM_INFINITY else str(value)


def set_fifo(priority: int) -> str:
    """Switch the calling thread to SCHED_FIFO ``priority``; return what was done.

    Raises
    ------
    PermissionError, OSError
        As ``sched_setscheduler`` does.
    """
    top = os.sched_get_priority_max(os.SCHED_FIFO)
    if priority > top:
        raise OSError(f"priority {priority} is above this kernel's SCHED_FIFO maximum {top}")
    flags = os.SCHED_FIFO | getattr(os, "SCHED_RESET_ON_FORK", 0)
    os.sched_setscheduler(0, flags, os.sched_param(priority))
    return f"SCHED_FIFO priority {priority} (not inherited by threads started later or children)"


def _fifo_refusal(priority: int, exc: OSError) -> str:
    if isinstance(exc, PermissionError):
        soft, _ = resource.getrlimit(resource.RLIMIT_RTPRIO)
        return (f"SCHED_FIFO priority {priority} not permitted: needs CAP_SYS_NICE or RLIMIT_RTPRIO >= {priority} "
                f"(now {_limit_text(soft)}; LimitRTPRIO= in the unit; a cgroup without a real-time budget "
                f"also refuses it); running {scheduling()}")
    return f"SCHED_FIFO priority {priority} refused: {exc.strerror or exc}; running {scheduling()}"


def set_affinity(cpus) -> str:
    """Pin the calling thread to ``cpus``; return what was done.

    Raises
    ------
    OSError
        A CPU does not exist or is not allowed to this process (cpuset).
    """
    wanted = set(cpus)
    available = os.sched_getaffinity(0)
    total = os.cpu_count() or 0
    missing = sorted(c for c in wanted if c >= total)
    if missing:
        raise OSError(f"CPU {', '.join(map(str, missing))} does not exist (this machine has CPUs 0-{total - 1})")
    try:
        os.sched_setaffinity(0, wanted)
    except OSError as exc:
        raise OSError(f"{exc.strerror or exc} (allowed to this process: CPUs {sorted(available)}, "
                      f"e.g. by a cpuset or the unit's CPUAffinity=)") from None
    now = sorted(os.sched_getaffinity(0))
    note = "" if wanted <= available else f" (was {sorted(available)})"
    return f"CPU affinity {now} for the control thread{note}"


def lock_memory() -> str:
    """``mlockall(MCL_CURRENT | MCL_FUTURE)``; return what was done.

    Raises
    ------
    PermissionError
        The memory-lock limit is finite and the process lacks CAP_IPC_LOCK.
    OSError
        ``mlockall`` failed (``ENOMEM``, ``EPERM``…).
    """
    soft, _ = resource.getrlimit(resource.RLIMIT_MEMLOCK)
    if soft != resource.RLIM_INFINITY and not has_capability(CAP_IPC_LOCK):
        raise PermissionError(
            f"needs CAP_IPC_LOCK or RLIMIT_MEMLOCK unlimited (now {soft // 1024} KiB; LimitMEMLOCK=infinity in "
            f"the unit): with a finite limit every later allocation beyond it would fail mid-run"
        )
    libc = ctypes.CDLL(ctypes.util.find_library("c") or None, use_errno=True)
    if libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
        err = ctypes.get_errno()
        raise OSError(err, os.strerror(err))
    return f"memory locked (mlockall current and future, {locked_kib()} KiB now)"


def apply_realtime(settings) -> RealtimeReport:
    """Apply the configured measures; never raises for a refused one.

    Parameters
    ----------
    settings : rasidctl.config.RealtimeParams
        ``sched_priority`` (``None``: leave the scheduling as it is),
        ``cpu_affinity`` (``None`` or CPUs) and ``lock_memory``.

    Returns
    -------
    RealtimeReport
    """
    report = RealtimeReport()
    if settings.sched_priority is not None:
        try:
            report.applied.append(set_fifo(settings.sched_priority))
        except OSError as exc:
            report.refused.append(_fifo_refusal(settings.sched_priority, exc))
    if settings.cpu_affinity is not None:
        try:
            report.applied.append(set_affinity(settings.cpu_affinity))
        except OSError as exc:
            report.refused.append(f"CPU affinity {list(settings.cpu_affinity)} refused: {exc.strerror or exc}")
    if settings.lock_memory:
        try:
            report.applied.append(lock_memory())
        except OSError as exc:
            report.refused.append(f"memory locking not permitted: {exc.strerror or exc}")
    report.state = {"scheduling": scheduling(), "cpus": sorted(os.sched_getaffinity(0)), "locked_kib": locked_kib()}
    return report


def realtime_permitted(settings) -> list:
    """Predict, without changing anything, which measures would be refused.

    Used by ``rasidctl check-config``; returns one sentence per problem.
    Running it from a shell says nothing about the unit's limits
    (``LimitRTPRIO=``, ``LimitMEMLOCK=``), which apply only under systemd.
    """
    problems = []
    if settings.sched_priority is not None and not has_capability(CAP_SYS_NICE):
        soft, _ = resource.getrlimit(resource.RLIMIT_RTPRIO)
        if soft != resource.RLIM_INFINITY and soft < settings.sched_priority:
            problems.append(f"runtime.realtime.sched_priority {settings.sched_priority}: RLIMIT_RTPRIO is "
                            f"{soft} here (the unit's LimitRTPRIO= raises it for the service)")
    if settings.cpu_affinity is not None:
        total = os.cpu_count() or 0
        missing = [c for c in settings.cpu_affinity if c >= total]
        if missing:
            problems.append(f"runtime.realtime.cpu_affinity: CPU {', '.join(map(str, missing))} does not exist "
                            f"(this machine has CPUs 0-{total - 1})")
    if settings.lock_memory and not has_capability(CAP_IPC_LOCK):
        soft, _ = resource.getrlimit(resource.RLIMIT_MEMLOCK)
        if soft != resource.RLIM_INFINITY:
            problems.append(f"runtime.realtime.lock_memory: RLIMIT_MEMLOCK is {soft // 1024} KiB here "
                            f"(the unit's LimitMEMLOCK=infinity lifts it for the service)")
    return problems
