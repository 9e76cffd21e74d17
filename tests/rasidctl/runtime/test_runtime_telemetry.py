"""The telemetry recorder: exclusive files, failures that never stop the loop, bounded backlog."""

from __future__ import annotations

import os
import stat
import time

import numpy as np
import pytest

from rasidctl.errors import RecordingError
from rasidctl.output.recording import read_csv
from rasidctl.runtime import telemetry
from rasidctl.runtime.telemetry import Recorder
from rasidctl.runtime.truth_join import join_truth
from rasidctl.tick.row import HEADER, TickRow


def row(k):
    return TickRow(k / 1000, k, 1, 1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.5, 1.5, 0.0, 3, 1, k + 6, 0.0, 2.0, 1e-6, 6, 50.0,
            0.5, 1.0, 2.0)


def test_rows_are_written_in_order_and_the_file_is_mode_0640(tmp_path):
    path = tmp_path / "run.csv"
    recorder = Recorder(path)
    for k in range(500):
        recorder.put(row(k))
    recorder.close()
    data = read_csv(path)
    assert list(data["tick"]) == list(range(500))
    report = recorder.report()
    assert report.pop("writer_cpu_s") >= 0.0
    assert report == {"path": str(path), "rows": 500, "lost_rows": 0}
    assert stat.S_IMODE(os.stat(path).st_mode) & 0o137 == 0  # at most rw-r-----


def test_an_existing_file_or_a_symlink_is_refused_and_left_untouched(tmp_path):
    existing = tmp_path / "old.csv"
    existing.write_text("precious\n")
    with pytest.raises(RecordingError, match="exists; recordings are never overwritten"):
        Recorder(existing)
    target = tmp_path / "target"
    target.write_text("do not truncate\n")
    link = tmp_path / "link.csv"
    link.symlink_to(target)
    with pytest.raises(RecordingError, match="symlink"):
        Recorder(link)
    assert existing.read_text() == "precious\n" and target.read_text() == "do not truncate\n"


def test_rows_reach_the_file_within_the_flush_interval_while_the_run_goes_on(tmp_path):
    path = tmp_path / "run.csv"
    recorder = Recorder(path)
    for k in range(50):
        recorder.put(row(k))
    deadline = time.monotonic() + 10 * telemetry.FLUSH_INTERVAL + 5.0  # generous: a loaded machine
    while time.monotonic() < deadline and len(path.read_text().splitlines()) < 51:
        time.sleep(0.01)
    assert len(path.read_text().splitlines()) == 51  # flushed without close (a SIGKILL keeps them)
    recorder.close()


def test_a_write_error_stops_the_writing_not_the_caller_and_counts_what_was_lost(tmp_path):
    reader, writer = os.pipe()
    os.close(reader)  # every write fails with EPIPE
    recorder = Recorder(tmp_path / "broken.csv", fd=writer)
    for k in range(3000):
        recorder.put(row(k))  # never raises
    recorder.close()  # never raises either
    report = recorder.report()
    assert "Broken pipe" in report["error"]
    assert report["lost_rows"] == 3000 - report["rows"] > 0


def test_a_writer_that_falls_behind_drops_and_counts_instead_of_growing_without_bound(tmp_path, monkeypatch):
    monkeypatch.setattr(telemetry, "MAX_BACKLOG", 100)
    reader, writer = os.pipe()  # nobody reads: the writer thread blocks once the pipe is full
    recorder = Recorder(tmp_path / "slow.csv", fd=writer)
    for k in range(20000):
        recorder.put(row(k))
    assert recorder.dropped > 0 and recorder.queued - recorder.taken <= 100
    os.set_blocking(reader, False)

    def drain():
        try:
            while os.read(reader, 1 << 16):
                pass
        except BlockingIOError:
            pass

    closer = __import__("threading").Thread(target=recorder.close)
    closer.start()
    while closer.is_alive():
        drain()
        time.sleep(0.005)
    os.close(reader)
    report = recorder.report()
    assert report["dropped_backlog"] == recorder.dropped
    assert report["rows"] + report["lost_rows"] == 20000


