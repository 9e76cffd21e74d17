"""Drive profiles end to end: the effects as the host sees them, the configuration,
the command line and the exit report.

The drive runs as the pure per-tick function (no pty) for the physics; the CLI
and the exit report run as real processes on a real pty.
"""

from __future__ import annotations

import math
import subprocess

import numpy as np
import pytest

from firmware_protocol import Camera as CameraMsg, Disable, Enable, Hello, Sensor, Setpoint

from sim_device.config import load_config, with_changes
from sim_device.drive import Drive
from sim_device.errors import ConfigError
from sim_device.profile import EFFECTS, parse_profile
from sim_device.sensors import G0

from emulator_host import SIM, lockstep
from ideal_digest import GOLDEN, digest_run

QUIET = {"accelerometer": {"noise_std": 0.0}, "camera": {"noise_std": 0.0}}


def _drive(profile: str, **sections) -> Drive:
    cfg = with_changes(load_config(), profile=profile, **sections)
    d = Drive(cfg)
    d.receive(Hello(version_major=1, version_minor=0, session=7))
    return d


def _run(d: Drive, ticks: int, target=None):
    """Enable at tick 5, then answer with ``target(i) -> m`` (None: hold the start).

    Returns (sensors, cameras with their run tick, truth rows)."""
    sensors, cameras, rows = [], [], []
    out: list = []
    for i in range(ticks):
        if i == 5:
            d.receive(Enable(session=7))
        elif i > 8 and target is not None:
            d.receive(Setpoint(for_tick=d.tick_no - 3,
                               position_counts=int(round(target(i) / d.res))))
        d.tick(out)
        for cls, values in out:
            if cls is Sensor:
                sensors.append(values)
            elif cls is CameraMsg:
                cameras.append((i, values))
        out.clear()
        rows.append(d.row)
    return sensors, cameras, rows


def _accel(sensors) -> np.ndarray:
    scale = 122070e-9 * G0
    return np.array([s[2] for s in sensors]) * scale


# -- the ideal profile ----------------------------------------------------------

def test_the_realistic_values_do_nothing_under_the_ideal_profile():
    # the config may carry the values; only a profile that turns an effect on uses it
    changed = {"friction_coulomb": 9.0, "cogging_amplitude": 7.0, "force_constant": 0.5,
               "accel_bias": 3.0, "mode2_frequency": 100.0}
    assert digest_run("default", realistic=changed) == GOLDEN["default"]


def test_every_other_profile_changes_what_the_drive_does():
    digests = {e: digest_run("default", profile=e) for e in EFFECTS}
    digests["realistic"] = digest_run("default", profile="realistic")
    assert GOLDEN["default"] not in digests.values()
    assert len(set(digests.values())) == len(digests)


# -- the sensors ------------------------------------------------------------------

def test_accelerometer_bias_shows_in_the_readings_at_rest():
    at_rest = _accel(_run(_drive("accel-bias", **QUIET), 300)[0])
    assert np.all(at_rest == round(0.1 / (122070e-9 * G0)) * 122070e-9 * G0)
    ideal = _accel(_run(_drive("ideal", **QUIET), 300)[0])
    assert np.all(ideal == 0.0)
    noisy = _accel(_run(_drive("accel-bias"), 4000)[0])
    assert noisy.mean() == pytest.approx(0.1, abs=4 * 0.04909 / math.sqrt(4000))


@pytest.mark.parametrize("order, bandwidth, lag_range", [
    (1, 1000.0, (0.2e-3, 0.5e-3)),      # the default: the sensor's own pole, 0.16 ms
    (2, 300.0, (0.6e-3, 1.0e-3)),       # the datasheet's two-pole post filter, 0.75 ms
])
def test_accelerometer_low_pass_shows_as_a_lag_in_the_drives_readings(order, bandwidth, lag_range):
    """The same 20 Hz motion with and without the filter: the readings lag by about the
    low-pass's group delay plus what the unfiltered sample leads by (it is the
    acceleration just after the tick's first force update; the exact transfer function
    is tested on the plant, test_emulator_realistic_plant.py), at unit gain."""
    def target(i):
        return 5e-4 * math.sin(2 * math.pi * 20.0 * i / 1000.0)

    values = {"accel_filter_order": order, "accel_bandwidth": bandwidth}
    lagged = _accel(_run(_drive("accel-filter", realistic=values, **QUIET), 1500, target)[0])[500:1500]
    true = _accel(_run(_drive("ideal", **QUIET), 1500, target)[0])[500:1500]
    phasor = np.exp(-2j * math.pi * 20.0 * np.arange(1000) / 1000.0)
    ratio = (lagged @ phasor) / (true @ phasor)
    assert abs(ratio) == pytest.approx(1.0, abs=0.01)
    assert lag_range[0] < -np.angle(ratio) / (2 * math.pi * 20.0) < lag_range[1]


