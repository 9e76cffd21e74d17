"""An experiment read from a frame log: the PD target the drive applied at every tick, rebuilt from
the SETPOINT and PLAN frames it was sent (with and without the drive's plan), and hostile logs refused
or read with what they lost said."""

import dataclasses

import numpy as np
import pytest

from firmware_protocol import Sensor
from rasidctl.config import load_config
from rasidctl.identify.data import read_experiment
from rasidctl.identify.errors import IdentifyError
from rasidctl.identify.excitation import ExcitationSpec, design_excitation
from rasidctl.identify.experiment import run_experiment
from rasidctl.runtime.connection import Emulated
from rasidctl.runtime.records import FrameLogError

from framelog_edit import rewrite

pytestmark = pytest.mark.slow  # each fixture runs the daemon and the emulator

SPEC = ExcitationSpec(periods=1)


def _experiment(tmp_path_factory, name: str, runtime: dict):
    config = load_config(None)
    config = dataclasses.replace(config, runtime=dataclasses.replace(config.runtime, **runtime))
    excitation = design_excitation(config, SPEC)
    work = tmp_path_factory.mktemp(name)
    run = run_experiment(config, excitation, work / "e.csv",
                         connection=Emulated(clock="lockstep", true_params=(("m2", 2.9),)))
    return run.recording, excitation


@pytest.fixture(scope="module")
def planned(tmp_path_factory):
    return _experiment(tmp_path_factory, "plan", {})


@pytest.fixture(scope="module")
def bridged(tmp_path_factory):
    """A 1.0-style run: no plan, each tick a closed-loop SETPOINT and a provisional one 9 ticks ahead."""
    return _experiment(tmp_path_factory, "bridge", {"plan_ticks": 0})


def enabled_sensors(change):
    """A :func:`framelog_edit.rewrite` edit applying ``change(n, frame) -> list of frames`` to the
    n-th ENABLED SENSOR frame of the reads (n from 1), every other frame kept."""
    count = {"n": 0}

    def edit(kind, frames, written):
        if kind != "R":
            return frames, written
        out = []
        for f in frames:
            if isinstance(f.message, Sensor) and f.message.state == 1:
                count["n"] += 1
                out.extend(change(count["n"], f))
            else:
                out.append(f)
        return out, written
    return edit


def _sent_in_order(exp, excitation):
    """The rebuilt targets must be the excitation's samples (in 1 µm counts), in order, after the hold."""
    x = np.round(excitation.trajectory.segments.p0 / 1e-6).astype(int)
    t = np.round(exp.target / 1e-6).astype(int)
    start = int(np.argmax(t != t[0])) - int(np.argmax(x != x[0]))  # where the moving samples begin
    assert start > 0
    n = min(x.size, t.size - start)
    return t[start:start + n], x[:n]


@pytest.mark.parametrize("which", ["planned", "bridged"])
def test_targets_are_the_excitation_as_sent_with_and_without_the_drives_plan(which, request):
    recording, excitation = request.getfixturevalue(which)
    exp = read_experiment(recording)
    rebuilt, sent = _sent_in_order(exp, excitation)
    assert np.array_equal(rebuilt, sent)
    assert exp.lost_frames == 0 and not exp.notes and exp.camera_index.size > 50


def test_a_hello_ack_outside_its_documented_ranges_is_refused(planned, tmp_path):
    recording, _ = planned

    def edit(kind, frames, written):
        if kind == "A":
            frames = [f._replace(message=dataclasses.replace(f.message, tick_rate_hz=0)) for f in frames]
        return frames, written
    bad = rewrite(recording.with_suffix(".frames"), tmp_path / "bad.frames", edit)
    with pytest.raises(FrameLogError, match="tick_rate_hz"):
        read_experiment(bad)


def test_lost_sensor_frames_keep_their_targets_and_leave_their_outputs_out(planned, tmp_path):
    recording, excitation = planned
    edit = enabled_sensors(lambda n, f: [] if n % 97 == 0 else [f])
    lossy = read_experiment(rewrite(recording.with_suffix(".frames"), tmp_path / "lossy.frames", edit))
    whole = read_experiment(recording)
    assert lossy.lost_frames > 20 and np.isnan(lossy.encoder).sum() == lossy.lost_frames
    assert np.array_equal(lossy.target, whole.target)  # the scheduled setpoint of each lost tick


def test_setpoints_that_never_left_the_host_are_not_taken_for_targets(planned, tmp_path):
    recording, _ = planned

    def edit(kind, frames, written):
        if kind == "P":
            written = 0  # as if the link had dropped every setpoint write
        if kind == "L":
            written = 0
        return frames, written
    unsent = rewrite(recording.with_suffix(".frames"), tmp_path / "unsent.frames", edit)
    with pytest.raises(IdentifyError, match="cannot be rebuilt"):
        read_experiment(unsent)


def test_a_stale_sensor_frame_is_skipped_and_said(planned, tmp_path):
    recording, _ = planned
    first = read_experiment(recording).first_tick

    def stale(n, f):  # at the 1500th, a duplicate of a frame from before the experiment, then the frame
        return [f._replace(message=dataclasses.replace(f.message, tick=first - 1)), f] if n == 1500 else [f]
    edit = enabled_sensors(stale)
    exp = read_experiment(rewrite(recording.with_suffix(".frames"), tmp_path / "stale.frames", edit))
    assert len(exp) == len(read_experiment(recording))
    assert any("before the experiment's first tick" in note for note in exp.notes)


def test_accelerometer_samples_at_full_scale_are_left_out_and_counted(planned, tmp_path):
    recording, _ = planned
    edit = enabled_sensors(
        lambda n, f: [f._replace(message=dataclasses.replace(f.message, accel_raw=32767))] if n % 50 == 0 else [f])
    exp = read_experiment(rewrite(recording.with_suffix(".frames"), tmp_path / "clip.frames", edit))
    assert exp.accel_clipped == np.isnan(exp.accel).sum() > 50
