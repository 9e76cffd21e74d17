"""Synthetic identification experiments: the tick model of a known plant, with the sensors' errors.

Fast (no emulator): the fit's convergence over Table 3's ranges is tested on
these; the emulator's experiments are in tests/hil/test_hil_identify.py.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from rasidctl.config import PlantParams, load_config
from rasidctl.identify.data import Experiment
from rasidctl.identify.excitation import ExcitationSpec, design_excitation, drive_loop_of
from rasidctl.identify.tick_model import TickModel

TABLE1 = load_config(None).plant


def synthetic_experiment(plant: PlantParams, seed: int = 1, noise: bool = True, targets=None,
                         camera_every: int = 33, periods: int = 3) -> Experiment:
    """The experiment the drive would record for ``plant`` (encoder quantised to 1 µm,
    accelerometer noise 0.049 m/s², force ±0.5 N, camera noise 45 µm every ``camera_every`` ticks),
    on the excitation of ``periods`` periods (3: 7 s, enough for the tests' tolerances)."""
    config = load_config(None)
    drive = drive_loop_of(config)
    if targets is None:
        excitation = design_excitation(config, ExcitationSpec(seed=seed, periods=periods))
        x = excitation.trajectory.segments.p0
        targets = np.append(x[1:], 0.0)
    targets = np.round(np.asarray(targets) / 1e-6) * 1e-6
    model = TickModel(plant, drive)
    pred = model.simulate(targets, 0.0, np.zeros(5))
    rng = np.random.default_rng(seed + 100)
    n = targets.size
    scale = 1.0 if noise else 0.0
    encoder = np.round(pred.base / 1e-6) * 1e-6 if noise else pred.base.copy()
    force = pred.force_first + scale * rng.normal(0, 0.5, n)
    accel = pred.state[:, :4] @ model.accel_row + model.accel_feedthrough * force + scale * rng.normal(0, 0.049, n)
    cam = np.arange(5, n, camera_every)
    return Experiment(source=f"synthetic seed {seed}", drive=drive, force_limit=100.0, encoder_resolution=1e-6,
                      first_tick=0, encoder=encoder, accel=accel, force=force,
                      force_mean=pred.force_mean + scale * rng.normal(0, 0.5, n), target=targets, target_before=0.0,
                      saturated=np.zeros(n, dtype=bool), camera_index=cam,
                      camera_tip=pred.tip[cam] + scale * rng.normal(0, 45e-6, cam.size))


def scaled(**factors) -> PlantParams:
    """Table 1 with each named parameter multiplied by its factor."""
    return dataclasses.replace(TABLE1, **{n: getattr(TABLE1, n) * f for n, f in factors.items()})
