"""The simulation loop: trajectory → controller → plant, one tick at a time."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from rasidctl.config import Config, PlantParams
from rasidctl.method.design import VSCDesign, discretise
from rasidctl.errors import InputError
from rasidctl.method.model import pendulum_state_space
from rasidctl.tick.pipeline import TickPipeline
from rasidctl.scores import tracking_metrics
from rasidctl.sim.plants import DesignModelPlant, ForceInterpolatingPD, SetpointInterpolatingPD
from rasidctl.method.laws import build_law
from rasidctl.method.reference import Reference
from rasidctl.method.trajectory import Trajectory

#: A run whose tip leaves ±this band [m] has diverged; the loop stops there.
DIVERGED_M = 10.0

PD_MODELS = ("paper", "rasid")


@dataclass
class SimResult:
    """Recorded 1 kHz signals of a run and its scores.

    Attributes
    ----------
    t, x_d, v_d : ndarray, shape (n,)
        Time [s] and tip reference [m, m/s].
    state : ndarray, shape (n, 4)
        True ``X(k) = [x1, x2, ẋ1, ẋ2]`` at each tick.
    force, setpoint : ndarray, shape (n,)
        Force command ``u(k)`` [N] (after the clamp) and setpoint ``r(k)`` [m].
    metrics : dict
        See :mod:`rasidctl.scores`; plus ``peak_force_N``,
        ``saturated_ticks``, ``switches``, ``diverged``, ``ticks``.
    """

    t: np.ndarray
    x_d: np.ndarray
    v_d: np.ndarray
    state: np.ndarray
    force: np.ndarray
    setpoint: np.ndarray
    metrics: dict = field(default_factory=dict)
    level: int = 1
    label: str = ""


def simulate(
    controller, plant, reference: Reference, rate_hz: float, level: int = 1, label: str = ""
) -> SimResult:
    """Close the loop with perfect state feedback for the whole reference."""
    t = reference.t
    n = t.size
    x0 = tuple(float(v) for v in reference.state[0])
    plant.reset(x0)
    controller.reset(x0[0])
    state = plant.state
    states, forces, setpoints = [], [], []
    step, advance = controller.step, plant.advance
    rows = reference.rows()
    diverged = False
    for k in range(n):
        ref, f_ff = rows[k]
        u, r = step(state, ref, f_ff)
        states.append(state)
        forces.append(u)
        setpoints.append(r)
        state = advance(u, r)
        if not -DIVERGED_M < state[1] < DIVERGED_M:
            diverged = True
            break
    return _result(reference, rate_hz, states, forces, setpoints, plant, controller, diverged, level, label)


def _padded(rows: list, n: int, width: int | None, fill: float) -> np.ndarray:
    """``rows`` as an array of ``n`` rows, the unrecorded tail (after a divergence) filled."""
    out = np.full((n, width) if width else n, fill)
    out[: len(rows)] = np.array(rows) if rows else fill
    return out


def _result(reference, rate_hz, states, forces, setpoints, plant, controller, diverged, level, label,
            n: int | None = None) -> SimResult:
    """Arrays and scores of a run (shared by the perfect-feedback and estimated loops), of its
    first ``n`` ticks (default: the whole reference)."""
    n = reference.t.size if n is None else n
    x_d, v_d = reference.state[:n, 1], reference.state[:n, 3]
    state_arr = _padded(states, n, 4, np.inf)
    metrics = tracking_metrics(state_arr[:, 0], state_arr[:, 1], x_d, v_d, rate_hz)
    metrics.update(
        peak_force_N=float(plant.peak_force),
        saturated_ticks=int(controller.saturated_ticks),
        switches=int(controller.switches),
        diverged=diverged,
        ticks=int(n),
    )
    return SimResult(
        reference.t[:n], x_d, v_d, state_arr, _padded(forces, n, None, np.nan), _padded(setpoints, n, None, np.nan),
        metrics, level, label,
    )


def simulate_estimated(
    law, plant, estimator, sensors, rate_hz: float, predict_ticks: int = 0, label: str = "level 3",
    pd_predictor=None, feedforward=None, ticks: int | None = None,
) -> SimResult:
    """Level 3: the controller acts on the estimator's state, not the truth.

    The tick pipeline is the daemon's (:class:`rasidctl.tick.pipeline.TickPipeline`);
    this loop keeps only the plant and the sensors. Each tick ``k``: the
    sensors observe the true state and the force acting now; the pipeline
    fuses the sample that arrives (``predict_ticks = D`` ticks old, of tick
    ``k − D``) and any camera frames, carries its estimate forward ``D``
    ticks — through the drive's PD with the setpoints sent meanwhile when a
    ``pd_predictor`` is given, else with the forces commanded meanwhile (the
    paper's PD model applies ``u(j−1)`` at the sample instant ``j``) — and
    the law computes ``u(k)`` with Eq. 13 on the predicted base position (on
    the encoder reading when ``D = 0``); the plant advances. When the law
    rejects disturbances (:attr:`rasidctl.method.laws.Law.rejects_disturbance`) and
    the estimator has the disturbance state, the estimated disturbance force
    is carried through the prediction and subtracted from the feed-forward.

    Parameters
    ----------
    law : rasidctl.method.laws.Law
        Controller and reference.
    feedforward : sequence of float, optional
        A force [N] added to each reference row's feed-forward (a learned correction,
        :mod:`rasidctl.method.learning`), one per tick.
    ticks : int, optional
        Simulate only the first ``ticks`` ticks of the reference.
    """
    reference, controller = law.reference, law.controller
    n = reference.t.size if ticks is None else min(int(ticks), reference.t.size)
    x0 = tuple(float(v) for v in reference.state[0])
    plant.reset(x0)
    sensors.reset()
    pipe = TickPipeline(law, estimator, predict_ticks, pd_predictor)
    pipe.reset(x0, tick=-1)
    state = plant.state
    states, forces, setpoints, estimates = [], [], [], []
    rows = pipe.reference
    diverged = False
    D = predict_ticks
    for k in range(n):
        sample, frames = sensors.observe(k, state, plant.last_force, plant.mean_force)
        if sample is not None:
            pipe.fuse(*sample)
        for capture, tip in frames:
            pipe.fuse_camera(capture, tip)
        estimate = pipe.predict(k - D)
        ref, f_ff = rows[k]
        if feedforward is not None:
            f_ff += feedforward[k]
        u, r = pipe.command(estimate, ref, f_ff)
        pipe.sent(k, r, u)
        pipe.prepare_next()
        states.append(state)
        estimates.append(estimate)
        forces.append(u)
        setpoints.append(r)
        state = plant.advance(u, r)
        if not -DIVERGED_M < state[1] < DIVERGED_M or not estimator.healthy:
            diverged = True
            break
    result = _result(reference, rate_hz, states, forces, setpoints, plant, controller, diverged, 3, label, n)
    est_arr = _padded(estimates, n, 4, np.inf)
    rms = np.sqrt(np.mean((est_arr - result.state) ** 2, axis=0)) if not diverged else np.full(4, np.inf)
    result.metrics.update(
        estimation_rms={
            "x1_um": 1e6 * float(rms[0]), "x2_um": 1e6 * float(rms[1]),
            "v1_mm_s": 1e3 * float(rms[2]), "v2_mm_s": 1e3 * float(rms[3]),
        },
        estimator={k: int(v) for k, v in estimator.stats.items()},
    )
    result.estimate = est_arr
    return result


def build_plant(config: Config, level: int, true_params: PlantParams | None = None, pd_model: str = "paper"):
    """The plant of a simulation level with the true parameters (default: nominal)."""
    params = config.plant if true_params is None else true_params
    ss = pendulum_state_space(params)
    period = config.rates.control_period
    limit = config.actuator.force_limit
    if level == 1:
        d = discretise(ss, period, config.design.method)
        return DesignModelPlant(d.Ad, d.Bd, limit)
    if level == 2:
        if pd_model not in PD_MODELS:
            raise InputError(f"unknown PD model {pd_model!r}; expected one of {', '.join(PD_MODELS)}")
        cls = ForceInterpolatingPD if pd_model == "paper" else SetpointInterpolatingPD
        return cls(ss, config.pd, period, config.rates.pd_substeps, limit)
    if level == 3:
        if pd_model == "rasid":  # the drive's PD runs on its quantised encoder
            return SetpointInterpolatingPD(
                ss, config.pd, period, config.rates.pd_substeps, limit, config.sensors.encoder_resolution
            )
        return build_plant(config, 2, true_params, pd_model)
    raise InputError(f"unknown simulation level {level!r}; expected 1, 2 or 3")


def with_loop_delay(config: Config) -> Config:
    """``config`` with the daemon's loop delay in level 3: the encoder and accelerometer samples
    ``D = runtime.setpoint_lead`` ticks late (:mod:`rasidctl.sim.sensors`) and the estimator
    predicting over them through the drive's PD (``estimator.sensor_delay = D / f``, and
    :class:`~rasidctl.estimator.pd_predictor.PDPredictor` with ``pd_model="rasid"``), as the
    loop schedules a setpoint computed from sample ``k`` to act at tick ``k + D``.

    The packaged defaults simulate the paper's level 3 instead (``estimator.sensor_delay`` 0:
    no prediction); with the delay the level-3 tip MSE of ``vsc`` is the loop's within 10 %
    (docs/tuning.md, "The procedure")."""
    delay = config.runtime.setpoint_lead / config.rates.control_hz
    return dataclasses.replace(config, sensors=dataclasses.replace(config.sensors, sensor_delay=delay),
                               estimator=dataclasses.replace(config.estimator, sensor_delay=delay))


def simulate_config(
    config: Config,
    level: int,
    trajectory: Trajectory,
    true_params: PlantParams | None = None,
    pd_model: str = "paper",
    design: VSCDesign | None = None,
    controller: str = "vsc-paper",
) -> SimResult:
    """Design from ``config`` (nominal plant) and simulate against ``true_params``.

    ``controller`` is one of :data:`rasidctl.method.laws.LAWS`; the default is the
    paper's law, which is what the levels reproduce.
    """
    law = build_law(config, controller, trajectory, design)
    plant = build_plant(config, level, true_params, pd_model)
    label = f"level {level}" + (f" ({pd_model} PD)" if level >= 2 else "") + f", {controller}"
    rate = config.rates.control_hz
    if level == 3:
        from rasidctl.estimator import SIMULATED_ACCEL_LAG, build_estimator
        from rasidctl.sim.sensors import SensorModel

        sensors = SensorModel(config.sensors, config.plant if true_params is None else true_params, rate)
        predict_ticks = int(round(config.estimator.sensor_delay * rate)) if sensors.sensor_delay else 0
        predictor = None
        if pd_model == "rasid":
            from rasidctl.estimator.pd_predictor import PDPredictor

            predictor = PDPredictor(config.plant, config.pd, config.rates.control_period, config.rates.pd_substeps)
        estimator = build_estimator(config, accel_lag=SIMULATED_ACCEL_LAG)
        return simulate_estimated(law, plant, estimator, sensors, rate, predict_ticks, label, predictor)
    return simulate(law.controller, plant, law.reference, rate, level, label)
