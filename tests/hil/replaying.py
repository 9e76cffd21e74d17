"""Helpers of the replay tests: ``rasidctl replay`` as a subprocess, and what "exact" means."""

from __future__ import annotations

import json
import subprocess
import sys


def run_replay(*args, timeout=120):
    """``rasidctl replay --json …`` as a subprocess; returns (code, result, stderr)."""
    proc = subprocess.run([sys.executable, "-m", "rasidctl", "replay", "--json", *map(str, args)],
                          capture_output=True, text=True, timeout=timeout, stdin=subprocess.DEVNULL)
    result = json.loads(proc.stdout) if proc.stdout.strip().startswith("{") else None
    return proc.returncode, result, proc.stderr


def assert_replays_exactly(result: dict, summary: dict) -> None:
    """A replay of the recorded law reproduced every setpoint of the run (0 µm)."""
    assert result["open_loop"] is False
    assert result["setpoints_differing"] == 0 and result["max_setpoint_diff_um"] == 0.0
    assert result["extra_writes"] == 0 and result["missing_writes"] == 0
    assert result["ticks"] == summary["ticks"]
    # every write of the run was compared: at least each tick's closed-loop setpoint, and
    # the plan's frames (a 1.1 drive) or the bridge's setpoints (1.0)
    assert result["setpoints_compared"] >= summary["ticks"] - 10
    assert result["plans_differing"] == 0
    # (a write holds one or two PLAN frames; 28 targets each)
    if summary["plan"]["ahead_ticks"]:
        assert summary["plan"]["frames"] / 2 <= result["plans_compared"] <= summary["plan"]["frames"] + 1
    else:
        assert result["plans_compared"] == 0
