"""Hardware-in-the-loop helpers: the daemon and the emulator as real processes."""

from __future__ import annotations

import pytest
from daemon_process import run_daemon


@pytest.fixture
def daemon():
    return run_daemon
