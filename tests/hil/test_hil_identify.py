"""``rasidctl identify`` against the emulator, true parameters unknown to the host: the issue's goals.

Two true parameter sets, each within ±30 % of Table 1 in every parameter it
changes, written down before they were measured. For each, one ``identify``
on the emulator (lockstep, so it reruns bit for bit) and two lockstep runs
of the 55 mm move with the ``vsc`` law designed from the identified model
and from the true one:

* k and m2 within 3 %, b within 15 %;
* the identified model's loop within 1.1× the tip MSE of the true model's;
* its ``plant:`` fragment loads as a configuration, and ``--from`` the kept
  recordings gives the live result again, bit for bit.
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys

import pytest

from firmware_protocol import Camera
from framelog_edit import rewrite
from rasidctl.config import load_config

from daemon_process import run_daemon

SETS = {
    "heavier-softer": {"m2": 2.9, "k": 28000.0},
    "five-changed": {"m1": 9.6, "m2": 2.0, "I": 0.5, "k": 38000.0, "b": 7.5},
}
TABLE1 = load_config(None).plant


def _identify(*args: str):
    proc = subprocess.run([sys.executable, "-m", "rasidctl", "identify", "--json", *args], capture_output=True,
                          text=True, timeout=300, stdin=subprocess.DEVNULL)
    return proc.returncode, (json.loads(proc.stdout) if proc.stdout.startswith("{") else None), proc.stderr


def _true_flags(true: dict) -> list:
    return [flag for name, value in true.items() for flag in ("--true", f"{name}={value!r}")]


@pytest.fixture(scope="module", params=sorted(SETS))
def identified(request, tmp_path_factory):
    true = SETS[request.param]
    work = tmp_path_factory.mktemp(f"identify-{request.param}")
    flags = ["--clock", "lockstep", *_true_flags(true)]
    plot = ["--plot", str(work / "identify.png")] if request.param == "heavier-softer" else []  # one is enough
    fmt = ["--record-format", "mcap"] if request.param == "five-changed" else []  # the other keeps CSVs
    code, result, stderr = _identify(*flags, "--out", str(work / "plant.yaml"), "--record-dir", str(work), *plot,
                                     *fmt)
    assert code == 0, stderr[-2000:]
    return request.param, true, flags, work, result


def test_identify_recovers_k_and_m2_within_3_and_b_within_15_percent(identified):
    _, true, _, _, result = identified
    truth = {name: true.get(name, getattr(TABLE1, name)) for name in ("m1", "m2", "I", "k", "b")}
    errors = {name: result["parameters"][name] / truth[name] - 1.0 for name in truth}
    assert abs(errors["k"]) < 0.03 and abs(errors["m2"]) < 0.03, errors
    assert abs(errors["b"]) < 0.15, errors
    assert result["fit_percent"]["accel"] > 90 and result["fit_percent"]["camera"] > 70, result["fit_percent"]


def test_the_loop_designed_from_the_identified_model_tracks_like_the_true_ones(identified, tmp_path):
    _, true, flags, work, _ = identified
    (tmp_path / "true.yaml").write_text("plant:\n" + "".join(f"  {n}: {v!r}\n" for n, v in true.items()))
    mse = {}
    for label, config in (("identified", work / "plant.yaml"), ("true", tmp_path / "true.yaml")):
        code, summary, stderr = run_daemon("--trajectory", "55mm", *flags, "--config", str(config))
        assert code == 0, stderr[-2000:]
        mse[label] = summary["tip_mse_mm2"]
    assert mse["identified"] <= 1.1 * mse["true"], mse


def test_the_plant_fragment_is_a_configuration_with_the_identified_values(identified):
    _, _, _, work, result = identified
    text = (work / "plant.yaml").read_text()
    assert "+-" in text and "fixed" in text  # the uncertainty and the geometry, in comments
    plant = load_config(work / "plant.yaml").plant
    for name, value in result["parameters"].items():
        assert getattr(plant, name) == value
    assert (plant.L, plant.r) == (TABLE1.L, TABLE1.r)
    drive = load_config(work / "plant.yaml").drive
    assert dataclasses.asdict(drive) == result["drive"]  # the drive's effects in their own section


def test_on_the_realistic_drive_identify_measures_its_effects_apart_and_lqr_tracks_better_with_them(tmp_path):
    """The realistic drive's bias (0.1 m/s²) and friction (4 N, 15 N s/m; 4.21 N and 15.8 N s/m in the
    commanded force, k_f = 0.95) in the ``drive:`` section, not in the masses' place; its file run by lqr."""
    flags = ["--clock", "lockstep", "--sim-profile", "realistic", "--true", "m2=2.953"]
    code, result, stderr = _identify(*flags, "--out", str(tmp_path / "plant.yaml"))
    assert code == 0, stderr[-2000:]
    drive = load_config(tmp_path / "plant.yaml").drive
    assert drive.accel_bias == pytest.approx(0.1, rel=0.15)
    assert drive.friction_coulomb == pytest.approx(4.0 / 0.95, rel=0.1)
    assert drive.friction_viscous == pytest.approx(15.0 / 0.95, rel=0.3)
    # the accelerometer's 1 kHz pole (0.159 ms) read as a lag, which the estimator then models as a pole
    assert 1.0e-4 < drive.accel_lag < 4.0e-4, drive.accel_lag
    mse = {}
    for label, config in (("nominal", []), ("identified", ["--config", str(tmp_path / "plant.yaml")])):
        code, summary, stderr = run_daemon("--trajectory", "55mm", "--controller", "lqr", *flags, *config)
        assert code == 0 and summary["force_limit_ticks"] == 0, stderr[-2000:]
        mse[label] = summary["tip_mse_mm2"]
    assert mse["identified"] < 0.5 * mse["nominal"], mse


