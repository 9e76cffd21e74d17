"""The frame log and ``rasidctl replay`` against hostile and damaged files: one line, exit 2,
never a traceback or a hang; a log cut short replays up to the cut."""

from __future__ import annotations

import json
import os
import struct
import subprocess
import sys

import pytest

from rasidctl.runtime.framelog import MAGIC, FrameLogReader, frames_path_for, header
from rasidctl.runtime.telemetry import Recorder
from rasidctl.runtime.records import StopRequested
from rasidctl.tick.row import TickRow


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """One lockstep run's recording and its frame log."""
    folder = tmp_path_factory.mktemp("recorded")
    record = folder / "run.csv"
    proc = subprocess.run([sys.executable, "-m", "rasidctl", "run", "--json", "--trajectory", "55mm", "--clock",
                           "lockstep", "--record", str(record)], capture_output=True, text=True, timeout=180,
                          stdin=subprocess.DEVNULL)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return folder / "run.frames"


def replay(*args):
    proc = subprocess.run([sys.executable, "-m", "rasidctl", "replay", *map(str, args)], capture_output=True,
                          text=True, timeout=120, stdin=subprocess.DEVNULL)
    return proc.returncode, proc.stdout, proc.stderr


def assert_refused(args, *words):
    code, out, err = replay(*args)
    assert code == 2, (code, err[-2000:])
    assert err.count("\n") == 1 and "Traceback" not in err, err
    for word in words:
        assert word in err, err
    return err


def records_of(data: bytes) -> list:
    """(offset, kind, length) of every record."""
    pos = data.index(b"\n", len(MAGIC)) + 1
    out = []
    while pos < len(data):
        kind, length = struct.unpack_from("<cI", data, pos)
        out.append((pos, kind, length))
        pos += 5 + length
    return out


def test_the_frame_log_sits_beside_the_csv_with_the_same_stem():
    assert frames_path_for("/x/run-1.csv").name == "run-1.frames"
    assert frames_path_for("/x/run").name == "run.frames"


def test_a_recorded_log_holds_the_ack_the_start_and_a_read_and_a_write_per_tick(recorded):
    with FrameLogReader(recorded) as log:
        kinds = [kind for kind, _ in log.records()]
        assert log.meta["controller"] == "vsc" and log.meta["trajectory"] == "55mm"
    assert kinds[:3] == ["A", "S", "R"]
    # one write per answered tick (2564 in this run); a read with no SENSOR (a CAMERA frame
    # on its own, under load) has none
    assert 2500 < kinds.count("P") <= kinds.count("R")


def test_a_file_that_is_not_a_frame_log_is_refused_in_one_line(tmp_path):
    (tmp_path / "x.frames").write_bytes(b"t,tick\n1,2\n")
    assert_refused([tmp_path / "x.frames"], "not a rasidctl frame log")
    (tmp_path / "empty.frames").write_bytes(b"")
    assert_refused([tmp_path / "empty.frames"], "not a rasidctl frame log")


def test_a_csv_without_its_frame_log_is_refused_naming_the_missing_file(tmp_path):
    (tmp_path / "run.csv").write_text("t\n")
    assert_refused([tmp_path / "run.csv"], "run.frames")


def test_a_directory_a_fifo_and_a_missing_file_are_refused_without_blocking(tmp_path):
    (tmp_path / "d.frames").mkdir()
    assert_refused([tmp_path / "d.frames"], "not a regular file")
    os.mkfifo(tmp_path / "f.frames")
    assert_refused([tmp_path / "f.frames"], "not a regular file")
    assert_refused([tmp_path / "none.frames"], "cannot open")


@pytest.mark.parametrize("meta_line, words", [
    (b"{not json\n", ("not JSON",)),
    (b'{"format": 7}\n', ("format 1",)),
    (b"[1, 2]\n", ("format 1",)),
    (b"x" * ((1 << 20) + 10), ("longer than",)),
    (b'{"format": 1, "controller": "vsc", "trajectory": "55mm", "cycles": null, "config": {"plant": {"m1": -1}}}\n',
     ("plant.m1", "recorded configuration")),
    (b'{"format": 1, "controller": "vsc", "trajectory": "55mm", "cycles": null, "config": "x"}\n',
     ("no configuration",)),
    (b'{"format": 1, "controller": "lqr", "trajectory": "55mm", "cycles": 2, "config": {"control": {"learning": '
     b'{"enabled": true}}}, "learned": {"estimate_N": 1e300, "sd_N": 1.0, "cycles": 1}}\n',
     ("the learning's start is out of range",)),
])
def test_a_bad_metadata_line_is_refused_naming_what_is_wrong(tmp_path, meta_line, words):
    (tmp_path / "m.frames").write_bytes(MAGIC + meta_line)
    assert_refused([tmp_path / "m.frames"], *words)


def test_an_unknown_record_kind_or_an_oversized_record_is_refused(tmp_path, recorded):
    data = recorded.read_bytes()
    first = records_of(data)[2]  # the first read
    bad_kind = bytearray(data)
    bad_kind[first[0]] = ord("Z")
    (tmp_path / "k.frames").write_bytes(bytes(bad_kind))
    assert_refused([tmp_path / "k.frames"], "unknown kind")
    huge = bytearray(data)
    struct.pack_into("<I", huge, first[0] + 1, 0xFFFFFFF0)
    (tmp_path / "h.frames").write_bytes(bytes(huge))
    assert_refused([tmp_path / "h.frames"], "claims", "at most")


