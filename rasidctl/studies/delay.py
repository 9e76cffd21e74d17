"""Tracking error against the closed-loop delay (beyond the paper).

The paper's experiments had about 2 ms of delay on the encoder and
accelerometer samples (USB) that the control law did not account for, and
the paper suspected it for results worse than simulation.  This study runs
level 3 on the drive's PD loop (estimated states, quantised encoder,
setpoint interpolation) with a loop delay ``τ``:

* the whole ticks of ``τ`` are a transport delay of the encoder and
  accelerometer samples (``sensors.sensor_delay``);
* the remainder (a fraction of a tick) delays the setpoint path inside the
  drive, at the 0.1 ms resolution of its PD sub-steps
  (:class:`rasidctl.sim.delay.DelayedSetpointPD`).

With ``compensate`` the estimator predicts over the whole ticks of the
delay through the drive's PD (``estimator.sensor_delay``,
:mod:`rasidctl.estimator.pd_predictor`) — what the daemon does, whose
delay is a whole number of ticks by construction (scheduled setpoints).
The fraction is never modelled.  Without ``compensate`` nothing is: the
paper's situation.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from rasidctl.config import Config, PlantParams
from rasidctl.estimator import SIMULATED_ACCEL_LAG, build_estimator
from rasidctl.estimator.pd_predictor import PDPredictor
from rasidctl.method.laws import build_law
from rasidctl.method.model import pendulum_state_space
from rasidctl.sim.delay import DelayedSetpointPD
from rasidctl.sim.loop import simulate_estimated
from rasidctl.sim.sensors import SensorModel
from rasidctl.studies.executors import open_executor, run_all
from rasidctl.method.trajectory import Trajectory

#: A run "breaks" when its max tip error reaches this [mm] (the paper's Table 3 bound).
BREAK_MM = 1.0


def split_delay(delay: float, rate_hz: float, substeps: int) -> tuple[int, int]:
    """``τ`` [s] → (whole ticks, remaining PD sub-steps), rounded to a sub-step."""
    fine = int(round(delay * rate_hz * substeps))
    return divmod(fine, int(substeps))


def delay_config(config: Config, whole_ticks: int, compensate: bool) -> Config:
    """``config`` with a sample transport delay of ``whole_ticks``, predicted over or not."""
    delay = whole_ticks / config.rates.control_hz
    return dataclasses.replace(
        config,
        sensors=dataclasses.replace(config.sensors, sensor_delay=delay),
        estimator=dataclasses.replace(config.estimator, sensor_delay=delay if compensate else 0.0),
    )


def delay_run(config: Config, trajectory: Trajectory, controller: str, delay: float, compensate: bool,
              true_plant: PlantParams) -> dict:
    """One level-3 run (drive PD) with loop delay ``delay`` [s]; its metrics. The plant is
    ``true_plant`` (no default: a law's configuration may hold its tuned model, never the machine)
    and the law's model ``config.plant``.

    Returns
    -------
    dict
        ``delay_ms``, ``controller``, ``compensate``, ``whole_ticks``,
        ``substeps`` (of the fraction), ``max_tip_error_mm``, ``tip_mse_mm2``,
        ``peak_force_N``, ``saturated_ticks``, ``diverged``.
    """
    rate = config.rates.control_hz
    whole, fraction = split_delay(delay, rate, config.rates.pd_substeps)
    cfg = delay_config(config, whole, compensate)
    law = build_law(cfg, controller, trajectory)
    true = true_plant
    plant = DelayedSetpointPD(
        pendulum_state_space(true), cfg.pd, cfg.rates.control_period, cfg.rates.pd_substeps,
        cfg.actuator.force_limit, cfg.sensors.encoder_resolution, delay_substeps=fraction,
    )
    sensors = SensorModel(cfg.sensors, true, rate)
    predict_ticks = whole if compensate else 0  # as rasidctl.sim.loop.simulate_config
    predictor = PDPredictor(cfg.plant, cfg.pd, cfg.rates.control_period, cfg.rates.pd_substeps)
    estimator = build_estimator(cfg, accel_lag=SIMULATED_ACCEL_LAG)
    result = simulate_estimated(
        law, plant, estimator, sensors, rate, predict_ticks,
        f"level 3 (drive PD), {controller}, delay {1e3 * delay:g} ms", predictor,
    )
    m = result.metrics
    return {
        "delay_ms": round(1e3 * delay, 6), "controller": controller, "compensate": bool(compensate),
        "whole_ticks": whole, "substeps": fraction,
        **{k: m[k] for k in ("max_tip_error_mm", "tip_mse_mm2", "peak_force_N", "saturated_ticks", "diverged")},
    }


def breaks_at(runs: list[dict], threshold_mm: float = BREAK_MM) -> float | None:
    """The smallest delay [ms] of ``runs`` whose max tip error is ≥ ``threshold_mm`` (or diverged)."""
    failed = [
        run["delay_ms"] for run in runs
        if run["diverged"] or not math.isfinite(run["max_tip_error_mm"]) or run["max_tip_error_mm"] >= threshold_mm
    ]
    return min(failed) if failed else None


def delay_sweep(
    config: Config, trajectory: Trajectory, curves, delays_ms, executor: str | None = None,
    jobs: int | None = None, progress: bool | None = None, law_configs: dict | None = None,
) -> dict:
    """Every ``(controller, compensate)`` of ``curves`` at every delay of ``delays_ms``.

    ``law_configs``: a configuration per controller (each law's own, as
    ``load_config(law=…)`` gives it); a controller not in it runs on ``config``.
    The plant is ``config``'s whatever model a law's configuration holds (a law may tune
    its model, ``docs/tuning.md``; the machine stays the configured one).

    Returns
    -------
    dict
        ``{"delays_ms": [...], "curves": [{"controller", "compensate",
        "runs": [...], "breaks_at_ms"}, ...]}``.
    """
    delays = [float(d) for d in delays_ms]
    configs = law_configs or {}
    tasks = [(configs.get(c, config), trajectory, c, 1e-3 * d, bool(comp), config.plant)
             for c, comp in curves for d in delays]
    with open_executor(executor, jobs) as pool:
        runs = run_all(pool, delay_run, tasks, label="delay sweep", progress=progress)
    out = []
    for i, (controller, compensate) in enumerate(curves):
        chunk = runs[i * len(delays) : (i + 1) * len(delays)]
        out.append({"controller": controller, "compensate": bool(compensate), "runs": chunk,
                    "breaks_at_ms": breaks_at(chunk)})
    return {"delays_ms": delays, "curves": out, "threshold_mm": BREAK_MM}


def delay_grid(stop_ms: float, step_ms: float) -> list[float]:
    """``0, step, …, stop`` [ms] (round-off removed)."""
    count = int(math.floor(stop_ms / step_ms + 1e-9)) + 1
    return [float(v) for v in np.round(step_ms * np.arange(count), 6)]
