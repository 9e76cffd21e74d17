"""Every run's summary scores each cycle of the move (``cycles``): on the emulator's truth
and, on a drive with none, on the estimate (a separately started ``rasid-sim`` on a pty)."""

from __future__ import annotations

import subprocess
import sys

import pytest

from daemon_process import run_daemon


def _consistent(summary: dict, cycles: int) -> None:
    """Numbered 1 … cycles; the run's maximum is the largest cycle's, its MSE between theirs."""
    rows = summary["cycles"]
    assert [row["cycle"] for row in rows] == list(range(1, cycles + 1))
    assert max(row["max_tip_error_mm"] for row in rows) == summary["max_tip_error_mm"]
    mse = [row["tip_mse_mm2"] for row in rows]
    assert min(mse) <= summary["tip_mse_mm2"] <= max(mse) and min(mse) > 0.0


def test_a_run_on_the_emulator_scores_each_cycle_on_the_ground_truth():
    code, summary, err = run_daemon("--trajectory", "55mm", "--cycles", "3", "--clock", "lockstep")
    assert code == 0, err[-2000:]
    assert summary["scored_on"] == "emulator ground truth"
    _consistent(summary, 3)


def test_a_run_on_a_drive_without_truth_scores_each_cycle_on_the_estimate():
    sim = subprocess.Popen([sys.executable, "-m", "sim_device", "--clock", "lockstep"], stdout=subprocess.PIPE,
                           stderr=subprocess.DEVNULL, text=True, start_new_session=True)
    try:
        pty_path = sim.stdout.readline().strip()
        code, summary, err = run_daemon("--trajectory", "55mm", "--cycles", "2", "--device", pty_path)
    finally:
        sim.terminate()
        sim.wait(timeout=30)
    assert code == 0, err[-2000:]
    assert summary["scored_on"] == "estimate" and summary["scored_ticks"] > 2000  # two cycles of ~1.03 s
    _consistent(summary, 2)


@pytest.mark.parametrize("cycles", [1, 4])
def test_an_unstarted_run_still_has_the_cycles_key(cycles):
    code, summary, _ = run_daemon("--trajectory", "55mm", "--cycles", str(cycles), "--device", "/dev/nonexistent")
    assert code == 10 and summary["cycles"] == []
