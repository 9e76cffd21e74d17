"""The output-error fit of the pendulum model to an experiment.

The model (:class:`rasidctl.identify.tick_model.TickModel`) is driven by the
PD targets the drive applied, from rest at the first ENABLED tick, and
predicts four measured outputs; the fit minimises the weighted sum of
squares

.. math::  V(θ) = \\sum_{c} \\sum_{i} \\left(\\frac{y_c(i) − ŷ_c(i; θ)}{σ_c}\\right)^2

over ``c`` = encoder ``x1``, mean force over the tick, accelerometer
``ẍ2`` and camera ``x2`` (at the capture ticks), by
``scipy.optimize.least_squares`` (trust region reflective). The
accelerometer's force feedthrough ``e F`` of Eq. 5 uses the force the drive
reports for the sample instant (it carries the PD's derivative kicks of the
quantised encoder exactly; the model's own force would not).

Parameters ``θ``: ``log m1, log m2, log I, log k, log b`` (positive by
construction, steps relative), and four nuisance parameters that are not
the beam's: the accelerometer's bias [m/s²], the base's Coulomb and
viscous friction ``F_c tanh(ẋ1 / v_0) + c_v ẋ1`` [N, N s/m] (``ẋ1`` from
the encoder, :data:`COULOMB_SPEED` = ``v_0``), and the accelerometer's lag
``τ`` [s], ``0 … 1 ms``: its low-pass (an ADXL50 has a pole near 1 kHz,
``τ ≈ 1 / (2π f_c)`` = 0.16 ms) as the acceleration ``τ`` before the sample,
interpolated between ticks. Unmodelled, that lag alone biased ``I`` by −6 %
and ``k`` by −4 % (docs/identification.md §5): a phase lag at the beam mode
is what the beam's own parameters would otherwise have to explain. ``L`` and ``r`` are given
(:mod:`rasidctl.identify.identifiability`).

Procedure:

1. **start**: a grid over ``k`` and ``m2`` (factors 0.25 … 2 of the
   configuration's values, the others at theirs) picks the best start, so a
   beam whose mode is far from the nominal one does not leave the fit in a
   local minimum of the resonance's phase;
2. **fit** with ``σ_c`` from the sensors' resolution and noise, then
   **refit** with ``σ_c`` = each channel's residual RMS of the first fit
   (each output then weighs by its own information), samples beyond
   :data:`OUTLIER_SIGMAS` ``σ_c`` left out;
3. **standard errors** from the Jacobian at the optimum,
   ``cov(θ) = s² (JᵀJ)⁻¹`` with ``s²`` the weighted residual variance,
   mapped to the parameters by the delta method (``σ_p = p σ_log p``). They
   assume white residuals: docs/identification.md §5 compares them with the
   spread over repeated experiments.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import scipy.optimize

from rasidctl.config import PlantParams
from rasidctl.config.schema import MAX_ACCEL_LAG as DRIVE_MAX_ACCEL_LAG
from rasidctl.identify.data import Experiment
from rasidctl.identify.errors import IdentifyError
from rasidctl.identify.identifiability import IDENTIFIED, combinations_of
from rasidctl.identify.tick_model import TickModel

#: Output channels, in the order of the residual vector.
CHANNELS = ("encoder", "force", "accel", "camera")
#: Nuisance parameters, after the five of :data:`IDENTIFIED`.
NUISANCE = ("accel_bias", "coulomb", "viscous", "accel_lag")
#: Largest accelerometer lag the fit considers [s] (one tick; what ``drive.accel_lag`` accepts).
MAX_ACCEL_LAG = DRIVE_MAX_ACCEL_LAG
#: The Coulomb friction's smoothing speed ``v_0`` [m/s].
COULOMB_SPEED = 2e-3
#: Residuals beyond this many σ are left out of the refit.
OUTLIER_SIGMAS = 6.0
#: Grid of the start (factors of the configuration's k and m2).
START_FACTORS_K = np.geomspace(0.25, 2.0, 13)
START_FACTORS_M2 = np.geomspace(0.25, 2.0, 7)
#: Fewest ticks and camera frames a fit accepts ...
MIN_TICKS = 2000
MIN_CAMERA_FRAMES = 20
#: ... and a held-out check.
MIN_HELD_OUT_TICKS = 1000
MIN_HELD_OUT_CAMERA_FRAMES = 10
#: Largest share of ticks at the force clamp (the model is linear without it).
MAX_SATURATED_SHARE = 0.001
#: Largest share of SENSOR frames missing inside the experiment.
MAX_LOST_SHARE = 0.01
#: A parameter whose relative standard error exceeds this is "not determined".
MAX_RELATIVE_STDERR = 0.05
#: Fewest held-out fit percent of the accelerometer and the camera.
MIN_FIT_PERCENT = 50.0
#: A parameter is sought within this factor of its configured value either way (log bound ±ln 100).
MAX_FACTOR = 100.0
#: Most model evaluations of one least-squares pass (a healthy fit takes about 100: 10 Jacobians).
MAX_EVALUATIONS = 250
#: Longest stretch fitted [ticks] (60 s at 1 kHz; a longer recording is fitted on its first 60 s).
MAX_FIT_TICKS = 60_000
#: Below this held-out accelerometer fit the report warns that the model misses part of the machine.
WARN_FIT_PERCENT = 95.0
#: Ticks of the encoder's velocity estimate for the friction (either side).
VELOCITY_HALF_WIDTH = 5


@dataclass
class FitResult:
    """What the fit found.

    Attributes
    ----------
    plant : PlantParams
        The identified parameters (``L``, ``r`` as given).
    stderr : dict
        One standard error per identified and nuisance parameter (same units).
    nuisance : dict
        ``accel_bias`` [m/s²], ``coulomb`` [N], ``viscous`` [N s/m], ``accel_lag`` [s].
    sigma : dict
        Each channel's residual RMS on the fitted experiment (SI units).
    correlation : ndarray
        Correlation of the estimates (identified, then nuisance).
    cost_start, cost : float
        ``V/2`` at the grid's best start and at the optimum.
    evaluations : int
    start : dict
        The start's factors of ``k`` and ``m2``.
    outliers : int
        Samples left out of the refit.
    """

    plant: PlantParams
    stderr: dict
    nuisance: dict
    sigma: dict
    correlation: np.ndarray
    cost_start: float
    cost: float
    evaluations: int
    start: dict
    outliers: int

    @property
    def combinations(self) -> dict:
        return combinations_of(self.plant)

    def relative_stderr(self) -> dict:
        return {name: self.stderr[name] / max(abs(getattr(self.plant, name)), 1e-300) for name in IDENTIFIED}


def check_experiment(exp: Experiment, min_ticks: int = MIN_TICKS, min_camera: int = MIN_CAMERA_FRAMES) -> None:
    """Refuse an experiment too short, saturated, with lost frames or without camera frames
    (:class:`IdentifyError`): the fit's experiment, and (with smaller minimums) the held-out one."""
    if len(exp) < min_ticks:
        raise IdentifyError(f"{exp.source}: the experiment is too short: {len(exp)} ticks "
                            f"({exp.duration:.2f} s); at least {min_ticks} are needed")
    share = float(np.mean(exp.saturated))
    if share > MAX_SATURATED_SHARE:
        raise IdentifyError(f"{exp.source}: the force was at the amplifier's clamp in {100 * share:.2f} % of the "
                            f"ticks (at most {100 * MAX_SATURATED_SHARE:g} %): the model has no clamp; "
                            "use a smaller --amplitude")
    if exp.lost_frames > MAX_LOST_SHARE * len(exp):
        raise IdentifyError(f"{exp.source}: {exp.lost_frames} of {len(exp)} SENSOR frames are missing from the "
                            f"recording (at most {100 * MAX_LOST_SHARE:g} %)")
    if exp.accel_clipped > MAX_SATURATED_SHARE * len(exp):
        raise IdentifyError(f"{exp.source}: the accelerometer was at its full scale in {exp.accel_clipped} of "
                            f"{len(exp)} ticks (at most {100 * MAX_SATURATED_SHARE:g} %): use a smaller --amplitude")
    if exp.camera_index.size < min_camera:
        raise IdentifyError(f"{exp.source}: {exp.camera_index.size} camera frames with a detection; at least "
                            f"{min_camera} are needed (the camera is the only measurement of the tip's "
                            "position)")
    for name, values in (("encoder", exp.encoder), ("force", exp.force_mean), ("target", exp.target)):
        good = values[np.isfinite(values)]
        if good.size == 0:
            raise IdentifyError(f"{exp.source}: no valid {name} sample")


