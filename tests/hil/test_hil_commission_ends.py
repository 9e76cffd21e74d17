"""The hostile ends of ``rasidctl commission`` on the lockstep emulator: a signal during the
identification or a verification, a lost link at either stage; nothing is written, the drive is
stopped under control (or by its own watchdog), and the message says what was finished.
(The commissioning itself: ``test_hil_commission.py``.)"""

from __future__ import annotations

import signal

import pytest

from commission_process import commission, identify_into, run_ends, signalled_at


@pytest.fixture(scope="module")
def identified(tmp_path_factory):
    """An identification of the drive, kept: the verifications' tests commission from it (their
    subject is the verification; the identification's own ends are tested live below)."""
    return identify_into(tmp_path_factory.mktemp("identified"))


def test_a_signal_during_a_verification_stops_it_under_control_and_writes_nothing(identified, tmp_path):
    out = tmp_path / "interrupted.yaml"
    code, stderr = signalled_at(  # lqr's full move is under way (enabled, in its loop)
        ["--controllers", "lqr,pd", "--cycles", "20", *identified, "--out", str(out)],
        lambda line: '"event": "enabled"' in line and '"controller": "lqr"' in line and '"trajectory": "55mm"' in line,
        signal.SIGINT)
    assert code == 130, stderr[-2000:]
    assert not out.exists() and "Traceback" not in stderr
    assert "SIGINT: stopped after identification; nothing written" in stderr
    ends = run_ends(stderr)
    # the run it interrupted made its controlled stop (or, signalled before its loop ran, ended unstarted)
    assert ends[-1]["cause"].startswith("stopped by SIGINT") or "SIGINT before" in ends[-1]["cause"], ends[-1]
    assert ends[-1]["exit_code"] == 0


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_during_the_identification_stops_its_experiment_under_control_and_writes_nothing(tmp_path, sig):
    out = tmp_path / "identifying.yaml"
    code, stderr = signalled_at(["--controllers", "lqr", "--out", str(out)],  # the first experiment moves
                                lambda line: '"event": "enabled"' in line and '"controller": "pd-paper"' in line, sig)
    assert code == 130, stderr[-2000:]
    assert f"{sig.name}: stopped during the identification; nothing written" in stderr
    assert not out.exists() and "Traceback" not in stderr
    ends = run_ends(stderr)
    assert len(ends) == 1 and ends[0]["cause"] == f"stopped by {sig.name}" and ends[0]["exit_code"] == 0


def test_a_signal_as_the_identification_starts_before_its_drive_is_enabled_is_a_stop_not_a_failed_fit(tmp_path):
    # (a review found it: the experiment's run ended "signal: SIGINT before the drive was enabled", which
    # commission took for an identification that failed, exit 4)
    out = tmp_path / "early.yaml"
    code, stderr = signalled_at(["--controllers", "lqr", "--out", str(out)],  # before (or as) it enables the drive
                                lambda line: line.startswith("commission: identifying"), signal.SIGINT)
    assert code == 130, stderr[-2000:]
    assert "SIGINT: stopped during the identification; nothing written" in stderr
    assert not out.exists() and "Traceback" not in stderr


def test_a_lost_link_during_a_verification_is_that_laws_verdict_and_nothing_is_written(identified, tmp_path):
    # each run starts its own emulator, which closes the pty 3 s in: the short move (1.4 s) ends before,
    # the full move (4 cycles) gets there
    out = tmp_path / "lost.yaml"
    code, result, stderr = commission("--controllers", "lqr", "--cycles", "4", "--sim-fault", "disconnect:at=3",
                                      *identified, "--out", str(out), "--json")
    assert code == 20, stderr[-2000:]  # no law accepted: the first one's trip code, link lost
    assert result["chosen"] is None and not out.exists() and "Traceback" not in stderr
    assert [(law["controller"], law["stage"], law["exit_code"]) for law in result["laws"]] == [("lqr", "full", 20)]
    assert result["laws"][0]["exit_reason"].startswith("link lost")
    assert "commission: lqr: link lost" in stderr


def test_a_lost_link_during_the_identification_ends_it_saying_so_and_nothing_is_written(tmp_path):
    out = tmp_path / "lost.yaml"
    code, result, stderr = commission("--controllers", "lqr", "--sim-fault", "disconnect:at=5", "--out", str(out))
    assert code == 20 and not out.exists() and "Traceback" not in stderr
    last = stderr.strip().splitlines()[-1]
    assert last.startswith("rasidctl commission: error: the experiment did not complete: link lost"), last
    assert "its recording was not kept (--record-dir keeps it)" in last  # (not a path that is gone)
