"""``rasidctl design`` from the command line: output shapes and error handling."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from rasidctl.method import paper
from rasidctl.cli import main

JSON_KEYS = {"S", "alpha", "beta", "gamma", "SB", "poles", "tip_zeros", "minimum_phase", "sliding_eigenvalues"}


def run_cli(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_design_json_has_the_documented_keys_as_plain_numbers(capsys):
    code, out, _ = run_cli(capsys, "design", "--json")
    assert code == 0
    result = json.loads(out)
    assert JSON_KEYS <= set(result)
    assert all(isinstance(v, float) for v in result["S"] + result["alpha"] + result["beta"] + result["gamma"])
    assert isinstance(result["SB"], float) and result["minimum_phase"] is True
    assert all(isinstance(z, list) and len(z) == 2 for z in result["tip_zeros"] + result["poles"])
    np.testing.assert_allclose(result["S"], paper.EXPERIMENT_S, rtol=5e-3)


def test_design_flags_change_the_design(capsys):
    _, out_default, _ = run_cli(capsys, "design", "--json")
    _, out_flags, _ = run_cli(capsys, "design", "--json", "--q", "0,1,0", "--r", "1", "--eps", "2", "--method", "zoh")
    default, flagged = json.loads(out_default), json.loads(out_flags)
    assert flagged["Q"][1][1] == 1.0 and flagged["r"] == 1.0 and flagged["method"] == "zoh"
    assert np.allclose(np.array(flagged["beta"]) - np.array(flagged["alpha"]), 4.0)
    assert not np.allclose(default["S"], flagged["S"])


def test_design_by_pole_placement_from_flags(capsys):
    code, out, _ = run_cli(capsys, "design", "--json", "--poles", "0.9,0.7+0.2j,0.7-0.2j")
    assert code == 0
    result = json.loads(out)
    assert result["surface"] == "poles"
    order = lambda z: (round(z.real, 6), z.imag)  # noqa: E731
    eig = sorted((complex(*z) for z in result["sliding_eigenvalues"]), key=order)
    np.testing.assert_allclose(eig, sorted([0.9, 0.7 + 0.2j, 0.7 - 0.2j], key=order), atol=1e-8)


def test_human_report_names_the_model_facts_and_gains(capsys):
    code, out, _ = run_cli(capsys, "design")
    assert code == 0
    for phrase in ("minimum phase", "beam mode", "33.86 Hz", "S      =", "alpha", "beta", "sliding eigenvalues"):
        assert phrase in out


def test_compare_paper_prints_a_markdown_table_of_twelve_rows(capsys):
    code, out, _ = run_cli(capsys, "design", "--compare-paper")
    assert code == 0
    rows = [line for line in out.splitlines() if line.startswith("| S") or line.startswith("| alpha") or line.startswith("| beta")]
    assert len(rows) == 12


BAD_FLAGS = [
    (["design", "--q", "0,abc,1"], "--q"),
    (["design", "--q", "0,-1,0"], "command line (--q): design.q"),
    (["design", "--r", "-1"], "command line (--r): design.r"),
    (["design", "--eps", "0"], "command line (--eps): design.eps"),
    (["design", "--method", "tustin"], "--method"),
    (["design", "--poles", "1.5,0.5,0.5"], "command line (--poles): design.sliding_poles"),
    (["design", "--poles", "x,y,z"], "--poles"),
    (["design", "--config", "/nonexistent/rasid.yaml"], "/nonexistent/rasid.yaml: no such file"),
    (["design", "--bogus"], "unrecognized arguments"),
    (["frobnicate"], "invalid choice"),
    ([], "required"),
]


@pytest.mark.parametrize("argv,phrase", BAD_FLAGS, ids=[" ".join(a) or "no-command" for a, _ in BAD_FLAGS])
def test_bad_flags_give_one_line_and_exit_code_2(capsys, argv, phrase):
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse-level errors
        code = exc.code
    _, err = capsys.readouterr()
    assert code == 2
    assert phrase in err
    assert len(err.strip().splitlines()) == 1


def test_bad_config_file_from_a_real_process_prints_no_traceback(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("plant:\n  m1: -8\n")
    proc = subprocess.run(
        [sys.executable, "-m", "rasidctl", "design", "--config", str(bad)],
        capture_output=True, text=True, timeout=60,
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert proc.stderr.strip() == f"rasidctl design: error: {bad}: plant.m1: expected a number > 0 [kg], got -8"
    assert proc.stdout == ""


def test_surface_that_leaves_the_position_mode_marginal_exits_with_the_design_code(capsys):
    """Q weighting only the base velocity leaves the rigid position mode at z = 1.

    Depending on the scipy release, its Riccati solver refuses the pencil (an
    eigenvalue on the unit circle) or returns a solution whose sliding-mode
    dynamics the design's own check finds marginal: either way, exit 3 and one
    line naming the cause.
    """
    code = main(["design", "--q", "0,0,1"])
    _, err = capsys.readouterr()
    assert code == 3
    assert err.startswith(("rasidctl design: error: the sliding-mode dynamics",
                           "rasidctl design: error: the Riccati equation of the surface design has no solution"))
    assert len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("argv, expected", [
    (["reproduce", "--jobs", "0"], "expected 1 to 1024"),
    (["reproduce", "--jobs", "99999999"], "expected 1 to 1024"),
    (["sweep", "robustness", "--jobs", "x"], "expected a whole number"),
    (["tune", "--controller", "pd", "--jobs", "2000"], "expected 1 to 1024"),
    (["sweep", "robustness", "--step", "inf"], "expected a value > 0"),
])
def test_counts_and_sizes_on_the_command_line_are_bounded_with_one_shared_parser(argv, expected, capsys):
    from rasidctl.cli import main

    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert expected in err and err.count("\n") == 1