def base_velocity(exp: Experiment) -> np.ndarray:
    """``ẋ1`` [m/s] from the encoder by a centred difference over ±:data:`VELOCITY_HALF_WIDTH` ticks."""
    x = exp.encoder.copy()
    bad = ~np.isfinite(x)
    if bad.any():
        idx = np.arange(x.size)
        x[bad] = np.interp(idx[bad], idx[~bad], x[~bad])
    h = VELOCITY_HALF_WIDTH
    padded = np.concatenate((np.full(h, x[0]), x, np.full(h, x[-1])))
    return (padded[2 * h:] - padded[:-2 * h]) / (2 * h * exp.drive.period)


class Residuals:
    """The weighted residual vector of an experiment as a function of ``θ``."""

    def __init__(self, exp: Experiment, geometry: PlantParams) -> None:
        self.exp = exp
        self.geometry = geometry
        x0 = float(exp.encoder[np.isfinite(exp.encoder)][0])
        self.z0 = np.array([x0, x0, 0.0, 0.0, x0])
        self.friction_sign = np.tanh(base_velocity(exp) / COULOMB_SPEED)
        force_now = exp.force.copy()
        force_now[~np.isfinite(force_now)] = 0.0
        self.force_now = force_now
        self.masks = {
            "encoder": np.isfinite(exp.encoder),
            "force": np.isfinite(exp.force_mean) & (np.arange(len(exp)) > 0),
            "accel": np.isfinite(exp.accel) & np.isfinite(exp.force),
            "camera": np.ones(exp.camera_index.size, dtype=bool),
        }
        self.measured = {"encoder": exp.encoder, "force": exp.force_mean, "accel": exp.accel,
                         "camera": exp.camera_tip}
        self.sigma = {"encoder": max(exp.encoder_resolution / math.sqrt(12.0), 1e-8), "force": 1.0,
                      "accel": 0.05, "camera": 5e-5}
        self.evaluations = 0

    def plant_of(self, theta: np.ndarray) -> PlantParams:
        values = {n: float(v) for n, v in zip(IDENTIFIED, np.exp(theta[:5]))}
        return dataclasses.replace(self.geometry, **values)

    def predict(self, theta: np.ndarray) -> dict:
        """The four outputs the model predicts for ``θ`` (full length; the camera at its capture ticks)."""
        self.evaluations += 1
        plant = self.plant_of(theta)
        bias, coulomb, viscous, lag = theta[5:9]
        model = TickModel(plant, self.exp.drive, viscous=float(viscous))
        disturbance = -coulomb * self.friction_sign
        pred = model.simulate(self.exp.target, self.exp.target_before, self.z0, disturbance)
        accel = (pred.state[:, :4] @ model.accel_row
                 + model.accel_feedthrough * (self.force_now + disturbance))
        share = float(np.clip(lag / self.exp.drive.period, 0.0, 1.0))
        if share:  # the sensor's low-pass as a lag: the acceleration ``lag`` seconds before the sample
            accel = (1.0 - share) * accel + share * np.concatenate((accel[:1], accel[:-1]))
        accel = accel + bias
        return {"encoder": pred.base, "force": pred.force_mean, "accel": accel,
                "camera": pred.tip[self.exp.camera_index]}

    def channel_residuals(self, theta: np.ndarray) -> dict:
        pred = self.predict(theta)
        return {c: (self.measured[c] - pred[c])[self.masks[c]] for c in CHANNELS}

    def __call__(self, theta: np.ndarray) -> np.ndarray:
        with np.errstate(all="ignore"):
            parts = self.channel_residuals(theta)
        out = np.concatenate([parts[c] / self.sigma[c] for c in CHANNELS])
        if not np.all(np.isfinite(out)):
            return np.full(out.size, 1e6)  # an unstable loop for these θ: far from any optimum
        return out


