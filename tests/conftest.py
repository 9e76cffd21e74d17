"""Shared fixtures for the whole test suite."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import pytest

from rasidctl.config import Config, load_config

#: Set in each test process's environment: every process the tests start inherits it.
SESSION_MARK = "RASIDCTL_TEST_SESSION"
#: How long processes may take to end after the last test [s] (an emulator finishing its safe
#: stop after its host left: rasid-sim's FINISH_MAX of 10 s at most).
LEFTOVER_GRACE = 15.0


def _own_resource_tracker() -> int | None:
    """The pid of this process's multiprocessing resource tracker (it ends with this process)."""
    try:
        from multiprocessing import resource_tracker
    except ImportError:
        return None
    return getattr(resource_tracker._resource_tracker, "_pid", None)


def _marked_processes(mark: bytes) -> dict:
    """Live processes (not zombies) whose environment carries ``mark``, except this one and its own
    resource tracker: pid -> command line."""
    found = {}
    ours = {os.getpid(), _own_resource_tracker()}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) in ours:
            continue
        try:
            if mark not in (entry / "environ").read_bytes().split(b"\0"):
                continue
            state = (entry / "stat").read_text().rsplit(")", 1)[1].split()[0]
            command = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace").strip()
        except OSError:  # gone meanwhile, or not ours to read
            continue
        if state != "Z":
            found[int(entry.name)] = command
    return found


@pytest.fixture(scope="session", autouse=True)
def no_process_outlives_the_suite():
    """Every process the tests start has ended when they are done (a daemon, an emulator, a
    service's worker, a multiprocessing resource tracker…): the stragglers are listed, killed,
    and the session fails."""
    value = f"{os.getpid()}-{time.time_ns()}"
    os.environ[SESSION_MARK] = value
    yield
    mark = f"{SESSION_MARK}={value}".encode()
    deadline = time.monotonic() + LEFTOVER_GRACE
    left = _marked_processes(mark)
    while left and time.monotonic() < deadline:
        time.sleep(0.1)
        left = _marked_processes(mark)
    for pid in left:
        try:
            os.kill(pid, signal.SIGKILL)
        except OSError:
            pass
    assert not left, "processes outlived the tests: " + "; ".join(f"{pid}: {cmd[:160]}" for pid, cmd in left.items())


@pytest.fixture(scope="session")
def default_config() -> Config:
    """The packaged defaults (paper Table 1, Table 2 and the reproduced design)."""
    return load_config()


#: Tests that run the daemon, the emulator or the CLI as processes, or search
#: (fuzzing, tuning, the report): marked ``slow``, so that ``pytest -m "not slow"``
#: is the fast tier of day-to-day work. CI runs everything.
SLOW_FOLDERS = ("hil", "deploy", "service")
SLOW_MODULES = {
    "test_reproduce.py", "test_fuzz_files.py", "test_tuning.py", "test_studies.py", "test_hostile_files.py",
    "test_runtime_replay.py", "test_emulator_pty.py", "test_emulator_cli.py", "test_emulator_stop.py",
    "test_emulator_lockstep_faults.py", "test_cli_simulate.py", "test_logs.py", "test_runtime_job.py",
}


#: The long tier: the studies end to end (the report, identification experiments, commissionings,
#: tuning searches, fuzzing, learning over many cycles), marked ``long`` (and ``slow``). The README's
#: test command leaves them out (``-m "not long"``, the default run, about 6 min on 2 cores); the
#: long tier is ``-m long``; ``.ci/run`` runs both, so CI runs every test.
LONG_MODULES = {
    "test_reproduce.py", "test_hil_identify.py", "test_hil_commission.py", "test_hil_commission_ends.py",
    "test_service_commission.py", "test_tuning.py", "test_cli_tune.py", "test_fuzz_files.py", "test_hil_learning.py",
}


def pytest_collection_modifyitems(config, items) -> None:
    for item in items:
        path = item.path
        if path.parent.name in SLOW_FOLDERS or path.name in SLOW_MODULES or path.name in LONG_MODULES:
            item.add_marker(pytest.mark.slow)
        if path.name in LONG_MODULES:
            item.add_marker(pytest.mark.long)