def test_camera_delays_vary_frame_to_frame_within_the_jitter_and_keep_their_order():
    d = _drive("camera-jitter", **QUIET)
    _, cams, _ = _run(d, 3000, lambda i: 0.02 * min(i / 1000.0, 1.0))
    delays = [i - values[0] for i, values in cams]      # emission run tick - capture tick
    assert min(delays) >= 22 and max(delays) <= 28
    assert len(set(delays)) >= 5
    assert abs(np.mean(delays) - 25.0) < 1.0
    captures = [values[0] for _, values in cams]
    assert captures == sorted(captures)
    # the capture schedule and the measurements are the ideal camera's (own random stream)
    ideal = _drive("ideal", **QUIET)
    _, ideal_cams, _ = _run(ideal, 3000, lambda i: 0.02 * min(i / 1000.0, 1.0))
    ideal_captures = [v[0] for _, v in ideal_cams]
    n = min(len(captures), len(ideal_captures)) - 1      # the last may still be on its way
    assert n > 80 and captures[:n] == ideal_captures[:n]
    assert [v[1] for _, v in cams][:n] == [v[1] for _, v in ideal_cams][:n]
    assert d.profile_report()["camera_delay_ticks"] == {"min": min(d.camera.delays),
                                                        "max": max(d.camera.delays)}


# -- the plant, as the host sees it ------------------------------------------------

