"""Shared fixtures for the whole test suite."""

from __future__ import annotations

import pytest

from rasidctl.config import Config, load_config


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


def pytest_collection_modifyitems(config, items) -> None:
    for item in items:
        path = item.path
        if path.parent.name in SLOW_FOLDERS or path.name in SLOW_MODULES:
            item.add_marker(pytest.mark.slow)