def theta_of(p: PlantParams, nuisance: dict | None = None) -> np.ndarray:
    """The fit's parameter vector ``θ`` of ``p`` and the nuisance values (0 where not given)."""
    nuisance = nuisance or {}
    return np.concatenate((np.log([getattr(p, n) for n in IDENTIFIED]), [nuisance.get(n, 0.0) for n in NUISANCE]))


def _start(residuals: Residuals, nominal: PlantParams) -> tuple[np.ndarray, dict, float]:
    best = None
    for fk in START_FACTORS_K:
        for fm in START_FACTORS_M2:
            p = dataclasses.replace(nominal, k=nominal.k * fk, m2=nominal.m2 * fm)
            theta = theta_of(p)
            cost = 0.5 * float(np.sum(residuals(theta) ** 2))
            if best is None or cost < best[2]:
                best = (theta, {"k": float(fk), "m2": float(fm)}, cost)
    return best


def fit(exp: Experiment, nominal: PlantParams) -> FitResult:
    """Fit the pendulum model to ``exp``, starting from ``nominal`` (its ``L``, ``r`` are kept).

    Raises
    ------
    IdentifyError
        The experiment is too short, saturated or without camera frames, the
        fit did not converge, or it does not determine a parameter to
        :data:`MAX_RELATIVE_STDERR`.
    """
    check_experiment(exp)
    residuals = Residuals(exp, nominal)
    theta0, start, cost_start = _start(residuals, nominal)
    around = theta_of(nominal)[:5]
    span = math.log(MAX_FACTOR)
    lower = np.concatenate((around - span, [-np.inf, 0.0, 0.0, 0.0]))
    upper = np.concatenate((around + span, [np.inf, np.inf, np.inf, MAX_ACCEL_LAG]))
    outliers = 0
    result = None
    for attempt in range(2):
        result = scipy.optimize.least_squares(residuals, theta0, bounds=(lower, upper), x_scale="jac",
                                              method="trf", max_nfev=MAX_EVALUATIONS)
        if result.status < 0:
            raise IdentifyError(f"{exp.source}: the fit did not converge ({result.message})")
        theta0 = result.x
        if attempt == 0:  # reweight by each channel's own residual RMS, leave out what is beyond 6 σ
            full = residuals.predict(result.x)
            for c in CHANNELS:
                mask = residuals.masks[c]
                error = np.abs(residuals.measured[c] - full[c])
                rms = float(np.sqrt(np.mean(error[mask] ** 2))) if mask.any() else residuals.sigma[c]
                residuals.sigma[c] = max(rms, 1e-12)
                wild = mask & (error > OUTLIER_SIGMAS * residuals.sigma[c])
                outliers += int(wild.sum())
                residuals.masks[c] = mask & ~wild
    theta = result.x
    J = result.jac
    dof = max(J.shape[0] - J.shape[1], 1)
    s2 = float(np.sum(result.fun ** 2)) / dof
    jtj = J.T @ J
    scale = np.sqrt(np.maximum(np.diag(jtj), 1e-300))
    cond = np.linalg.cond(jtj / np.outer(scale, scale))
    cov = s2 * np.linalg.pinv(jtj)
    err_theta = np.sqrt(np.maximum(np.diag(cov), 0.0))
    plant = residuals.plant_of(theta)
    values = [getattr(plant, n) for n in IDENTIFIED]
    stderr = {n: float(v * e) for n, v, e in zip(IDENTIFIED, values, err_theta[:5])}
    stderr.update({n: float(e) for n, e in zip(NUISANCE, err_theta[5:])})
    diag = np.sqrt(np.maximum(np.diag(cov), 1e-300))
    correlation = cov / np.outer(diag, diag)
    out = FitResult(plant=plant, stderr=stderr, nuisance={n: float(v) for n, v in zip(NUISANCE, theta[5:])},
                    sigma=dict(residuals.sigma), correlation=correlation, cost_start=cost_start,
                    cost=float(result.cost), evaluations=residuals.evaluations, start=start, outliers=outliers)
    loose = {n: r for n, r in out.relative_stderr().items() if not r <= MAX_RELATIVE_STDERR}
    if loose or not cond < 1e14:
        named = ", ".join(f"{n} ±{100 * r:.1f} %" for n, r in loose.items()) or f"condition {cond:.2g}"
        raise IdentifyError(f"{exp.source}: the experiment does not excite the beam enough to determine "
                            f"{named} (at most ±{100 * MAX_RELATIVE_STDERR:g} % wanted): record an "
                            "identification experiment ('rasidctl identify' without --from), or a longer one "
                            "(--periods)")
    at_bound = [n for n, v, lo, hi in zip(IDENTIFIED, theta[:5], lower, upper) if not lo + 1e-6 < v < hi - 1e-6]
    if at_bound:
        raise IdentifyError(f"{exp.source}: the fit ran to {MAX_FACTOR:g}x its configured value in "
                            f"{', '.join(at_bound)}: the data is not this model (or the configuration is far "
                            "off this machine)")
    if result.status == 0:
        raise IdentifyError(f"{exp.source}: the fit did not converge ({result.message})")
    return out


