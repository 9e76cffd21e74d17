"""``rasidctl replay`` on real daemon recordings: the loop is a pure function of its inputs.

Each test records a real run (the daemon and the emulator as processes), then
replays its frame log offline through a new control loop and compares every
setpoint with the one the run sent.
"""

from __future__ import annotations

import subprocess
import sys

import pytest

from replaying import assert_replays_exactly as assert_exact
from replaying import run_replay


def replay(*args, timeout=120):
    proc = subprocess.run([sys.executable, "-m", "rasidctl", "replay", *map(str, args)],
                          capture_output=True, text=True, timeout=timeout, stdin=subprocess.DEVNULL)
    return proc.returncode, proc.stdout, proc.stderr


def replay_json(*args):
    code, result, err = run_replay(*args)
    assert result is not None, err[-2000:]
    return code, result


@pytest.mark.parametrize("extra", [(), ("--controller", "pd"), ("--sim-profile", "realistic", "--controller", "lqr")],
                         ids=["vsc", "pd", "lqr-realistic"])
def test_a_lockstep_run_replays_to_the_same_setpoints_bit_for_bit(daemon, tmp_path, extra):
    record = tmp_path / "run.csv"
    code, summary, err = daemon("--trajectory", "55mm", "--clock", "lockstep", "--record", record, *extra)
    assert code == 0, err[-2000:]
    assert (tmp_path / "run.frames").exists()
    assert summary["telemetry"]["frame_log"]["lost_records"] == 0
    code, result = replay_json(record)  # the CSV: its frame log is found beside it
    assert code == 0
    assert_exact(result, summary)
    assert result["exit_reason"] == "trajectory complete"


def test_a_run_with_bytes_corrupted_on_the_wire_replays_exactly(daemon, tmp_path):
    record = tmp_path / "run.csv"
    code, summary, err = daemon("--trajectory", "55mm", "--clock", "lockstep", "--record", record,
                                "--sim-fault", "corrupt:rate=0.0005")
    assert code == 0, err[-2000:]
    assert summary["link"]["crc_errors"] + summary["link"]["header_errors"] > 5  # the wire was corrupted
    code, result = replay_json(tmp_path / "run.frames")
    assert code == 0
    assert_exact(result, summary)


def test_a_realtime_run_with_bursts_replays_exactly(daemon, tmp_path):
    """On the realtime clock reads hold several frames at times (host stalls): which are
    answered depends on the read, and the frame log keeps the reads as they came."""
    record = tmp_path / "run.csv"
    code, summary, err = daemon("--trajectory", "55mm", "--record", record)
    if code != 0:  # a host freeze on this shared machine can trip the run: it still replays
        assert summary is not None and summary["exit_code"] == code, err[-2000:]
    code_r, result = replay_json(record)
    assert code_r == 0
    assert result["setpoints_differing"] == 0 and result["missing_writes"] == 0 and result["extra_writes"] == 0


def test_record_dir_writes_the_frame_log_beside_csv_and_summary(daemon, tmp_path):
    code, summary, err = daemon("--trajectory", "55mm", "--clock", "lockstep", "--record-dir", tmp_path)
    assert code == 0, err[-2000:]
    names = sorted(p.suffix for p in tmp_path.iterdir())
    assert names == [".csv", ".frames", ".json"]
    code, result = replay_json(next(tmp_path.glob("*.frames")))
    assert code == 0 and result["setpoints_differing"] == 0


def test_another_law_replays_open_loop_says_so_and_differs(daemon, tmp_path):
    record = tmp_path / "run.csv"
    code, summary, err = daemon("--trajectory", "55mm", "--clock", "lockstep", "--record", record)
    assert code == 0, err[-2000:]
    code, result = replay_json(record, "--controller", "lqr")
    assert code == 0 and result["open_loop"] is True
    assert result["setpoints_differing"] > 1000 and result["max_setpoint_diff_um"] > 1.0
    code, text, _ = replay(record, "--r", "0.02")
    assert code == 0 and "OPEN LOOP" in text


def test_a_tampered_setpoint_is_found_and_the_replay_fails(daemon, tmp_path):
    """The comparison can fail: one recorded setpoint changed by one count is reported, exit 1."""
    import struct

    from rasidctl.runtime.framelog import MAGIC
    from firmware_protocol import Setpoint, decode_frame, encode_frame

    record = tmp_path / "run.csv"
    code, summary, err = daemon("--trajectory", "55mm", "--clock", "lockstep", "--record", record)
    assert code == 0, err[-2000:]
    data = bytearray((tmp_path / "run.frames").read_bytes())
    pos = len(MAGIC)
    pos = data.index(b"\n", pos) + 1
    seen = 0
    while True:  # the 1000th setpoint record: change its first frame's position by one count
        kind, length = struct.unpack_from("<cI", data, pos)
        if kind == b"P":
            seen += 1
            if seen == 1000:
                start = pos + 5 + 1
                (flen,) = struct.unpack_from("<H", data, start)
                frame = decode_frame(bytes(data[start + 2:start + 2 + flen]))
                m = frame.message
                changed = encode_frame(Setpoint(m.for_tick, m.position_counts + 1, m.force_ff_mn, m.apply_tick),
                                       frame.seq)
                assert len(changed) == flen
                data[start + 2:start + 2 + flen] = changed
                break
        pos += 5 + length
    (tmp_path / "tampered.frames").write_bytes(bytes(data))
    code, result = replay_json(tmp_path / "tampered.frames")
    assert code == 1
    assert result["setpoints_differing"] == 1 and result["max_setpoint_diff_um"] == 1.0
    assert "where the run sent" in result["first_difference"]
