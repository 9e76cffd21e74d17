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

#: The simulated accelerometer's lag [s] (:class:`rasidctl.sim.sensors.SensorModel` reads Eq. 5 as it
#: is, with no pole): what the offline simulations build their estimator with, whatever a
#: configuration's ``drive.accel_lag`` says of the real sensor (a pole the sensor lacks costs as
#: much as one the filter lacks, docs/estimator.md).
SIMULATED_ACCEL_LAG = 0.0


def build_estimator(config, plant=None, accel_lag: float | None = None) -> MultirateEstimator:
    """The estimator for a configuration (its nominal plant unless ``plant``; the accelerometer's
    low-pass ``drive.accel_lag`` as a state when it is set, or ``accel_lag`` [s] when given: the
    offline simulations give 0, since their simulated accelerometer has no pole,
    :data:`SIMULATED_ACCEL_LAG`)."""
    est = config.estimator
    dt = config.rates.control_period
    lag = config.drive.accel_lag if accel_lag is None else float(accel_lag)
    model = filter_model(config.plant if plant is None else plant, dt, est, lag)
    return MultirateEstimator(
        model,
        camera_period=config.rates.control_hz / est.camera_hz,
        camera_delay=int(round(est.camera_delay / dt)),
        window=est.window,
        gate_sigma=est.gate_sigma,
        accel_range=est.accel_range,
    )


__all__ += ["build_estimator", "SIMULATED_ACCEL_LAG"]
