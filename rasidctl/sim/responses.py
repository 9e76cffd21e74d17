"""The closed loop's responses to the learning's bases: what a run's learning fits with.

:func:`learning_plan` runs the loop as the daemon runs it, offline, on the
configured (identified) plant: the law, the estimator, the loop delay
``D = runtime.setpoint_lead`` predicted through the drive's PD
(:class:`rasidctl.estimator.pd_predictor.PDPredictor`), the drive's PD at its
sub-steps. It runs the run's first two cycles once as they are and once per
basis ``ψ_j`` of :mod:`rasidctl.method.learning` added to the feed-forward
(1 N at its peak); the differences are the tip's responses ``R_j``. The stand-in has no sensor noise, no quantisation
no setpoint rounding (1 N of probe is about 1 µm of setpoint) and no clamp of
the drive's PD sub-steps, so that the differences are the loop's linear
response and nothing else (the law itself is linear for ``lqr`` and ``ff``;
for ``vsc`` this is its response along the move).

Cost: two simulated runs of two cycles, made once by a run with learning on, before it connects
(0.38 s for 8 cycles of the 55 mm move, median of three, ``benchmarks/bench_learning.py``).
"""

from __future__ import annotations

import copy
import dataclasses

import numpy as np

from rasidctl.config import Config
from rasidctl.estimator import SIMULATED_ACCEL_LAG, build_estimator
from rasidctl.logs import get_logger
from rasidctl.estimator.pd_predictor import PDPredictor
from rasidctl.method.laws import Law
from rasidctl.method.learning import LearningPlan, basis_forces, check_learnable
from rasidctl.method.model import pendulum_state_space
from rasidctl.method.trajectory import Trajectory
from rasidctl.sim.delay import DelayedSetpointPD
from rasidctl.sim.loop import simulate_estimated, with_loop_delay
from rasidctl.sim.sensors import SensorModel

#: The bases' amplitude in the stand-in [N] (the loop is linear in it: no quantisation there).
PROBE_N = 1.0
#: The stand-in drive's force limit [N]: none, in effect.
UNCLAMPED_N = 1e9
#: Rows of margin between the update and the first row it must reach (beyond the loop's lead).
UPDATE_MARGIN = 5


def standin_config(config: Config) -> Config:
    """``config`` as the stand-in runs it: the loop's delay predicted over, no sensor noise, an
    encoder and setpoints without quantisation."""
    delayed = with_loop_delay(config)
    return dataclasses.replace(
        delayed,
        sensors=dataclasses.replace(delayed.sensors, accel_noise=0.0, camera_noise=0.0, encoder_resolution=1e-12),
        control=dataclasses.replace(delayed.control, setpoint_resolution=0.0),
    )


def standin_run(config: Config, law: Law, ticks: int, feedforward=None, true_plant=None) -> np.ndarray:
    """The stand-in's true state (ticks × 4) over the first ``ticks`` rows of ``law``'s
    reference, with ``feedforward`` [N per row] added to its force feed-forward; the plant is
    the configured one, or ``true_plant`` (the loop still designed and filtering with the
    configured one: how a plant the model is not responds)."""
    cfg = standin_config(config)
    true = cfg.plant if true_plant is None else true_plant
    rate = cfg.rates.control_hz
    period, substeps = cfg.rates.control_period, cfg.rates.pd_substeps
    # the drive's PD unclamped: its sub-steps' derivative kicks reach the amplifier's limit, which
    # would make the response depend on the probe's size (the loop's small-signal response is wanted)
    plant = DelayedSetpointPD(pendulum_state_space(true), cfg.pd, period, substeps, UNCLAMPED_N,
                              cfg.sensors.encoder_resolution, delay_substeps=0)
    sensors = SensorModel(cfg.sensors, true, rate)
    predictor = PDPredictor(cfg.plant, cfg.pd, period, substeps)
    own = dataclasses.replace(law, controller=copy.deepcopy(law.controller))
    converter = getattr(own.controller, "converter", None)
    if converter is not None:  # Eq. 13 without the wire's 1 µm: a probe's 1 N is about that much of setpoint
        converter.resolution = 0.0
    estimator = build_estimator(cfg, accel_lag=SIMULATED_ACCEL_LAG)  # the simulated sensor has no pole
    result = simulate_estimated(own, plant, estimator, sensors, rate, cfg.runtime.setpoint_lead,
                                "learning stand-in", predictor, feedforward=feedforward, ticks=ticks)
    return result.state


