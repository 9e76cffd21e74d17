"""``rasidctl run``'s own lines: a refusal or a bug that ended the run is said on stderr,
besides the summary on stdout (in a fresh interpreter, the daemon's run made to fail)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

_FAILING_RUN = """
import sys
import rasidctl.runtime.daemon as daemon
from rasidctl.errors import RasidctlError

async def failing(self):
    raise {error}

daemon.Daemon.run = failing
from rasidctl.cli import main
sys.exit(main(['run', '--trajectory', '55mm', '--clock', 'lockstep', '--json']))
"""


@pytest.mark.parametrize(("error", "line"), [
    ("RasidctlError('the drive said no')", "rasidctl run: error: the drive said no"),
    ("ZeroDivisionError('a bug')", "rasidctl run: internal error (a bug, please report it): ZeroDivisionError: a bug"),
])
def test_a_run_ended_by_an_error_says_it_on_stderr_and_in_the_json_summary(error, line):
    done = subprocess.run([sys.executable, "-c", _FAILING_RUN.format(error=error)], capture_output=True,
                          text=True, timeout=60, stdin=subprocess.DEVNULL)
    assert not any(text.startswith("Traceback") for text in done.stderr.splitlines()), done.stderr  # (only in the log's record)
    assert line in done.stderr.splitlines(), done.stderr
    summary = json.loads(done.stdout)
    assert done.returncode == summary["exit_code"] != 0
    assert summary["exit_reason"].split(": ", 1)[1] in line  # the same cause in both
