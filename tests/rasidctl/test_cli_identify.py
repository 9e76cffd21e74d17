"""``rasidctl identify``'s command line: every bad input is one line and an exit code, before anything moves."""

import subprocess
import sys

import pytest


def _identify(*args, cwd=None):
    proc = subprocess.run([sys.executable, "-m", "rasidctl", "identify", *args], capture_output=True, text=True,
                          timeout=120, stdin=subprocess.DEVNULL, cwd=cwd)
    return proc.returncode, proc.stdout, proc.stderr


def _one_line(stderr: str) -> str:
    lines = [line for line in stderr.splitlines() if line.startswith("rasidctl")]
    assert len(lines) == 1 and "Traceback" not in stderr, stderr
    return lines[0]


def test_validate_without_from_is_refused():
    code, _, err = _identify("--validate", "x.csv")
    assert code == 2 and "--validate needs --from" in _one_line(err)


def test_from_a_missing_recording_is_refused_naming_it(tmp_path):
    code, _, err = _identify("--from", str(tmp_path / "none.csv"))
    assert code == 2 and "none.frames" in _one_line(err)


def test_from_a_file_that_is_not_a_frame_log_is_refused(tmp_path):
    (tmp_path / "bad.frames").write_bytes(b"garbage\n" * 10)
    code, _, err = _identify("--from", str(tmp_path / "bad.frames"))
    assert code == 2 and "not a rasidctl frame log" in _one_line(err)


@pytest.mark.parametrize("flags", [["--true", "m2=3"], ["--sim-profile", "realistic"], ["--emulator"],
                                   ["--device", "/dev/null"]])
def test_from_with_drive_or_emulator_flags_is_refused(tmp_path, flags):
    code, _, err = _identify("--from", str(tmp_path / "x.csv"), *flags)
    assert code == 2 and "--from" in _one_line(err)


def test_an_existing_out_file_is_never_overwritten_and_nothing_runs(tmp_path):
    out = tmp_path / "plant.yaml"
    out.write_text("mine\n")
    code, _, err = _identify("--clock", "lockstep", "--out", str(out))
    assert code == 2 and "plant.yaml" in _one_line(err)
    assert out.read_text() == "mine\n"


def test_a_figure_name_without_a_format_is_refused_before_the_experiments(tmp_path):
    code, _, err = _identify("--clock", "lockstep", "--plot", str(tmp_path / "fig.xyz"))
    assert code == 2 and "fig.xyz" in _one_line(err)


@pytest.mark.parametrize("flags, words", [(["--amplitude", "50"], "amplitude"), (["--periods", "0"], "periods"),
                                          (["--amplitude", "nan"], "amplitude"), (["--sim-seed", "-1"], "sim-seed")])
def test_bad_excitation_flags_are_refused(flags, words):
    code, _, err = _identify("--clock", "lockstep", *flags)
    assert code == 2 and words in _one_line(err)


def test_a_sim_flag_with_a_device_is_refused():
    code, _, err = _identify("--device", "/dev/null", "--sim-seed", "3")
    assert code == 2 and "emulator only" in _one_line(err)
