"""``rasidctl run`` as a real subprocess: the HIL tests' way to run the daemon."""

from __future__ import annotations

import json
import os
import subprocess
import sys


def run_daemon(*args, timeout=180, env=None):
    """``rasidctl run --json …`` as a subprocess; returns (code, summary, stderr)."""
    proc = subprocess.run(
        [sys.executable, "-m", "rasidctl", "run", "--json", *args],
        capture_output=True, text=True, timeout=timeout, stdin=subprocess.DEVNULL,
        env={**os.environ, **(env or {})},
    )
    summary = json.loads(proc.stdout) if proc.stdout.strip().startswith("{") else None
    return proc.returncode, summary, proc.stderr
