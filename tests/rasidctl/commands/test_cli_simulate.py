"""``rasidctl simulate``, ``sweep`` and ``plot`` from the command line."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from PIL import Image

from rasidctl.cli import main
from rasidctl.output.recording import COLUMNS, read_csv

SIM_KEYS = {"max_tip_error_mm", "rms_tip_error_mm", "tip_mse_mm2", "peak_force_N", "saturated_ticks", "overshoot_pct", "switches"}


def assert_png(path):
    with Image.open(path) as image:
        image.verify()
        assert image.format == "PNG"


def test_simulate_json_has_the_documented_metrics(capsys):
    assert main(["simulate", "--level", "1", "--trajectory", "55mm", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert SIM_KEYS <= set(result)
    assert isinstance(result["saturated_ticks"], int) and isinstance(result["max_tip_error_mm"], float)


def test_simulate_writes_a_complete_csv_and_figures(tmp_path, capsys):
    csv_path, png, traj_png = tmp_path / "run.csv", tmp_path / "run.png", tmp_path / "traj.png"
    code = main(["simulate", "--level", "2", "--cycles", "1", "--csv", str(csv_path), "--plot", str(png),
                 "--plot-trajectory", str(traj_png)])
    assert code == 0
    data = read_csv(csv_path)
    assert tuple(data) == COLUMNS
    assert len(data["t"]) == 1132  # 0.2 s + 2 moves + 2 dwells at 1 kHz, plus t = 0
    assert_png(png)
    assert_png(traj_png)
    capsys.readouterr()
    out = tmp_path / "replot.png"
    assert main(["plot", str(csv_path), "-o", str(out)]) == 0
    assert_png(out)


def test_simulate_design_flags_reach_the_controller(capsys):
    main(["simulate", "--json", "--q", "0,1,0", "--r", "1"])
    loose = json.loads(capsys.readouterr().out)["max_tip_error_mm"]
    main(["simulate", "--json", "--q", "0,1,0", "--r", "1e-4"])
    tight = json.loads(capsys.readouterr().out)["max_tip_error_mm"]
    assert tight < 0.5 * loose


def test_sweep_robustness_json_maps_each_parameter_to_a_range(capsys, tmp_path):
    png = tmp_path / "robust.png"
    code = main(["sweep", "robustness", "--step", "45", "--executor", "serial", "--json", "--plot", str(png)])
    assert code == 0
    ranges = json.loads(capsys.readouterr().out)
    assert set(ranges) == {"m1", "m2", "k", "b", "r", "L", "I"}
    assert all(len(v) == 2 and v[0] <= 100 <= v[1] for v in ranges.values())
    assert_png(png)


@pytest.mark.parametrize(
    "argv,phrase",
    [
        (["simulate", "--level", "5"], "--level"),
        (["simulate", "--trajectory", "nowhere"], "unknown trajectory 'nowhere'"),
        (["simulate", "--true", "mass=3"], "command line (--true): plant.mass: unknown key"),
        (["simulate", "--true", "m2"], "expected NAME=VALUE"),
        (["simulate", "--true", "m2=-1"], "plant.m2: expected a number > 0"),
        (["simulate", "--cycles", "0"], "--cycles must be >= 1"),
        (["simulate", "--plot", "/nonexistent-dir/x.png"], "cannot write /nonexistent-dir/x.png"),
        (["sweep", "robustness", "--step", "0"], "expected a value > 0"),
        (["sweep", "robustness", "--executor", "nope"], "unknown executor 'nope'"),
        (["plot", "/nonexistent.csv", "-o", "/tmp/x.png"], "cannot read /nonexistent.csv"),
    ],
)
def test_bad_simulation_input_gives_one_line_and_exit_code_2(capsys, argv, phrase):
    try:
        code = main(argv)
    except SystemExit as exc:
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2
    assert phrase in err
    assert len(err.strip().splitlines()) == 1


def test_plot_refuses_a_file_that_is_not_a_recording(tmp_path, capsys):
    bogus = tmp_path / "x.csv"
    bogus.write_text("a,b\n1,2\n")
    assert main(["plot", str(bogus), "-o", str(tmp_path / "x.png")]) == 2
    assert "not a rasidctl recording" in capsys.readouterr().err


def test_sweep_shows_progress_only_on_a_terminal():
    proc = subprocess.run(
        [sys.executable, "-m", "rasidctl", "sweep", "robustness", "--step", "95", "--executor", "serial"],
        capture_output=True, text=True, timeout=120,
    )
    assert proc.returncode == 0
    assert proc.stderr == ""  # not a terminal: no progress line
    assert "| m2 |" in proc.stdout


def test_sweep_shows_a_progress_line_on_a_terminal():
    import os
    import pty

    master, slave = pty.openpty()
    proc = subprocess.Popen(
        [sys.executable, "-m", "rasidctl", "sweep", "robustness", "--step", "95", "--executor", "serial"],
        stdout=subprocess.DEVNULL, stderr=slave, text=True,
    )
    os.close(slave)
    chunks = []
    while True:
        try:
            data = os.read(master, 4096)
        except OSError:  # EIO: the child closed the terminal
            break
        if not data:
            break
        chunks.append(data)
    os.close(master)
    assert proc.wait(timeout=120) == 0
    text = b"".join(chunks).decode()
    assert "robustness sweep: " in text and "/7 (" in text


def test_simulate_runs_a_law_with_its_tuned_model_against_the_configured_plant(capsys):
    """``ff``'s tuned model is a heavier, softer beam (docs/tuning.md): the simulated machine stays
    the configured plant, so its nominal tip MSE is the bake-off's (the model's error shows), not the
    near-zero error of a machine that were the model."""
    from rasidctl.config import load_config
    from rasidctl.method.trajectory import resolve
    from rasidctl.sim import simulate_config

    assert load_config(law="ff").plant != load_config().plant
    assert main(["simulate", "--level", "3", "--pd-model", "rasid", "--controller", "ff", "--json"]) == 0
    shown = json.loads(capsys.readouterr().out)
    config = load_config(law="ff")
    trajectory = resolve("55mm", config)
    on_machine = simulate_config(config, 3, trajectory, load_config().plant, "rasid", controller="ff").metrics
    on_model = simulate_config(config, 3, trajectory, config.plant, "rasid", controller="ff").metrics
    assert shown["tip_mse_mm2"] == pytest.approx(on_machine["tip_mse_mm2"], rel=1e-9)
    assert on_model["tip_mse_mm2"] < on_machine["tip_mse_mm2"] / 10
