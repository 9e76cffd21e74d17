"""``rasidctl identify``'s command line: every bad input is one line and an exit code, before anything moves.

In process (``rasidctl.cli.main``): each of these is refused before an emulator or a drive is touched,
so none starts one (a test that did would hang or fail here, not pass)."""

import pytest

from rasidctl.cli import main


@pytest.fixture
def identify_cli(capsys):
    def run(*args):
        try:
            code = main(["identify", *args])
        except SystemExit as exc:  # argparse's own refusals
            code = exc.code
        out, err = capsys.readouterr()
        return code, out, err
    return run


def _one_line(stderr: str) -> str:
    lines = [line for line in stderr.splitlines() if line.startswith("rasidctl")]
    assert len(lines) == 1 and "Traceback" not in stderr, stderr
    return lines[0]


def test_validate_without_from_is_refused(identify_cli):
    code, _, err = identify_cli("--validate", "x.csv")
    assert code == 2 and "--validate needs --from" in _one_line(err)


def test_from_a_missing_recording_is_refused_naming_it(identify_cli, tmp_path):
    code, _, err = identify_cli("--from", str(tmp_path / "none.csv"))
    assert code == 2 and "none.frames" in _one_line(err)


def test_from_a_file_that_is_not_a_frame_log_is_refused(identify_cli, tmp_path):
    (tmp_path / "bad.frames").write_bytes(b"garbage\n" * 10)
    code, _, err = identify_cli("--from", str(tmp_path / "bad.frames"))
    assert code == 2 and "not a rasidctl frame log" in _one_line(err)


@pytest.mark.parametrize("flags", [["--true", "m2=3"], ["--sim-profile", "realistic"], ["--emulator"],
                                   ["--device", "/dev/null"]])
def test_from_with_drive_or_emulator_flags_is_refused(identify_cli, tmp_path, flags):
    code, _, err = identify_cli("--from", str(tmp_path / "x.csv"), *flags)
    assert code == 2 and "--from" in _one_line(err)


def test_an_existing_out_file_is_never_overwritten_and_nothing_runs(identify_cli, tmp_path):
    out = tmp_path / "plant.yaml"
    out.write_text("mine\n")
    code, _, err = identify_cli("--clock", "lockstep", "--out", str(out))
    assert code == 2 and "plant.yaml" in _one_line(err)
    assert out.read_text() == "mine\n"


def test_a_figure_name_without_a_format_is_refused_before_the_experiments(identify_cli, tmp_path):
    code, _, err = identify_cli("--clock", "lockstep", "--plot", str(tmp_path / "fig.xyz"))
    assert code == 2 and "fig.xyz" in _one_line(err)


@pytest.mark.parametrize("flags, words", [(["--amplitude", "50"], "amplitude"), (["--periods", "0"], "periods"),
                                          (["--amplitude", "nan"], "amplitude"), (["--sim-seed", "-1"], "sim-seed")])
def test_bad_excitation_flags_are_refused(identify_cli, flags, words):
    code, _, err = identify_cli("--clock", "lockstep", *flags)
    assert code == 2 and words in _one_line(err)


def test_a_sim_flag_with_a_device_is_refused(identify_cli):
    code, _, err = identify_cli("--device", "/dev/null", "--sim-seed", "3")
    assert code == 2 and "emulator only" in _one_line(err)
