"""``rasidctl run`` as a child process, for studies that run the real daemon.

The daemon owns its event loop, signals and garbage-collector policy, so a
study runs it as ``python -m rasidctl run … --json`` and reads the summary
it prints. A lockstep run is deterministic only while the daemon and the
emulator get the CPU; a run that ends with "link lost" (exit 20) on a
starved machine is repeated, up to :data:`ATTEMPTS` times in all.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from rasidctl.errors import ExitCode

#: A run that takes longer than this [s] is stopped and reported as failed.
RUN_TIMEOUT = 300.0
#: Lockstep attempts per run when the link is lost (a stall of this machine, not of the law).
ATTEMPTS = 3


def daemon_run(args: list[str], log_dir: Path | None, name: str, keys: tuple | None = None) -> dict:
    """Run ``rasidctl run …`` (``args`` starts with ``"rasidctl"``); its summary, or why it failed.

    The daemon's log (stderr) is kept in ``log_dir/name.log`` when the run did
    not end with exit code 0. ``keys``: the summary keys to keep (all if None).
    """
    try:
        proc = subprocess.run(
            [sys.executable, "-m", "rasidctl", *args[1:]], capture_output=True, text=True,
            timeout=RUN_TIMEOUT, stdin=subprocess.DEVNULL, env=dict(os.environ),
        )
    except subprocess.TimeoutExpired:
        return {"exit_code": None, "exit_reason": f"no result within {RUN_TIMEOUT:g} s"}
    try:
        summary = json.loads(proc.stdout)
    except ValueError:
        summary = {"exit_reason": (proc.stderr.strip().splitlines() or ["no summary"])[-1][:200]}
    summary["exit_code"] = proc.returncode
    if proc.returncode != 0 and log_dir is not None:
        log_dir.mkdir(parents=True, exist_ok=True)
        (log_dir / f"{name}.log").write_text(proc.stderr, encoding="utf-8")
    return summary if keys is None else {key: summary.get(key) for key in keys}


def lockstep_run(args: list[str], log_dir: Path | None, name: str, keys: tuple | None = None) -> tuple[dict, int]:
    """A lockstep run, repeated after a lost link; ``(summary, attempts)``."""
    for attempt in range(1, ATTEMPTS + 1):
        summary = daemon_run(args, log_dir, f"{name}-attempt{attempt}", keys)
        if summary.get("exit_code") != ExitCode.LINK_LOST:
            break
    return summary, attempt