def test_garbage_inside_a_record_is_refused_as_a_frame_that_does_not_decode(tmp_path, recorded):
    data = bytearray(recorded.read_bytes())
    pos, kind, length = records_of(bytes(data))[2]
    for i in range(pos + 5 + 8 + 2 + 4, pos + 5 + length):  # inside the read's first frame, past its header
        data[i] ^= 0x5A
    (tmp_path / "g.frames").write_bytes(bytes(data))
    assert_refused([tmp_path / "g.frames"], "does not decode")


@pytest.mark.parametrize("fraction", [0.25, 0.5, 0.9])
def test_a_log_cut_short_replays_exactly_up_to_the_cut(tmp_path, recorded, fraction):
    """A run killed mid-write leaves a cut record: everything before it replays, exactly."""
    data = recorded.read_bytes()
    starts = [pos for pos, _, _ in records_of(data)]
    cut = next(pos for pos in starts if pos >= len(data) * fraction) + 3  # inside that record's header
    (tmp_path / "cut.frames").write_bytes(data[:cut])
    code, out, err = replay(tmp_path / "cut.frames", "--json")
    assert code == 0, err[-2000:]
    result = json.loads(out)
    assert result["truncated"] is True and result["setpoints_differing"] == 0
    assert result["extra_writes"] == 0 and result["missing_writes"] == 0
    assert 0 < result["ticks"] < 2564 and result["exit_reason"] == "the recording ends"


def test_a_log_with_no_start_is_refused(tmp_path, recorded):
    data = recorded.read_bytes()
    (tmp_path / "s.frames").write_bytes(data[:records_of(data)[1][0]])  # the ACK only
    assert_refused([tmp_path / "s.frames"], "never started")


def test_a_full_disk_costs_the_frame_log_not_the_run_and_is_reported(tmp_path):
    full = os.open("/dev/full", os.O_WRONLY)
    recorder = Recorder(tmp_path / "run.csv", frames=(tmp_path / "run.frames", full, {"format": 1}))
    recorder.put_frames(StopRequested("SIGTERM"))
    recorder.put(TickRow(0.0, 1, *(0.0,) * 22))
    recorder.close()
    report = recorder.report()
    assert report["rows"] == 1 and report["lost_rows"] == 0  # the CSV is whole
    assert "frame log write failed" in report["frame_log"]["error"] and "space" in report["frame_log"]["error"]


def test_the_header_refuses_metadata_beyond_its_bound():
    with pytest.raises(ValueError):
        header({"x": "y" * (1 << 20)})


def test_a_writer_that_falls_behind_ends_the_frame_log_and_says_so_memory_stays_bounded(tmp_path, monkeypatch):
    from rasidctl.runtime import telemetry

    monkeypatch.setattr(telemetry, "MAX_FRAME_BACKLOG", 5)
    recorder = Recorder(tmp_path / "run.csv", frames=(tmp_path / "run.frames", None, {"format": 1}))
    stalled = recorder.frames
    stalled.taken = -5  # as if the writer were five records behind: the next put finds the bound reached
    for _ in range(100):
        recorder.put_frames(StopRequested("SIGTERM"))
    assert stalled.queued == 0 and "fell 5 records behind" in stalled.stopped  # none queued: bounded
    recorder.close()
    assert "fell 5 records behind" in recorder.report()["frame_log"]["error"]


def test_a_log_cut_at_the_boundary_after_a_read_replays_exactly_and_its_writes_are_not_extra(tmp_path, recorded):
    """Cut between a read and its writes the log ends with a whole read (the reader cannot tell
    it from a read the run wrote nothing for): that read is replayed, its writes not counted."""
    data = recorded.read_bytes()
    reads = [(pos, length) for pos, kind, length in records_of(data) if kind == b"R"]
    for pos, length in (reads[len(reads) // 4], reads[len(reads) // 2]):
        (tmp_path / "boundary.frames").write_bytes(data[:pos + 5 + length])
        code, out, err = replay(tmp_path / "boundary.frames", "--json")
        assert code == 0, (out, err[-2000:])
        result = json.loads(out)
        assert result["truncated"] is False and result["extra_writes"] == 0 and result["setpoints_differing"] == 0


def test_a_config_given_to_replay_without_controller_keeps_the_recorded_law(tmp_path):
    """``control.law`` names what a run runs; a replay's law is the recorded one, with or
    without ``--config`` (a regression of the first ``control.law`` replayed ``vsc`` here)."""
    record = tmp_path / "lqr.csv"
    proc = subprocess.run([sys.executable, "-m", "rasidctl", "run", "--json", "--trajectory", "10mm", "--cycles", "1",
                           "--clock", "lockstep", "--controller", "lqr", "--record", str(record)],
                          capture_output=True, text=True, timeout=180, stdin=subprocess.DEVNULL)
    assert proc.returncode == 0, proc.stderr[-2000:]
    (tmp_path / "same.yaml").write_text("runtime: {}\n")
    code, out, err = replay(tmp_path / "lqr.frames", "--config", tmp_path / "same.yaml", "--json")
    assert code == 0, err[-2000:]
    result = json.loads(out)
    assert result["controller"] == "lqr"  # (another configuration replays open loop, as documented)
