"""The controlled stop in a closed loop: ControlLoop against the drive-like PD plant
(rasidctl.sim.plants.SetpointInterpolatingPD: the drive's 10 kHz PD on a quantised
encoder and the pendulum model), in-process and deterministic."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from firmware_protocol import DriveState, Frame, Sensor, SensorFlag

from rasidctl.errors import ExitCode
from rasidctl.estimator import build_estimator
from rasidctl.method.laws import build_law
from rasidctl.method.model import pendulum_state_space
from rasidctl.runtime.loop import ControlLoop, Phase
from rasidctl.runtime.units import DeviceUnits
from rasidctl.sim.plants import SetpointInterpolatingPD
from rasidctl.method.trajectory import resolve
from drive_doubles import ACK, FakeLink

LSB = 122070e-9 * 9.80665  # accelerometer scale of ACK [m/s² per LSB]


class ClosedLoop:
    """The loop and a plant: each tick the plant applies the target the loop scheduled."""

    def __init__(self, config, law="vsc"):
        self.config = config
        ss = pendulum_state_space(config.plant)
        self.accel_row = (ss.A[3], float(ss.B[3, 0]))
        self.plant = SetpointInterpolatingPD(ss, config.pd, config.rates.control_period, config.rates.pd_substeps,
                                             config.actuator.force_limit, 1e-6)
        self.loop = ControlLoop(config, build_law(config, law, resolve("55mm", config, cycles=1)),
                                build_estimator(config), DeviceUnits.from_hello_ack(ACK), FakeLink())
        self.k = 0
        self.loop.start(self.sensor())
        self.target = 0.0
        self.truth = []

    def sensor(self):
        x = self.plant.state
        row, b = self.accel_row
        accel = float(row @ np.array(x)) + b * self.plant.last_force
        return Sensor(tick=1000 + self.k, encoder_counts=round(x[0] / 1e-6), accel_raw=round(accel / LSB),
                      state=DriveState.ENABLED, flags=SensorFlag.SETPOINT_VALID, fault_flags=0,
                      sp_applied_tick=0, sp_for_tick=0, force_mn=round(self.plant.last_force * 1e3),
                      force_mean_mn=round(self.plant.mean_force * 1e3))

    def step(self):
        self.loop.on_frames([Frame(seq=0, message=self.sensor())], 0.0)
        self.target = self.loop.schedule.get(self.k, self.target)  # what the drive applies in interval k
        self.plant.advance(0.0, self.target)
        self.truth.append((self.k, *self.plant.state, self.plant.peak_force, self.loop.phase))
        self.plant.peak_force = 0.0
        self.k += 1


def test_a_stop_mid_move_brings_base_and_tip_to_rest_smoothly_without_leaving_the_planned_envelope(default_config):
    run = ClosedLoop(default_config)
    settle = run.loop.run_start
    dwell = round(default_config.trajectory.dwell * default_config.rates.control_hz)
    while run.k < settle + dwell + 90:  # 90 ms into the first move: about 0.4 m/s, still accelerating
        run.step()
    assert run.loop.trip is None
    run.loop.request_stop("SIGTERM")
    stop_at = run.k
    while run.loop.phase is not Phase.DONE and run.k < stop_at + 2000:
        run.step()
    assert run.loop.phase is Phase.DONE and run.loop.steering.abandoned is None and run.loop.trip is None
    truth = np.array([t[:6] for t in run.truth], dtype=float)
    after = truth[truth[:, 0] >= stop_at]
    x1, x2, v1, v2, force = after[:, 1], after[:, 2], after[:, 3], after[:, 4], after[:, 5]
    stop = run.loop.stop
    assert stop.describe()["from_velocity_m_s"] > 0.3  # it was really moving
    # the base ends where the plan said (within the tracking error) and at rest, the tip with it
    assert x1[-1] == pytest.approx(stop.profile.end, abs=0.5e-3)
    assert abs(v1[-1]) < 2e-3 and abs(x2[-1] - x1[-1]) < 0.1e-3 and abs(v2[-1]) < 5e-3
    # jerk-limited: the base's acceleration stays near the stop's limit (5 m/s²), no jolt
    accel = np.diff(v1) * default_config.rates.control_hz
    assert np.max(np.abs(accel)) < 1.5 * default_config.runtime.stop_deceleration
    assert np.max(np.abs(force)) < default_config.actuator.force_limit
    # the tip stays on the base: the law damps the beam during the stop
    assert np.max(np.abs(x2 - x1)) < 0.3e-3


def test_the_stop_from_rest_holds_and_ends_after_the_hold(default_config):
    run = ClosedLoop(default_config)
    for _ in range(50):  # settling at the start
        run.step()
    run.loop.request_stop("SIGINT")
    stop_at = run.k
    while run.loop.phase is not Phase.DONE and run.k < stop_at + 1000:
        run.step()
    assert run.loop.phase is Phase.DONE
    assert run.loop.stop.profile.duration < 0.01
    assert abs(run.plant.state[0]) < 5e-6  # it did not move


def test_a_base_that_leaves_the_stop_profile_abandons_it_and_commands_nothing_more(default_config):
    config = dataclasses.replace(default_config, runtime=dataclasses.replace(default_config.runtime,
                                                                              base_error_limit=0.5e-3))
    run = ClosedLoop(config)
    for _ in range(50):
        run.step()
    run.loop.request_stop("SIGTERM")
    run.step()
    sent = len(run.loop.link.sent)
    run.plant.state = (run.plant.state[0] + 5e-3,) + run.plant.state[1:]  # knocked 5 mm aside
    for _ in range(30):
        run.step()
        if run.loop.phase is Phase.DONE:
            break
    assert run.loop.phase is Phase.DONE and "left the controlled stop" in run.loop.steering.abandoned
    # a trip, even after a signal: exit 0 would hide that the stop failed
    assert run.loop.trip.code == ExitCode.FOLLOWING_ERROR and run.loop.stop_reason == "SIGTERM"
    assert len(run.loop.link.sent) - sent < 30  # it stopped commanding
