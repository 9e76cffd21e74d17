"""Files under hostile conditions, with real processes: a failing disk, names that
exist, a SIGKILL mid-run (the telemetry-loss bound, docs/reliability.md)."""

from __future__ import annotations

import json
import os
import resource
import signal
import subprocess
import sys
import textwrap

import pytest

from rasidctl.errors import ExitCode
from rasidctl.runtime.recorders import read_recording
from rasidctl.runtime.telemetry import FLUSH_INTERVAL

LOCKSTEP = ("--clock", "lockstep")


@pytest.mark.parametrize("fmt", ["csv", "mcap"])
def test_a_disk_that_fills_up_mid_run_costs_telemetry_not_the_run(daemon, tmp_path, fmt):
    """RLIMIT_FSIZE makes every write past 300 kB fail with EFBIG, as a full disk fails
    with ENOSPC: the run completes, the summary says how much telemetry was lost, and
    the file ends at its last whole write (rows; an MCAP file's chunks)."""
    def limit():
        resource.setrlimit(resource.RLIMIT_FSIZE, (300_000, 300_000))

    record_dir = tmp_path / "runs"
    record_dir.mkdir()
    proc = subprocess.run([sys.executable, "-m", "rasidctl", "run", "--json", "--cycles", "1", *LOCKSTEP,
                           "--record-dir", str(record_dir), "--record-format", fmt],
                          capture_output=True, text=True, timeout=180, preexec_fn=limit, stdin=subprocess.DEVNULL)
    assert proc.returncode == 0, proc.stderr[-2000:]
    summary = json.loads(proc.stdout)
    assert summary["exit_reason"] == "trajectory complete"
    telemetry = summary["telemetry"]
    assert "File too large" in telemetry["error"]
    assert telemetry["lost_rows"] > 0 and telemetry["rows"] + telemetry["lost_rows"] == summary["ticks"]
    data = read_recording(telemetry["path"])  # what was written is whole rows (chunks), parseable
    assert len(data["tick"]) == telemetry["rows"] > 0
    assert os.path.getsize(telemetry["path"]) <= 300_000
    written = json.loads((record_dir / (os.path.splitext(os.path.basename(telemetry["path"]))[0] + ".json")).read_text())
    assert written["telemetry"] == telemetry  # the summary file is written too
    assert "Traceback" not in proc.stderr


def test_an_existing_recording_is_never_overwritten_and_nothing_starts(daemon, tmp_path):
    record = tmp_path / "run.csv"
    record.write_text("yesterday's run\n")
    code, summary, err = daemon("--record", str(record), *LOCKSTEP)
    assert code == ExitCode.USAGE and "never overwritten" in err
    assert record.read_text() == "yesterday's run\n"
    assert "emulator started" not in err


def test_a_symlinked_recording_name_is_refused_and_its_target_untouched(daemon, tmp_path):
    target = tmp_path / "passwd-like"
    target.write_text("keep me\n")
    link = tmp_path / "run.csv"
    link.symlink_to(target)
    code, summary, err = daemon("--record", str(link), *LOCKSTEP)
    assert code == ExitCode.USAGE and "symlink" in err
    assert target.read_text() == "keep me\n"


def test_record_dir_gives_two_runs_in_one_second_two_new_names(tmp_path):
    from rasidctl.files.writing import claim_run_files

    first = claim_run_files(tmp_path, "20261215T000000Z")
    second = claim_run_files(tmp_path, "20261215T000000Z")
    for _, fd in first + second:
        os.close(fd)
    assert [p.name for p, _ in first] == ["run-20261215T000000Z.csv", "run-20261215T000000Z.json",
                                         "run-20261215T000000Z.frames"]
    assert [p.name for p, _ in second] == ["run-20261215T000000Z-1.csv", "run-20261215T000000Z-1.json",
                                          "run-20261215T000000Z-1.frames"]


def test_record_dir_skips_a_name_whose_frame_log_exists_and_leaves_no_partial_claim(tmp_path):
    from rasidctl.files.writing import claim_run_files

    (tmp_path / "run-20261215T000000Z.frames").write_bytes(b"planted")
    claimed = claim_run_files(tmp_path, "20261215T000000Z")
    for _, fd in claimed:
        os.close(fd)
    assert claimed[0][0].name == "run-20261215T000000Z-1.csv"
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "run-20261215T000000Z-1.csv", "run-20261215T000000Z-1.frames", "run-20261215T000000Z-1.json",
        "run-20261215T000000Z.frames"]


_WRITER = textwrap.dedent("""
    import sys, time
    from rasidctl.runtime.recorders import open_recorder
    from rasidctl.tick.row import HEADER, TickRow
    recorder = open_recorder(sys.argv[1], {"format": 1})
    start = time.monotonic()
    for k in range(100000):
        recorder.put(TickRow(k / 1000, k, 1, *(0.0,) * (len(HEADER) - 3)))
        if k % 100 == 0:
            print(k, flush=True)
        time.sleep(max(0.0, start + (k + 1) / 1000 - time.monotonic()))  # 1 kHz, like the loop
""")


def _killed_while_writing(path, after: int = 2000) -> int:
    """Run the 1 kHz writer on ``path`` and SIGKILL it right after it reported queuing
    row ``after`` or later; that row's number."""
    proc = subprocess.Popen([sys.executable, "-c", _WRITER, str(path)], stdout=subprocess.PIPE, text=True)
    try:
        for line in proc.stdout:
            k = int(line)
            if k >= after:
                break
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(30)
    return k


def test_a_sigkill_loses_at_most_the_flush_interval_of_rows(tmp_path):
    """The process is killed right after it reported queuing row k: every row older
    than the flush interval (plus scheduling slack) must be in the file, whole."""
    path = tmp_path / "run.csv"
    k = _killed_while_writing(path)
    rows = path.read_text().splitlines()
    assert rows[-1].count(",") == rows[0].count(",")  # no half row
    last = int(rows[-1].split(",")[1])
    lost_ms = k - last  # rows are 1 ms apart
    assert lost_ms <= 1000 * FLUSH_INTERVAL + 150, lost_ms  # 100 ms bound + slack for a loaded machine


def test_a_sigkill_loses_at_most_the_flush_interval_of_an_mcap_recordings_ticks(tmp_path):
    """The same for MCAP: the file has no summary section, reads to its last whole chunk
    (truncated), and holds every tick older than the flush interval (plus slack)."""
    from rasidctl.runtime.mcap_read import McapFile, read_mcap_table

    path = tmp_path / "run.mcap"
    k = _killed_while_writing(path)
    ticks = read_mcap_table(path)["tick"]
    assert list(ticks) == list(range(len(ticks)))  # every tick up to the last whole chunk, in order
    with McapFile(path) as file:
        for _ in file.records():
            pass
        assert file.truncated and not file.complete
    lost_ms = k - int(ticks[-1])
    assert lost_ms <= 1000 * FLUSH_INTERVAL + 150, lost_ms
