"""The multirate Kalman estimator: encoder and accelerometer at 1 kHz, a slow,
delayed camera fused exactly at its capture tick.

* :mod:`.model` — the filter's discrete model (Eq. 4–5 with a first-order
  hold on the applied force) and noise covariances (Table 2);
* :mod:`.kalman` — predict and scalar-update steps with innovation gating;
* :mod:`.multirate` — the estimator the daemon and level 3 run: tick
  sequencing, delayed camera frames, prediction over the loop delay.
"""

from rasidctl.estimator.model import FilterModel, filter_model
from rasidctl.estimator.multirate import CameraOutcome, MultirateEstimator

__all__ = ["CameraOutcome", "FilterModel", "MultirateEstimator", "filter_model"]


def build_estimator(config, plant=None) -> MultirateEstimator:
    """The estimator for a configuration (its nominal plant unless ``plant``; the accelerometer's
    low-pass ``drive.accel_lag`` as a state when it is set)."""
    est = config.estimator
    dt = config.rates.control_period
    model = filter_model(config.plant if plant is None else plant, dt, est, config.drive.accel_lag)
    return MultirateEstimator(
        model,
        camera_period=config.rates.control_hz / est.camera_hz,
        camera_delay=int(round(est.camera_delay / dt)),
        window=est.window,
        gate_sigma=est.gate_sigma,
        accel_range=est.accel_range,
    )


__all__.append("build_estimator")
