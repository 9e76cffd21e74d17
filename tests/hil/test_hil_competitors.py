"""The competitors of issue 14 in the daemon against the emulator (lockstep): the laws that
act through the drive's PD alone (``pd``, ``ff``, the shapers)."""

from __future__ import annotations

import numpy as np
import pytest

from rasidctl.errors import ExitCode
from rasidctl.config import load_config
from rasidctl.output.recording import read_csv
from rasidctl.sim import simulate_config
from rasidctl.method.trajectory import resolve

LOCKSTEP = ("--clock", "lockstep")
COMPETITORS = ("pd", "ff", "shaper-zv", "shaper-zvd", "shaper-ei", "shaper-mzv")


@pytest.mark.parametrize("law", COMPETITORS)
def test_a_pd_law_in_the_loop_scores_what_the_offline_drive_model_predicts(daemon, law):
    """These laws send no feedback, so the daemon must play exactly the planned setpoints
    at exactly their ticks: its tip MSE on the emulator's truth equals the level-3
    simulation's on the drive-like PD model (measured: to 1e-7 relative). One tick of
    timing error would change it several-fold (``pd-paper``: 0.084 mm² against 0.0017)."""
    code, summary, err = daemon("--trajectory", "55mm", *LOCKSTEP, "--controller", law)
    assert code == 0, err[-2000:]
    assert summary["exit_reason"] == "trajectory complete" and summary["missed_ticks"] == 0
    config = load_config(law=law)  # the law's tuned: section, as the daemon loads it
    machine = load_config().plant  # the emulator's (its Table 1), not the law's tuned model (ff's)
    offline = simulate_config(config, 3, resolve("55mm", config), machine, "rasid", controller=law).metrics
    assert summary["scored_ticks"] == offline["ticks"]
    assert summary["tip_mse_mm2"] == pytest.approx(offline["tip_mse_mm2"], rel=1e-3)
    assert summary["max_tip_error_mm"] == pytest.approx(offline["max_tip_error_mm"], rel=1e-3)
    assert summary["peak_force_N"] < 100.0


@pytest.mark.parametrize("law", ["shaper-zvd", "ff"])
def test_a_trip_at_full_acceleration_stops_a_pd_law_without_a_setpoint_jump(daemon, tmp_path, law):
    """The camera goes silent 0.49 s into the session: the stale-camera trip (policy trip)
    falls in the first move's 5 m/s² phase, where the shaped command is 0.27 mm from the tip
    reference the stop starts from. The stop continues the law's reference (blending that
    offset out), so the setpoint's second difference stays that of a motion (measured ≤ 8 µm:
    the model base's acceleration follows the stop's 300 m/s³ jerk; a jump of that offset, or
    of one tick at 0.2 m/s, would be ≥ 200 µm), the stop is not abandoned and the force stays
    off the limit."""
    config = tmp_path / "stale.yaml"
    config.write_text("runtime:\n  camera_stale: 0.1\n  camera_stale_policy: trip\n")
    record = tmp_path / "run.csv"
    code, summary, err = daemon("--trajectory", "55mm", *LOCKSTEP, "--controller", law, "--config", str(config),
                                "--sim-fault", "drop:type=CAMERA,rate=1,from=0.49", "--record", str(record))
    assert code == ExitCode.CAMERA_STALE, err[-2000:]
    assert summary["stop"]["abandoned"] is None
    assert summary["stop"]["from_acceleration_m_s2"] == pytest.approx(5.0, abs=0.01)
    assert summary["peak_force_N"] < 70.0
    data = read_csv(record)
    stopping = data["phase"] == 3
    assert stopping.sum() > 100
    setpoint = data["cmd_setpoint"]
    assert np.max(np.abs(np.diff(setpoint, 2))) < 2e-5
    assert abs(data["true_x1"][-1] - data["true_x1"][-11]) < 5e-6  # at rest at the end


def test_a_shaped_move_without_rests_plays_its_extended_reference(daemon, tmp_path):
    """With no dwell the shaped command must start before the move and end after it: the
    daemon plays (and scores) the whole extended reference, settle and hold around it, and
    the pre-ENABLE check plans from the shaped command."""
    config = tmp_path / "nodwell.yaml"
    config.write_text("trajectory:\n  dwell: 0.0\n")
    code, summary, err = daemon("--trajectory", "55mm", *LOCKSTEP, "--controller", "shaper-zvd",
                                "--config", str(config))
    assert code == 0, err[-2000:]
    cfg = load_config(config, law="shaper-zvd")
    trajectory = resolve("55mm", cfg)
    offline = simulate_config(cfg, 3, trajectory, None, "rasid", controller="shaper-zvd").metrics
    extra = offline["ticks"] - int(round(trajectory.duration * 1000)) - 1
    import math

    from rasidctl.method.laws import build_law

    shaper = build_law(cfg, "shaper-zvd", trajectory).shaper  # its tuned frequency, not the beam mode's
    added = math.ceil(shaper.delay * 1000 - 1e-9) + math.ceil((shaper.duration - shaper.delay) * 1000 - 1e-9)
    assert added >= 15 and added - 1 <= extra <= added  # ceil(τ) + ceil(t_n − τ) ticks, to the sampling of the ends
    assert summary["scored_ticks"] == offline["ticks"]
    assert summary["tip_mse_mm2"] == pytest.approx(offline["tip_mse_mm2"], rel=1e-3)