@pytest.mark.parametrize("profile, kf", [("cogging", 1.0), ("cogging+force-constant", 0.95)])
def test_holding_still_takes_the_cogging_force_over_the_force_constant(profile, kf):
    """The PD holds the base at a grid of positions; at rest the command it reports
    (SENSOR force) balances the cogging: F_cmd = -A sin(2 pi x1 / pitch) / k_f."""
    positions = [i * 0.0025 for i in range(25)]          # 0 ... 60 mm, two pitches
    d = _drive(profile, **QUIET)
    sensors, _, rows = _run(d, 400 * len(positions), lambda i: positions[min(i // 400, 24)])
    # at rest the encoder may toggle between two counts (12 N spikes of kd through one
    # count): average the interval means and the position over the last 200 ticks of a hold
    x1 = np.array([np.mean([r[2] for r in rows[400 * n + 200:400 * n + 400]])
                   for n in range(len(positions))])
    f_cmd = np.array([np.mean([s[9] for s in sensors[400 * n + 200:400 * n + 400]]) / 1000.0
                      for n in range(len(positions))])
    expected = -2.0 * np.sin(2 * math.pi * x1 / 0.03) / kf
    assert np.max(np.abs(f_cmd - expected)) < 0.25       # the encoder's 1 um is 0.15 N of kp
    # amplitude and period fitted from the readings alone
    k = 2 * math.pi / 0.03
    basis = np.column_stack([np.sin(k * x1), np.cos(k * x1)])
    (a, b), *_ = np.linalg.lstsq(basis, f_cmd, rcond=None)
    assert math.hypot(a, b) == pytest.approx(2.0 / kf, rel=0.03)
    # one pitch (12 grid steps) later the same force, half a pitch later the opposite
    assert np.max(np.abs(f_cmd[:13] - f_cmd[12:])) < 0.3
    assert np.max(np.abs(f_cmd[:19] + f_cmd[6:])) < 0.3


def test_second_mode_is_visible_in_the_accelerometer_and_at_the_tip():
    def step(i):
        return 0.0 if i < 100 else 1e-3

    # a 10 nm encoder: no quantisation hash from the PD's derivative in the band
    fine = {**QUIET, "drive": {"encoder_resolution": 1e-8}}
    s_m2, _, rows_m2 = _run(_drive("mode2", **fine), 600, step)
    s_id, _, rows_id = _run(_drive("ideal", **fine), 600, step)
    a_m2, a_id = _accel(s_m2)[100:356], _accel(s_id)[100:356]
    freqs = np.fft.rfftfreq(256, 1e-3)
    band = (freqs > 250) & (freqs < 400)
    p_m2 = np.abs(np.fft.rfft(a_m2 * np.hanning(256))) ** 2
    p_id = np.abs(np.fft.rfft(a_id * np.hanning(256))) ** 2
    assert p_m2[band].sum() > 1000 * p_id[band].sum()
    assert 290 < freqs[band][np.argmax(p_m2[band])] < 330
    # at the tip: the true tip minus the rigid pendulum's tip is the mode, micrometre-sized
    extra = np.array([r[3] - r[2] - 0.526 * math.sin(r[6]) for r in rows_m2[100:200]])
    assert 1e-8 < np.max(np.abs(extra)) < 1e-5
    ideal_extra = np.array([r[3] - r[2] - 0.526 * math.sin(r[6]) for r in rows_id[100:200]])
    assert np.max(np.abs(ideal_extra)) < 1e-15


def test_with_friction_the_base_stays_put_after_the_safe_stop_powers_off():
    d = _drive("friction", **QUIET)
    _, _, rows = _run(d, 200, lambda i: 0.02 * min(i / 300.0, 1.0))    # DISABLE mid-move
    d.receive(Disable())
    out: list = []
    for _ in range(2500):
        d.tick(out)
        out.clear()
        rows.append(d.row)
    off = [r for r in rows if r[8] == 0 and r[0] > 300]      # DISABLED again, after the stop
    assert d.counters()["state"] == "DISABLED" and len(off) > 100
    assert {r[2] for r in off[-100:]} == {off[-1][2]}          # held by stiction: no drift at all
    assert d.stop.record["cause"] == "DISABLE"


# -- configuration and the command line ---------------------------------------------

@pytest.mark.parametrize("text, expected", [
    ("ideal", frozenset()),
    ("realistic", frozenset(EFFECTS)),
    ("friction", frozenset({"friction"})),
    (" mode2+accel-filter ", frozenset({"mode2", "accel-filter"})),
])
def test_profile_names_parse(text, expected):
    assert parse_profile(text).effects == expected


@pytest.mark.parametrize("text, expected", [
    ("realistc", "unknown effect 'realistc'"),
    ("friction+", "empty effect name"),
    ("ideal+friction", "'ideal' is a profile of its own and cannot be combined"),
    ("friction+realistic", "'realistic' is a profile of its own"),
    ("x" * 500, "longer than 160 characters"),
    (3, "expected a profile name"),
])
def test_bad_profiles_are_refused_with_one_line(text, expected):
    with pytest.raises(ConfigError) as err:
        parse_profile(text)
    assert expected in str(err.value) and "\n" not in str(err.value)
    assert len(str(err.value)) < 400


def test_the_profile_comes_from_the_file_and_the_command_line_overrides_it(tmp_path):
    f = tmp_path / "p.yaml"
    f.write_text("profile: friction\nrealistic:\n  friction_coulomb: 2.5\n")
    cfg = load_config(f)
    assert cfg.profile.effects == {"friction"} and cfg.realistic.friction_coulomb == 2.5
    assert cfg.realistic.cogging_pitch == 0.03                  # the rest from the defaults
    assert load_config(f, profile="ideal").profile.ideal
    assert load_config().profile.name == "ideal"


@pytest.mark.parametrize("text, expected", [
    ("realistic:\n  friction_coulomb: -1\n", "realistic.friction_coulomb: expected a number >= 0"),
    ("realistic:\n  friction_static: 1.0\n", "friction_static: must be >= realistic.friction_coulomb"),
    ("realistic:\n  camera_jitter: 0.0025\n", "camera_jitter: must be a whole number of ticks"),
    ("realistic:\n  camera_jitter: 0.03\n", "camera_jitter: cannot exceed camera.delay"),
    ("realistic:\n  mode2_effective_mass: 20\n", "mode2_effective_mass: must be below"),
    ("realistic:\n  mode2_participation: 0\n", "mode2_participation: must be at least 1e-3"),
    ("realistic:\n  cogging_pitch: 0\n", "cogging_pitch: expected a number >= 0.0001"),
    ("realistic:\n  stiction: 3\n", "realistic.stiction: unknown key"),
    ("profile: wobbly\n", "profile: profile 'wobbly': unknown effect"),
])
def test_bad_realistic_values_are_refused_naming_the_key(tmp_path, text, expected):
    f = tmp_path / "bad.yaml"
    f.write_text(text)
    with pytest.raises(ConfigError) as err:
        load_config(f)
    assert expected in str(err.value), str(err.value)


def test_a_bad_profile_on_the_command_line_exits_2_with_one_line():
    p = subprocess.run(SIM + ["--profile", "friction+wind"], capture_output=True, text=True,
                       timeout=60)
    assert p.returncode == 2 and p.stdout == ""
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rasid-sim: error: --profile: ")
    assert "unknown effect 'wind'" in lines[0] and "Traceback" not in p.stderr


def test_the_exit_report_names_the_profile_and_its_values(sim, host):
    s = sim(["--profile", "realistic"], config=lockstep())
    h = host(s.pty)
    h.handshake()
    seen = h.run(300, setpoint=lambda i, sensor: 0)
    assert len(seen) == 300
    h.close()
    assert s.wait() == 0
    rep = s.report()["profile"]
    assert rep["name"] == "realistic" and rep["effects"] == list(EFFECTS)
    assert rep["values"]["friction_coulomb"] == 4.0 and rep["values"]["mode2_frequency"] == 304.1
    s2 = sim([], config=lockstep())
    h2 = host(s2.pty)
    h2.handshake()
    h2.close()
    assert s2.wait() == 0
    assert s2.report()["profile"] == {"name": "ideal", "effects": []}
    assert h2.ack == h.ack                         # HELLO_ACK: the same under either profile
