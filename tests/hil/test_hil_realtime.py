"""The README's main command as users run it: the realtime clock.

Lockstep (tests/hil/test_hil_daemon.py) is deterministic; realtime is what
``rasidctl run --trajectory 55mm`` does by default, with the emulator's
10 kHz loop and 2 ms USB latency on the wall clock.  On a shared CI machine
the host can freeze for tens of milliseconds (docs/emulator.md), longer
than any setpoint bridge can cover, so a run may legitimately end in a
safety trip.  What must hold either way: the run ends on its own (no hang),
with one of the documented endings, a complete summary and a complete
recording — and when it completes, the tip followed within the same band
as in lockstep.
"""

from __future__ import annotations

import numpy as np

from rasidctl.errors import ExitCode
from rasidctl.output.recording import read_csv

#: Endings a host freeze can cause: the tip or base ran away from the
#: reference (22), the drive's watchdog fired (21), or the link went silent (20).
FREEZE_ENDINGS = {ExitCode.FOLLOWING_ERROR, ExitCode.DRIVE_FAULT, ExitCode.LINK_LOST}


def test_the_realtime_main_command_follows_within_band_or_stops_safely(daemon, tmp_path):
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
    assert len(rows["tick"]) - host_rows == summary["sensor_gaps"] + summary["skipped_frames"] or code != ExitCode.OK
    if code == ExitCode.OK:
        assert summary["exit_reason"] == "trajectory complete"
        assert summary["scored_on"] == "emulator ground truth"
        # lockstep gives 0.0017 mm^2 / 0.093 mm; realtime runs here 0.0017-0.0027 / 0.09-0.30
        assert summary["max_tip_error_mm"] < 0.5 and summary["tip_mse_mm2"] < 0.01
        assert summary["peak_force_N"] <= 100.0
    else:
        assert code in FREEZE_ENDINGS, (code, summary["exit_reason"], err[-2000:])
        assert summary["exit_reason"].split(":")[0] in {"following error", "drive fault", "link lost"}