def test_identify_from_the_kept_recordings_gives_the_live_result_bit_for_bit(identified):
    _, _, _, work, live = identified
    name = identified[0]
    suffix = "mcap" if name == "five-changed" else "csv"  # from an MCAP recording as from a CSV's frame log
    estimation = next(work.glob(f"identify-*-estimation.{suffix}"))
    validation = next(work.glob(f"identify-*-validation.{suffix}"))
    code, again, stderr = _identify("--from", str(estimation), "--validate", str(validation))
    assert code == 0, stderr[-2000:]
    assert again["parameters"] == live["parameters"] and again["stderr"] == live["stderr"]
    assert again["fit_percent"] == live["fit_percent"]


def test_identify_draws_its_figure_when_asked_and_only_then(identified):
    name, _, _, work, _ = identified
    png = work / "identify.png"
    if name != "heavier-softer":  # the fixture asks for the figure of one set only
        assert not png.exists()
        return
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000


def test_a_normal_runs_recording_identifies_the_beam_too(tmp_path):
    true = SETS["heavier-softer"]
    record = tmp_path / "run.csv"
    code, _, stderr = run_daemon("--trajectory", "55mm", "--cycles", "4", "--clock", "lockstep",
                                 *_true_flags(true), "--record", str(record))
    assert code == 0, stderr[-2000:]
    code, result, stderr = _identify("--from", str(record))
    assert code == 0, stderr[-2000:]
    assert result["parameters"]["k"] == pytest.approx(true["k"], rel=0.03)
    assert result["parameters"]["m2"] == pytest.approx(true["m2"], rel=0.03)
    assert any("first 70 %" in note for note in result["notes"])


def test_a_held_out_recording_without_camera_frames_is_refused(identified, tmp_path):
    name, _, _, work, _ = identified
    if name == "five-changed":  # its MCAP holds the frame log exactly: written out, it is edited the same way
        from rasidctl.runtime.framelog import header
        from rasidctl.runtime.records import HEAD as _HEAD
        from rasidctl.runtime.mcap_read import McapFrameLog

        estimation = next(work.glob("identify-*-estimation.mcap"))
        validation = tmp_path / "validation.frames"
        with McapFrameLog(next(work.glob("identify-*-validation.mcap"))) as log:
            validation.write_bytes(header(log.meta) + b"".join(
                _HEAD.pack(kind.encode(), len(payload)) + payload for kind, payload in log.records()))
    else:
        validation = next(work.glob("identify-*-validation.frames"))
        estimation = next(work.glob("identify-*-estimation.csv"))
    blind = rewrite(validation, tmp_path / "blind.frames",
                    lambda kind, frames, written: ([f for f in frames if not isinstance(f.message, Camera)], written))
    code, result, stderr = _identify("--from", str(estimation), "--validate", str(blind))
    assert code == 4 and result is None and "camera frames" in stderr


def test_a_single_move_is_too_short_and_identify_says_so(tmp_path):
    record = tmp_path / "run.csv"
    code, _, stderr = run_daemon("--trajectory", "55mm", "--clock", "lockstep", "--record", str(record))
    assert code == 0, stderr[-2000:]
    code, result, stderr = _identify("--from", str(record))
    assert code == 4 and result is None
    assert "too short" in stderr and "ticks" in stderr
