"""The README's main command as users run it: the realtime clock.

Lockstep (tests/hil/test_hil_daemon.py) is deterministic; realtime is what
``rasidctl run --trajectory 55mm`` does by default, with the emulator's
10 kHz loop and 2 ms USB latency on the wall clock.  On a shared CI machine
the host freezes for tens of milliseconds (docs/emulator.md); the drive's
plan (protocol 1.1, 300 ticks) carries the motion through them, so the run
must complete (docs/reliability.md §12: 50 of 50 under two busy loops): the
tip within the same band as in lockstep, a complete summary and a complete
recording.
"""

from __future__ import annotations

import numpy as np

from rasidctl.errors import ExitCode
from rasidctl.output.recording import read_csv


def test_the_realtime_main_command_completes_within_band_through_the_hosts_freezes(daemon, tmp_path):
    record = tmp_path / "run.csv"
    code, summary, err = daemon("--trajectory", "55mm", "--record", str(record), timeout=120)
    assert summary is not None, err[-2000:]
    assert "Traceback" not in err
    assert code == summary["exit_code"]
    rows = read_csv(record)
    # flushed, parseable, every row the host wrote (plus truth-only rows for ticks it never saw)
    host_rows = int(np.count_nonzero(~np.isnan(rows["cmd_tick"])))
    assert host_rows == summary["telemetry_rows"] > 100
    # the ticks without a host row: frames lost on the way, or too old to answer after a host freeze
    assert len(rows["tick"]) - host_rows == summary["sensor_gaps"] + summary["skipped_frames"]
    assert code == ExitCode.OK, (code, summary["exit_reason"], err[-2000:])
    assert summary["exit_reason"] == "trajectory complete"
    assert summary["scored_on"] == "emulator ground truth"
    # lockstep gives 1.6 um max tip error; realtime runs here 1.4-5.0 um (docs/reliability.md §12)
    assert summary["max_tip_error_mm"] < 0.05 and summary["tip_mse_mm2"] < 1e-4
    assert summary["peak_force_N"] <= 100.0
