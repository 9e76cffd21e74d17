"""The daemon against a drive with model error (``rasidctl run --sim-profile``),
lockstep, over a real pty: it completes or trips with a documented code, one
clear cause, a complete summary -- never a traceback -- and the profile really
reaches the emulator (the ideal run of the same trajectory differs).

(Measured on this branch, docs/emulator.md §2 "Profiles": under ``realistic``
every controller trips exit 26, the estimator's outlier monitor, because the
host's model knows neither the friction nor the second mode nor the
accelerometer's bandwidth.)
"""

from __future__ import annotations

import pytest

from rasidctl.errors import ExitCode

LOCKSTEP = ("--clock", "lockstep")

#: What a run may end with: success, or a trip with its documented code (README "Exit codes").
DOCUMENTED_RUN_ENDINGS = {
    ExitCode.OK, ExitCode.LINK_LOST, ExitCode.DRIVE_FAULT, ExitCode.FOLLOWING_ERROR,
    ExitCode.TRAVEL_LIMIT, ExitCode.SPEED_LIMIT, ExitCode.SATURATION, ExitCode.ESTIMATOR,
    ExitCode.CAMERA_STALE, ExitCode.DRIVE_STATE, ExitCode.SENSOR_GAP,
}


@pytest.mark.parametrize("controller", ["vsc", "lqr"])
def test_a_lockstep_run_on_the_realistic_drive_completes_or_trips_with_a_documented_code(daemon, controller):
    code, summary, err = daemon("--trajectory", "55mm", *LOCKSTEP, "--controller", controller,
                                "--sim-profile", "realistic")
    assert "Traceback" not in err, err[-3000:]
    assert code in DOCUMENTED_RUN_ENDINGS, err[-2000:]
    assert summary is not None and summary["exit_code"] == code
    assert summary["sim_profile"] == "realistic"
    reason = summary["exit_reason"]
    assert isinstance(reason, str) and reason and "\n" not in reason and len(reason) < 200
    if code == ExitCode.OK:
        assert reason == "trajectory complete" and summary["peak_force_N"] <= 100.0
    else:
        assert "internal error" not in reason
    # scored on the emulator's ground truth (the true tip), as every embedded run
    assert summary["scored_on"] == "emulator ground truth"
    # the profile reached the emulator: the ideal drive ends this run differently
    ideal_code, ideal, ideal_err = daemon("--trajectory", "55mm", *LOCKSTEP, "--controller", controller,
                                          "--sim-profile", "ideal")
    assert ideal_code == ExitCode.OK, ideal_err[-2000:]
    assert ideal["sim_profile"] == "ideal"
    assert (code, summary.get("tip_mse_mm2")) != (ideal_code, ideal["tip_mse_mm2"])


def test_the_estimator_that_models_the_accelerometers_pole_tracks_better_on_a_drive_that_has_one(daemon, tmp_path):
    """``--sim-profile accel-filter`` (a 1 kHz one-pole accelerometer): ``drive.accel_lag`` at its
    time constant, 1/(2 pi 1 kHz), against the reading taken as Eq. 5's acceleration (measured:
    3.0e-7 against 5.1e-6 mm², docs/estimator.md)."""
    from math import pi

    config = tmp_path / "lag.yaml"
    config.write_text(f"drive:\n  accel_lag: {1.0 / (2.0 * pi * 1000.0)!r}\n")
    mse = {}
    for label, extra in (("eq. 5", []), ("pole", ["--config", str(config)])):
        code, summary, err = daemon("--trajectory", "55mm", *LOCKSTEP, "--controller", "vsc",
                                    "--sim-profile", "accel-filter", *extra)
        assert code == ExitCode.OK and summary["force_limit_ticks"] == 0, err[-2000:]
        mse[label] = summary["tip_mse_mm2"]
    assert mse["pole"] < 0.2 * mse["eq. 5"], mse


def test_sim_profile_is_refused_with_a_device(daemon):
    code, summary, err = daemon("--device", "/dev/null", "--sim-profile", "realistic")
    assert code == ExitCode.USAGE
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "--sim-profile" in lines[0] and "emulator only" in lines[0]


@pytest.mark.parametrize("profile, expected", [
    ("realistik", "unknown effect 'realistik'"),
    ("friction+ideal", "'ideal' is a profile of its own"),
])
def test_a_bad_sim_profile_is_refused_before_anything_starts(daemon, profile, expected):
    code, summary, err = daemon(*LOCKSTEP, "--sim-profile", profile)
    assert code == ExitCode.USAGE
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rasidctl run: error: --sim-profile: ")
    assert expected in lines[0] and "Traceback" not in err
