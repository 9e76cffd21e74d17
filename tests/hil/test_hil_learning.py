"""Learning across cycles (control.learning) in the loop, on the lockstep emulator with a tip
15.8 % heavier than the host's model (the host is not told): it learns, stays in its bound,
replays bit for bit, and is refused where it cannot act."""

from __future__ import annotations

import subprocess
import sys

import pytest

from daemon_process import run_daemon

HEAVY_TIP = ("--true", "m2=2.953")


def _config(tmp_path, **learning) -> str:
    lines = ["control:", "  learning:", "    enabled: true"] + [f"    {k}: {v}" for k, v in learning.items()]
    path = tmp_path / "learning.yaml"
    path.write_text("\n".join(lines) + "\n")
    return str(path)


def _mse(summary: dict, cycles) -> float:
    rows = {row["cycle"]: row["tip_mse_mm2"] for row in summary["cycles"]}
    return sum(rows[c] for c in cycles) / len(cycles)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The same twenty cycles with the learning on and off (ideal drive, lqr, the heavy tip)."""
    folder = tmp_path_factory.mktemp("learning")
    common = ("--trajectory", "55mm", "--cycles", "20", "--clock", "lockstep", "--controller", "lqr", *HEAVY_TIP)
    on = run_daemon(*common, "--config", _config(folder), "--record", str(folder / "on.csv"))
    off = run_daemon(*common)
    return on, off, folder


def test_the_learning_takes_the_repeating_error_of_a_wrong_tip_mass_off_the_later_cycles(runs):
    (code_on, on, err_on), (code_off, off, err_off), _ = runs
    assert code_on == 0, err_on[-2000:]
    assert code_off == 0, err_off[-2000:]
    # measured: off 4.9e-5 mm2 in every later cycle, on 1.7e-5 in cycles 11-20 (docs/learning.md)
    later = tuple(range(11, 21))
    assert _mse(on, later) < 0.6 * _mse(off, later)
    # cycle 1 runs before any update (but its last rows of rest, after the update, have the filter's tail)
    assert _mse(on, (1,)) == pytest.approx(_mse(off, (1,)), rel=1e-3)


def test_each_update_is_reported_and_stays_within_the_bound(runs):
    (_, on, _), (_, off, _), _ = runs
    learning = on["learning"]
    assert [u["cycle"] for u in learning["updates"]] == list(range(1, 21))  # the last one after the run
    assert [u.get("after_the_run", False) for u in learning["updates"]] == [False] * 19 + [True]
    assert all(0.0 <= u["correction_peak_N"] <= learning["max_correction_N"] for u in learning["updates"])
    assert all(u["camera_frames"] >= 20 for u in learning["updates"])  # 30 Hz over the cycle's window
    sds = [u["estimate_sd_N"] for u in learning["updates"]]
    assert sds[-1] < 0.5 * sds[0]  # the estimate's uncertainty shrinks as the cycles add up
    assert learning["state"] == "learning" and "learning" not in off  # off: no key, as before


def test_a_run_that_learned_replays_bit_for_bit(runs):
    _, _, folder = runs
    proc = subprocess.run([sys.executable, "-m", "rasidctl", "replay", str(folder / "on.frames"), "--json"],
                          capture_output=True, text=True, timeout=180, stdin=subprocess.DEVNULL)
    assert proc.returncode == 0, proc.stderr[-2000:]
    import json

    result = json.loads(proc.stdout)
    assert result["setpoints_compared"] > 5000 and result["setpoints_differing"] == 0


def test_each_update_is_an_event_in_the_mcap_recording_and_a_log_line(tmp_path):
    import json

    from mcap.reader import make_reader

    record = tmp_path / "learn.mcap"
    code, summary, err = run_daemon("--trajectory", "55mm", "--cycles", "3", "--clock", "lockstep", "--controller",
                                    "lqr", *HEAVY_TIP, "--config", _config(tmp_path), "--record", str(record))
    assert code == 0, err[-2000:]
    with record.open("rb") as handle:
        events = [json.loads(message.data) for _, _, message in
                  make_reader(handle).iter_messages(topics=["/rasidctl/events"])]
    learned = [event for event in events if event.get("kind") == "learning"]
    assert [event["message"].split(":")[0] for event in learned] == ["cycle 1", "cycle 2", "cycle 3"]
    logged = [json.loads(line) for line in err.splitlines() if line.startswith("{") and '"learning"' in line]
    assert [line["cycle"] for line in logged if line.get("event") == "learning"] == [1, 2, 3]
    assert summary["learning"]["updates"][-1]["theta_N"] == logged[-1]["theta_N"]


def test_the_correction_bound_holds_in_the_loop(tmp_path):
    code, summary, err = run_daemon("--trajectory", "55mm", "--cycles", "4", "--clock", "lockstep", "--controller",
                                    "lqr", *HEAVY_TIP, "--config", _config(tmp_path, max_correction_N=0.2, gain=1.0))
    assert code == 0, err[-2000:]
    peaks = [u["correction_peak_N"] for u in summary["learning"]["updates"]]
    assert max(peaks) <= 0.2 + 1e-12 and any(u.get("bounded") for u in summary["learning"]["updates"])


@pytest.mark.parametrize("law", ["pd", "shaper-ei"])
def test_a_law_without_a_force_feed_forward_is_refused_before_anything_moves(tmp_path, law):
    code, summary, err = run_daemon("--trajectory", "55mm", "--cycles", "2", "--clock", "lockstep", "--controller",
                                    law, "--config", _config(tmp_path))
    assert code == 2, err[-2000:]
    assert "learning works with vsc, lqr, ff" in err and "drive connected" not in err


def test_a_sensor_frame_lost_at_an_updates_tick_delays_the_update_by_a_tick_and_loses_none(tmp_path):
    # the frame of the second update's tick never comes (the drive's 2.355 s; found by a review: the
    # update used to wait for exactly that tick, and every later cycle ran without a correction)
    code, summary, err = run_daemon("--trajectory", "55mm", "--cycles", "5", "--clock", "lockstep", "--controller",
                                    "lqr", *HEAVY_TIP, "--config", _config(tmp_path, gain=1.0), "--sim-fault",
                                    "drop:rate=1,type=SENSOR,from=2.355,until=2.356")
    assert code == 0, err[-2000:]
    assert summary["missed_ticks"] >= 1
    updates = summary["learning"]["updates"]
    assert [u["cycle"] for u in updates] == [1, 2, 3, 4, 5] and updates[-1]["after_the_run"]
    assert all("skipped" not in u for u in updates)


def test_duplicated_camera_frames_do_not_count_twice(tmp_path):
    common = ("--trajectory", "55mm", "--cycles", "3", "--clock", "lockstep", "--controller", "lqr", *HEAVY_TIP,
              "--config", _config(tmp_path))
    code, clean, err = run_daemon(*common)
    assert code == 0, err[-2000:]
    code, doubled, err = run_daemon(*common, "--sim-fault", "duplicate:rate=0.3,type=CAMERA")
    assert code == 0, err[-2000:]
    assert doubled["estimator"].get("camera_duplicate", 0) > 10
    assert [u["camera_frames"] for u in doubled["learning"]["updates"]] == \
        [u["camera_frames"] for u in clean["learning"]["updates"]]