def test_ground_truth_is_joined_by_tick_and_a_tick_without_truth_is_nan(tmp_path):
    path = tmp_path / "run.csv"
    recorder = Recorder(path)
    for k in (10, 11, 12):
        recorder.put(row(k))
    recorder.close()
    truth = {"tick": [10, 11], "x1": [0.1, 0.2], "x2": [0.3, 0.4], "force": [5.0, 6.0]}
    assert join_truth(path, truth) is None
    data = read_csv(path)
    assert list(data["true_x2"][:2]) == [0.3, 0.4] and str(data["true_x2"][2]) == "nan"
    assert len(data) == len(HEADER) + 3


def test_ticks_the_host_never_saw_get_truth_only_rows_so_the_recording_covers_every_scored_tick(tmp_path):
    path = tmp_path / "run.csv"
    recorder = Recorder(path)
    for k in (10, 11, 14):  # 12 and 13 were lost on the way to the host
        recorder.put(row(k))
    recorder.close()
    truth = {"tick": [10, 11, 12, 13, 14], "x1": [0.0] * 5, "x2": [0.1, 0.2, 0.3, 0.4, 0.5], "force": [0.0] * 5}
    assert join_truth(path, truth) is None
    data = read_csv(path)
    assert list(data["tick"]) == [10, 11, 12, 13, 14]
    assert list(data["true_x2"]) == [0.1, 0.2, 0.3, 0.4, 0.5]
    assert list(data["scored"]) == [1, 1, 1, 1, 1] and list(data["t"][2:4]) == [0.012, 0.013]
    assert np.isnan(data["x2"][2]) and np.isnan(data["cmd_force"][3])  # the host wrote nothing for them


def test_filled_ticks_take_the_runs_reference_and_scored_ticks_after_the_last_row_are_added(tmp_path):
    from rasidctl.commands.plot import score

    path = tmp_path / "run.csv"
    recorder = Recorder(path)
    for k in (10, 11, 14):  # 12, 13 lost; 15, 16 (still scored) lost after the last row; 17 not scored
        recorder.put(row(k))
    recorder.close()
    truth = {"tick": list(range(10, 18)), "x1": [0.0] * 8, "x2": [0.001 * k for k in range(8)], "force": [0.0] * 8}

    def reference_of(tick):  # x_d = 0 on every tick of this fake run, scored up to tick 16
        return tick / 1000, 0.0, 0.0, 1, 1 if tick <= 16 else 0

    assert join_truth(path, truth, reference_of) is None
    data = read_csv(path)
    assert list(data["tick"]) == [10, 11, 12, 13, 14, 15, 16]
    assert list(data["x_d"][2:4]) == [0.0, 0.0] and list(data["t"][5:]) == [0.015, 0.016]
    scores, source, ticks = score(data)
    # every scored truth tick counts, as the summary counts them: max |x2 - x_d| is tick 16's 6 mm
    assert ticks == 7 and scores["max_tip_error_mm"] == pytest.approx(6.0) and source == "true tip"


def test_ticks_of_the_run_before_the_first_row_get_truth_only_rows_too(tmp_path):
    # a burst at the start: the loop answered only the newest of the first frames (8 and 9 skipped);
    # ticks before the run's start (7) are not the run's
    path = tmp_path / "run.csv"
    recorder = Recorder(path)
    for k in (10, 11):
        recorder.put(row(k))
    recorder.close()
    truth = {"tick": list(range(7, 12)), "x1": [0.0] * 5, "x2": [0.001 * k for k in range(5)], "force": [0.0] * 5}

    def reference_of(tick):  # the run started at tick 8
        return ((tick - 8) / 1000, 0.0, 0.0, 0, 0) if tick >= 8 else None

    assert join_truth(path, truth, reference_of) is None
    data = read_csv(path)
    assert list(data["tick"]) == [8, 9, 10, 11]
    assert np.isnan(data["cmd_tick"][0]) and np.isnan(data["cmd_tick"][1]) and data["cmd_tick"][2] == 16
