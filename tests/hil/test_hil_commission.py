"""``rasidctl commission`` end to end on the lockstep emulator, the true plant not told to the host.

The realistic drive (friction, k_f, a second mode, the accelerometer's bias and low-pass) with a
heavier tip (m2 2.953 kg, +15.8 %): identify, verify each law on it, write the best; the written
file runs the chosen law as verified, bit for bit. And an existing --out, no law accepted (the signals
and lost links: ``test_hil_commission_ends.py``).
"""

from __future__ import annotations

import pytest

from rasidctl.config import load_config

from commission_process import DRIVE, commission as _commission, kept
from daemon_process import run_daemon



@pytest.fixture(scope="module")
def commissioned(tmp_path_factory):
    work = tmp_path_factory.mktemp("commission")
    (work / "kept").mkdir()
    code, result, stderr = _commission("--controllers", "vsc,lqr,pd,shaper-ei", "--out", str(work / "machine.yaml"),
                                       "--record-dir", str(work / "kept"), "--json")
    assert code == 0, stderr[-3000:]
    return work, result, stderr


@pytest.fixture(scope="module")
def identified(commissioned):
    """``--from``/``--validate`` of the commissioning's own identification experiments (kept)."""
    work, _, _ = commissioned
    return kept(work / "kept")


def test_commission_identifies_verifies_each_law_and_chooses_the_accepted_one_of_least_tip_error(commissioned):
    work, result, stderr = commissioned
    laws = {law["controller"]: law for law in result["laws"]}
    assert list(laws) == ["vsc", "lqr", "pd", "shaper-ei"] and result["measured_on"] == "emulator ground truth"
    accepted = {name: law for name, law in laws.items() if law["accepted"]}
    assert result["chosen"] == min(accepted, key=lambda name: accepted[name]["tip_mse_mm2"])
    for law in accepted.values():
        assert law["exit_code"] == 0 and law["force_limit_ticks"] == 0 and law["peak_force_N"] < 100.0
    assert result["drive"]["accel_bias"] == pytest.approx(0.1, rel=0.15)  # the drive's, not the beam's
    assert result["out"] == str(work / "machine.yaml")
    assert "commission: identifying" in stderr and "commission: lqr: full move (55mm)" in stderr


def test_the_written_file_runs_the_chosen_law_without_controller_exactly_as_verified(commissioned):
    work, result, _ = commissioned
    path = work / "machine.yaml"
    text = path.read_text()
    assert text.startswith("# rasidctl commission, ") and f"# chosen: {result['chosen']}" in text
    config = load_config(path)
    assert config.control.law == result["chosen"]
    assert config.plant.m2 == result["plant"]["m2"] and config.drive.accel_bias == result["drive"]["accel_bias"]
    code, summary, stderr = run_daemon("--trajectory", "55mm", *DRIVE[1:], "--config", str(path))
    assert code == 0, stderr[-2000:]
    chosen = next(law for law in result["laws"] if law["controller"] == result["chosen"])
    assert summary["controller"] == result["chosen"] and summary["tip_mse_mm2"] == chosen["tip_mse_mm2"]


def test_commission_never_writes_over_a_file_and_says_so_before_anything_moves(tmp_path):
    out = tmp_path / "taken.yaml"
    out.write_text("mine\n")
    code, result, stderr = _commission("--controllers", "lqr", "--out", str(out))
    assert code == 2 and out.read_text() == "mine\n"
    assert "taken.yaml" in stderr and "commission: identifying" not in stderr


def test_commission_from_its_kept_recordings_identifies_and_verifies_as_the_live_one_bit_for_bit(
        commissioned, identified, tmp_path):
    _, live, _ = commissioned
    code, again, stderr = _commission("--controllers", "lqr", *identified, "--json")
    assert code == 0, stderr[-2000:]
    assert "(no experiment runs)" in stderr and "two experiments" not in stderr
    assert again["plant"] == live["plant"] and again["drive"] == live["drive"]
    (lqr,) = again["laws"]
    assert lqr == next(law for law in live["laws"] if law["controller"] == "lqr")


def test_commission_from_refuses_a_validate_alone_and_a_recording_that_is_not_one_before_anything_moves(tmp_path):
    garbage = tmp_path / "garbage.csv"
    garbage.write_text("not,a,recording\n1,2,3\n")
    for args, named in ((["--validate", str(garbage)], "--validate needs --from"), (["--from", str(garbage)], "garbage.csv")):
        code, result, stderr = _commission("--controllers", "lqr", *args, "--out", str(tmp_path / "x.yaml"))
        assert code == 2 and named in stderr and "Traceback" not in stderr, stderr[-2000:]
        assert "short move" not in stderr and not (tmp_path / "x.yaml").exists()


def test_when_no_law_is_accepted_nothing_is_written_and_the_exit_code_says_why(identified, tmp_path):
    out = tmp_path / "none.yaml"
    code, result, stderr = _commission("--controllers", "vsc", *identified, "--out", str(out), "--json")
    assert result["chosen"] is None and not out.exists()
    (vsc,) = result["laws"]
    assert not vsc["accepted"] and code == (vsc["exit_code"] or 25)  # a trip's code, else 25: at the limit


def test_a_file_commissioned_on_the_emulator_over_a_named_device_says_the_device_was_not_verified(identified, tmp_path):
    base = tmp_path / "production.yaml"
    base.write_text("runtime:\n  device: /dev/rasid\n")
    out = tmp_path / "machine.yaml"
    code, result, stderr = _commission("--config", str(base), "--controllers", "lqr", *identified, "--out", str(out),
                                       "--json")
    assert code == 0 and result["chosen"] == "lqr", stderr[-2000:]
    text = out.read_text()
    assert "# note: verified on the emulator only; runtime.device /dev/rasid below was not" in text
    assert load_config(out).runtime.device == "/dev/rasid"  # (the user's own value, kept)
