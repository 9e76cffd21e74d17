"""Issue 13, hostile files: one regression test per finding, through the command line.

Each example runs ``rasidctl.cli.main(argv)`` in a worker process limited to
3 GiB of address space (``hostile_worker.py``), with a generous timeout that
only detects a hang.  Every example must end with its documented exit code
and exactly one line on stderr, without a traceback; where the finding was
memory (an alias bomb, ``/dev/zero``, a huge trajectory) the example's peak
RSS is checked too.  ``rasid-sim --config`` runs as a real subprocess.
"""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from hostile_worker import Worker

#: Peak RSS a refused example may reach [kB]: the worker holds about 150 MB
#: after importing numpy, scipy and matplotlib; the alias bomb took 750 MB,
#: /dev/zero 2 GB in 4 s and a 1e6-cycle trajectory 6 GB before the fixes.
REFUSAL_RSS_KB = 600_000


@pytest.fixture(scope="module")
def worker():
    with Worker() as running:
        yield running


def alias_bomb(levels: int) -> str:
    """A 'billion laughs' value: level k is a list of nine aliases of level k - 1."""
    parts = ['&a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
    names = "abcdefghijklmnop"
    for prev, cur in zip(names[: levels - 1], names[1:levels]):
        parts.append(f"&{cur} [" + ",".join([f"*{prev}"] * 9) + "]")
    return "[" + ", ".join(parts) + "]"


def refused(worker, argv, code, phrase):
    result = worker.run([str(a) for a in argv])
    assert result.problems(allowed=(code,)) == [], result.describe()
    assert phrase in result.stderr, result.describe()
    assert result.peak_rss_kb < REFUSAL_RSS_KB, result.describe()
    return result


# --------------------------------------------------------------------------
# Finding 1: hostile configuration files
# --------------------------------------------------------------------------

HOSTILE_CONFIGS = {
    # name: (file text, phrase of the one line)
    "complex key": ("? [1, 2]\n: 3\n", "a key must be a name or a number, not a list"),
    "nested 5000 deep": ("plant:\n  m1: " + "[" * 5000 + "]" * 5000 + "\n", "nested deeper than 20 levels"),
    "5000-digit integer": ("plant:\n  m1: " + "9" * 5000 + "\n", "a value longer than 4096 characters"),
    "NUL in runtime.device": ('runtime:\n  device: "/dev/tty\\0S0"\n', "runtime.device: expected a non-empty path without NUL"),
    "alias bomb in one value": (f"plant:\n  m1: {alias_bomb(9)}\n", "more than 20000 values (each alias counted expanded)"),
    "m1: 1e300": ("plant:\n  m1: 1.0e300\n", "plant.m1: expected a number <= 10000 [kg], got 1e+300"),
    "L: 1e300": ("plant:\n  L: 1.0e300\n", "plant.L: expected a number <= 10 [m]"),
}
CONFIG_COMMANDS = {
    "check-config FILE": lambda f: ["check-config", f],
    "design --config FILE": lambda f: ["design", "--config", f],
    "simulate --config FILE": lambda f: ["simulate", "--config", f],
    "run --config FILE": lambda f: ["run", "--config", f],
}


@pytest.mark.parametrize("command", CONFIG_COMMANDS)
@pytest.mark.parametrize("case", HOSTILE_CONFIGS)
def test_hostile_config_files_exit_2_with_one_line(worker, tmp_path, command, case):
    text, phrase = HOSTILE_CONFIGS[case]
    path = tmp_path / "hostile.yaml"
    path.write_text(text)
    refused(worker, CONFIG_COMMANDS[command](str(path)), 2, phrase)


@pytest.mark.parametrize("command", CONFIG_COMMANDS)
@pytest.mark.parametrize("special", ["fifo", "/dev/zero"])
def test_a_fifo_or_dev_zero_as_config_is_refused_without_blocking_or_reading(worker, tmp_path, command, special):
    path = special
    if special == "fifo":
        path = str(tmp_path / "config.yaml")
        os.mkfifo(path)  # no writer: a blocking open would hang (it did)
    refused(worker, CONFIG_COMMANDS[command](path), 2, "expected a YAML file")


@pytest.mark.parametrize("plant, design_code, phrase", [
    ("k: 1.0e-300", 3, "not asymptotically stable"),
    ("I: 1.0e-300", 0, None),  # the design exists; the model reference does not (below)
    ("{m2: 1.0, r: 0.5, L: 1.0, I: 0.25}", 0, None),  # e = 0 exactly: was a ZeroDivisionError
])
def test_extreme_plants_design_or_exit_3_and_check_config_names_the_design(worker, tmp_path, plant, design_code,
                                                                            phrase):
    path = tmp_path / "plant.yaml"
    path.write_text(f"plant: {plant}\n" if plant.startswith("{") else f"plant:\n  {plant}\n")
    design = worker.run(["design", "--config", str(path)])
    assert design.problems(allowed=(design_code,)) == [], design.describe()
    if phrase:
        assert phrase in design.stderr
    check = worker.run(["check-config", str(path)])  # check-config reports a design problem as 2
    assert check.problems(allowed=(2,)) == [], check.describe()
    assert ": design: " in check.stderr


def test_rasid_sim_refuses_the_same_hostile_files_in_one_line(tmp_path):
    cases = dict(HOSTILE_CONFIGS)
    del cases["NUL in runtime.device"]  # a rasidctl key
    for name, (text, phrase) in cases.items():
        path = tmp_path / "sim.yaml"
        path.write_text(text.replace("  L: 1.0e300", "  L: 1.0e300"))
        proc = subprocess.run([sys.executable, "-m", "sim_device", "--config", str(path)],
                              capture_output=True, text=True, timeout=120)
        assert proc.returncode == 2, (name, proc.stderr[-500:])
        assert len(proc.stderr.splitlines()) == 1 and "Traceback" not in proc.stderr, (name, proc.stderr[-500:])
        sim_phrase = phrase.split(": ", 1)[-1] if phrase.startswith("plant.") else phrase
        assert sim_phrase in proc.stderr, (name, proc.stderr)
    fifo = tmp_path / "fifo.yaml"
    os.mkfifo(fifo)
    for special in (fifo, "/dev/zero"):
        proc = subprocess.run([sys.executable, "-m", "sim_device", "--config", str(special)],
                              capture_output=True, text=True, timeout=120)
        assert proc.returncode == 2 and "cannot read: is a" in proc.stderr, proc.stderr


# --------------------------------------------------------------------------
# Finding 2: trajectories
# --------------------------------------------------------------------------


@pytest.mark.parametrize("argv, config, phrase", [
    (["check-config", "--trajectory", "1000000000mm"], None, "trajectory distance must be at most 1000 mm"),
    (["run", "--trajectory", "1000000000mm"], None, "trajectory distance must be at most 1000 mm"),
    (["check-config", "CONFIG"], "trajectory:\n  dwell: 1.0e5\n", "trajectory.dwell: expected a number <= 600 [s]"),
    (["check-config", "CONFIG"], "trajectory:\n  cycles: 1000000\n", "expected a whole number <= 10000"),
    (["check-config", "CONFIG", "--trajectory", "big"],
     "trajectory:\n  presets:\n    big: {distance: 0.055, cycles: 1000000}\n", "presets.big.cycles"),
    (["check-config", "CONFIG", "--trajectory", "long"],
     "trajectory:\n  presets:\n    long: {distance: 0.055, cycles: 700}\n", "would last 652"),
    (["simulate", "--cycles", "1000000"], None, "cycles must be at most 10000"),
    (["run", "--cycles", "1000000"], None, "cycles must be at most 10000"),
    (["simulate", "--cycles", "1000"], None, "would last 931.5 s; at most 600 s"),
])
def test_oversized_trajectories_exit_2_naming_the_bound_before_allocating(worker, tmp_path, argv, config, phrase):
    if config is not None:
        path = tmp_path / "traj.yaml"
        path.write_text(config)
        argv = [str(path) if a == "CONFIG" else a for a in argv]
    refused(worker, argv, 2, phrase)


@pytest.mark.parametrize("rows, phrase", [
    ("0,0,0,0\n1e9,0,0,0\n", "t = 1e+09 s, beyond the 600 s"),
    ("0,0,0,0\n1e-12,0,0,0\n", "by at least 1e-06 s"),
    ("0,0,0,0\n0.001," + "1" * 200_000 + ",0,0\n", "field larger than field limit"),
])
def test_hostile_csv_references_exit_2_naming_the_line(worker, tmp_path, rows, phrase):
    path = tmp_path / "reference.csv"
    path.write_text("t,x_d,v_d,a_d\n" + rows)
    result = refused(worker, ["check-config", "--trajectory", str(path)], 2, phrase)
    assert "line 3" in result.stderr


def test_a_fifo_as_csv_reference_is_refused_without_blocking(worker, tmp_path):
    fifo = tmp_path / "reference.csv"
    os.mkfifo(fifo)
    refused(worker, ["check-config", "--trajectory", str(fifo)], 2, "is a FIFO (named pipe), expected a CSV file")


# --------------------------------------------------------------------------
# Finding 3: recordings and figure outputs
# --------------------------------------------------------------------------

HEADER = "t,tick,x_d,v_d,x1,x2,v1,v2,force,setpoint\n"
GOOD_ROWS = "".join(f"{k / 1000},{k},0.001,0,0.001,0.001,0,0,1.5,0.001\n" for k in range(50))


@pytest.mark.parametrize("text, phrase", [
    (HEADER, "no data rows after the header"),
    (HEADER + "0," + "1" * 200_000 + ",0,0,0,0,0,0,0,0\n", "line 2: field larger than field limit (131072)"),
    (HEADER + "0,0,1e308,0,0,0,0,0,0,0\n", "line 2, column x_d: not a finite number within +-1e+12, got '1e308'"),
    (HEADER + "0,0,inf,0,0,0,0,0,0,0\n", "line 2, column x_d: not a finite number"),
    (HEADER + "0,0,0,0,0,0,0,0,0\n", "line 2: 9 fields, the header has 10"),
    ("t,t,tick\n1,2,3\n", "not a rasidctl recording"),
])
def test_hostile_recordings_exit_2_naming_row_and_column(worker, tmp_path, text, phrase):
    path = tmp_path / "recording.csv"
    path.write_text(text)
    refused(worker, ["plot", str(path), "-o", str(tmp_path / "figure.png")], 2, phrase)
    assert not (tmp_path / "figure.png").exists()


@pytest.mark.parametrize("output, phrase", [
    ("x.xyz", "a figure file name must end in one of .png, .pdf, .svg"),
    ("DIR", "(got no extension)"),  # was: wrote DIR.png and printed 'wrote DIR'
    ("dir.png", "it is a directory, expected a figure file"),
])
def test_unwritable_figure_outputs_exit_2_before_anything_is_drawn(worker, tmp_path, output, phrase):
    recording = tmp_path / "recording.csv"
    recording.write_text(HEADER + GOOD_ROWS)
    (tmp_path / "DIR").mkdir()
    (tmp_path / "dir.png").mkdir()
    refused(worker, ["plot", str(recording), "-o", str(tmp_path / output)], 2, phrase)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["DIR", "dir.png", "recording.csv"]


@pytest.mark.parametrize("special", ["fifo", "/dev/zero"])
def test_a_fifo_or_dev_zero_as_recording_is_refused_without_reading(worker, tmp_path, special):
    path = special
    if special == "fifo":
        path = str(tmp_path / "recording.csv")
        os.mkfifo(path)
    refused(worker, ["plot", path, "-o", str(tmp_path / "figure.png")], 2, "expected a CSV recording")


def test_a_recording_with_no_values_on_some_ticks_plots_and_scores_the_others(worker, tmp_path):
    """NaN is "no value" (a rejected reading, a tick the host never saw): kept, not scored."""
    recording = tmp_path / "gaps.csv"
    recording.write_text(HEADER + GOOD_ROWS + "0.05,50,0.001,0,nan,nan,nan,nan,nan,nan\n")
    result = worker.run(["plot", str(recording), "-o", str(tmp_path / "figure.png")])
    assert result.problems(allowed=(0,)) == [], result.describe()
    assert "(tip, 50 ticks)" in result.stdout


@pytest.mark.parametrize("suffix", ["png", "pdf", "svg"])
def test_a_good_recording_plots_in_each_supported_format_even_with_dollar_signs(worker, tmp_path, suffix):
    recording = tmp_path / "a$\\bad{$.csv"  # mathtext would refuse the default title
    recording.write_text(HEADER + GOOD_ROWS)
    figure = tmp_path / f"figure.{suffix}"
    result = worker.run(["plot", str(recording), "-o", str(figure)])
    assert result.problems(allowed=(0,)) == [] and result.stderr == "", result.describe()
    assert result.stdout.startswith(f"wrote {figure}: max tip error 0 mm") and figure.stat().st_size > 1000


@pytest.mark.parametrize("flag", ["--plot", "--plot-trajectory"])
def test_simulate_figure_outputs_share_the_check(worker, tmp_path, flag):
    (tmp_path / "DIR").mkdir()
    for output, phrase in (("x.xyz", "must end in one of"), ("DIR", "(got no extension)")):
        refused(worker, ["simulate", "--cycles", "1", flag, str(tmp_path / output)], 2, phrase)


def test_simulate_csv_output_to_a_fifo_nobody_reads_or_a_directory_is_refused_without_blocking(worker, tmp_path):
    fifo = tmp_path / "out.csv"
    os.mkfifo(fifo)  # an open for writing blocked until a reader came (it hung)
    refused(worker, ["simulate", "--cycles", "1", "--csv", str(fifo)], 2, "a FIFO that nobody reads")
    refused(worker, ["simulate", "--cycles", "1", "--csv", str(tmp_path)], 2, "Is a directory")


def test_simulate_csv_output_to_a_pipe_that_is_read_works(tmp_path):
    proc = subprocess.run(f"{sys.executable} -m rasidctl simulate --cycles 1 --csv /dev/stdout | wc -l",
                          shell=True, capture_output=True, text=True, timeout=120)
    assert proc.stderr == "" and int(proc.stdout.split()[0]) > 1000