def check_held_out(percent: dict) -> None:
    """Refuse a model whose held-out accelerometer or camera fit (:func:`fit_percent`) is below
    :data:`MIN_FIT_PERCENT`, or missing (:class:`IdentifyError`)."""
    poor = {c: percent.get(c, float("nan")) for c in ("accel", "camera")
            if not percent.get(c, float("nan")) >= MIN_FIT_PERCENT}
    if poor:
        raise IdentifyError("the identified model explains the held-out experiment badly ("
                            + ", ".join(f"{c} {v:.1f} %" for c, v in poor.items())
                            + f"; at least {MIN_FIT_PERCENT:g} % wanted): the beam is not this model, or the "
                            "experiments differ (another load, a loose tip)")


def fit_percent(exp: Experiment, plant: PlantParams, nuisance: dict | None = None, start: int = 0) -> dict:
    """NRMSE fit per output of ``plant`` simulated on ``exp`` (no refit):
    ``100 (1 − ‖y − ŷ‖ / ‖y − ȳ‖)`` [%] (100: exact; 0: no better than the mean),
    over the ticks from ``start`` on (the simulation always starts at tick 0, from rest)."""
    residuals = Residuals(exp, plant)
    for c in CHANNELS:
        residuals.masks[c] &= (exp.camera_index if c == "camera" else np.arange(len(exp))) >= start
    pred = residuals.predict(theta_of(plant, nuisance))
    out = {}
    for c in CHANNELS:
        mask = residuals.masks[c]
        y = residuals.measured[c][mask]
        if y.size < 2:
            continue
        spread = float(np.linalg.norm(y - y.mean()))
        out[c] = 100.0 * (1.0 - float(np.linalg.norm(y - pred[c][mask])) / spread) if spread > 0 else float("nan")
    return out