def rest_before(tip_velocity: np.ndarray, row: int) -> int:
    """Rows of rest (the tip reference at a standstill) just before ``row``."""
    moving = np.flatnonzero(np.abs(tip_velocity[:row]) > 0.0)
    return row if moving.size == 0 else row - 1 - int(moving[-1])


def learning_plan(config: Config, law: Law, trajectory: Trajectory) -> LearningPlan | None:
    """The learning of a run of ``law`` along ``trajectory`` (``None`` with ``control.learning``
    off): the bases over the run, the closed loop's responses to them, the cycles and the
    update's timing.

    Raises
    ------
    InputError
        The law has no force feed-forward, or the rest between cycles is too short for the update.
    """
    settings = config.control.learning
    if not settings.enabled:
        return None
    rate = config.rates.control_hz
    reference = law.reference
    n = len(reference)
    starts = tuple(s for s in trajectory.cycle_ticks(rate) if s < n)
    lead = config.runtime.setpoint_lead
    camera_lag = 2 * int(round(config.estimator.camera_delay * rate)) + 2
    update_before = lead + 1 + UPDATE_MARGIN
    tip_velocity = reference.state[:, 3]
    if len(starts) > 1:
        check_learnable(law.name, starts, rest_before(tip_velocity, starts[1]), update_before + camera_lag)
    else:
        check_learnable(law.name, starts, 0, 0)
        get_logger().warning("learning", detail="a move of one cycle: no cycle of this run follows to be corrected; "
                             "the run only measures it (the service carries it to the next job of the move)")
    bases = basis_forces(tip_velocity, rate, settings.q_filter_hz)
    ticks = starts[2] if len(starts) > 2 else n
    base = standin_run(config, law, ticks)
    tip = []
    for j in range(bases.shape[1]):
        probe = np.zeros(n)
        probe[:ticks] = PROBE_N * bases[:ticks, j]
        state = standin_run(config, law, ticks, probe)
        tip.append((state[:, 1] - base[:, 1]) / PROBE_N)
    return LearningPlan(
        bases=bases, tip=np.array(reference.state[:, 1]), response_tip=np.column_stack(tip),
        template_starts=(starts[0], starts[1] if len(starts) > 1 else starts[0]), cycle_starts=starts,
        update_before=update_before, camera_lag=camera_lag, gain=settings.gain, cutoff_hz=settings.q_filter_hz,
        max_correction=settings.max_correction_N, rate_hz=rate,
    )


def response_ratio(config: Config, law: Law, plan: LearningPlan, true_plant) -> float:
    """``⟨R, R*⟩ / ⟨R, R⟩`` over the run's second cycle as the learning fits it: ``R`` the
    plan's response (the configured plant), ``R*`` that of ``true_plant`` in the same loop.
    The learning converges on ``true_plant`` for a ratio in ``(0, 2 / γ)``
    (:func:`rasidctl.method.learning.convergence_radius`), and in one step for 1."""
    ticks = plan.response_tip.shape[0]
    probe = np.zeros(len(law.reference))
    probe[:ticks] = PROBE_N * plan.bases[:ticks, 0]
    base = standin_run(config, law, ticks, true_plant=true_plant)
    moved = standin_run(config, law, ticks, probe, true_plant=true_plant)
    true = (moved[:, 1] - base[:, 1]) / PROBE_N
    lo = plan.template_starts[1] if plan.template_starts[1] else 0
    hi = ticks - plan.update_before - plan.camera_lag
    r = plan.response_tip[lo:hi, 0]
    return float(np.dot(r, true[lo:hi]) / np.dot(r, r))
