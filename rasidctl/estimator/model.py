"""The estimator's discrete model and noise covariances.

Between two sensor samples the force applied by the drive is taken to vary
linearly from ``F(k)`` to ``F(k+1)`` (both reported by the drive in its
SENSOR frames), which is exact for the paper's interpolating PD loop and a
close approximation for the drive's 10 kHz PD.  Then (see
:mod:`rasidctl.method.design` for Γ1, Γ2)::

    X(k+1) = Φ X(k) + (Γ1 − Γ2) F(k) + Γ2 F(k+1) + w(k)

Measurements at tick ``k`` (Eq. 5)::

    encoder        y_e = x1                     variance R_e  [m²]
    accelerometer  y_a = A[3] X + e F(k)        variance R_a  [(m/s²)²]
    camera         y_c = x2  (at its capture tick)  variance R_c  [m²]

Process noise: a force disturbance of standard deviation σ_w held over the
tick, ``Q = Γ1 σ_w² Γ1ᵀ`` — the form of the paper's "(0.01) B Bᵀ (0.01)"
(Table 2). The paper's σ_w is 0.01 N; the default here is
``estimator.input_noise`` = 2 N, because with 0.01 N the filter on the
drive's PD loop disbelieves its encoder and loses the state once the tip is
heavier than modelled (docs/estimator.md, "Tuning the covariances").

The disturbance state (``estimator.disturbance_noise`` σ_d > 0)
----------------------------------------------------------------
A real base feels forces the drive does not report: friction, cogging, a
force-constant error — all acting where the motor's force acts. The filter
then carries a fifth state, the force ``d`` [N] added to the reported one,
a random walk of intensity σ_d [N/√s] (its increment over a tick has
variance ``σ_d² T``)::

    [X; d](k+1) = [Φ Γ1; 0 1] [X; d](k) + [(Γ1 − Γ2); 0] F(k) + [Γ2; 0] F(k+1) + w
    y_a = A[3] X + e (F(k) + d),        Q = blockdiag(Γ1 σ_w² Γ1ᵀ, σ_d² T)

(``d`` held over the tick, as the input-noise force is). With σ_d = 0 the
filter is the 4-state one above, unchanged.

The accelerometer's low-pass (``drive.accel_lag`` τ > 0)
--------------------------------------------------------
A real accelerometer reads the tip's acceleration through its own pole (an
ADXL50's near 1 kHz: τ = 1/(2π f_c) = 0.16 ms). Eq. 5 read as it is takes
the reading for the acceleration of the sample instant; through the pole the
filter then sees a phase lag at every frequency the loop acts at, and on the
realistic emulated drive that alone cost the default ``vsc`` its margin to a
base mass 6 % off (docs/commissioning.md). With τ > 0 the reading ``y_a`` is
a last state, the acceleration of Eq. 5 through the pole::

    ẏ_a = (A[3] X + e (F + d) − y_a) / τ,     y_a measured (variance R_a)

discretised with the rest (the force linear over the tick, ``d`` held): the
force's feedthrough goes through the pole too, the force the model is driven
with (the tick's mean on the drive's path), not the sample instant's. States:
``X``, then ``d`` (σ_d > 0), then ``y_a``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rasidctl.config import EstimatorParams, PlantParams
from rasidctl.method.design import foh_blocks
from rasidctl.method.model import coefficients, pendulum_state_space


@dataclass(frozen=True)
class FilterModel:
    """Discrete model used by the Kalman filter (SI units, period ``dt``).

    Attributes
    ----------
    phi : ndarray (n, n)
        State transition ``Φ = e^{A dt}`` (with the disturbance state: ``[Φ Γ1; 0 1]``).
    g0, g1 : ndarray (n,)
        Input columns for ``F(k)`` and ``F(k+1)``.
    h_accel : ndarray (n,)
        Accelerometer row ``A[3]`` (and ``e`` for the disturbance); ``d_accel``
        the feedthrough ``e`` of the reported force.
    q : ndarray (n, n)
        Process noise covariance per tick.
    r_encoder, r_accel, r_camera : float
        Measurement variances.
    disturbance_variance : float
        Initial variance of the disturbance state [N²] (0: no such state).
    accel_state : bool
        The accelerometer's reading is the last state (``drive.accel_lag`` > 0).
    disturbance_state : bool
        The disturbance force ``d`` is state 4 (``estimator.disturbance_noise`` > 0).
    """

    phi: np.ndarray
    g0: np.ndarray
    g1: np.ndarray
    h_accel: np.ndarray
    d_accel: float
    q: np.ndarray
    r_encoder: float
    r_accel: float
    r_camera: float
    dt: float
    disturbance_variance: float = 0.0
    accel_state: bool = False
    disturbance_state: bool = False

    @property
    def n(self) -> int:
        """Number of states: 4, one more with the disturbance force, one more with the accelerometer's."""
        return self.phi.shape[0]

    @property
    def has_disturbance(self) -> bool:
        """The disturbance force ``d`` is state 4."""
        return self.disturbance_state


def filter_model(plant: PlantParams, dt: float, estimator: EstimatorParams, accel_lag: float = 0.0) -> FilterModel:
    """Build the filter model for plant parameters ``plant`` at period ``dt`` [s]; ``accel_lag``
    τ [s] > 0 adds the accelerometer's low-pass as a last state (module docstring)."""
    ss = pendulum_state_space(plant)
    n = 4
    sigma = estimator.input_noise
    r_e, r_a, r_c = estimator.measurement_variances
    e = coefficients(plant).e
    sigma_d = estimator.disturbance_noise
    if accel_lag > 0.0:
        return _with_accel_state(ss, e, dt, estimator, accel_lag)
    phi, gamma1, gamma2 = foh_blocks(ss.A, ss.B[:, :1], dt)  # the force input alone
    gamma1, gamma2 = gamma1[:, 0], gamma2[:, 0]
    g0, g1, h_accel = gamma1 - gamma2, gamma2, ss.A[3].copy()
    q = np.outer(gamma1, gamma1) * sigma**2
    if sigma_d > 0.0:  # the disturbance force d, a fifth state (module docstring)
        phi = np.block([[phi, gamma1[:, None]], [np.zeros((1, n)), np.ones((1, 1))]])
        g0, g1, h_accel = np.append(g0, 0.0), np.append(g1, 0.0), np.append(h_accel, e)
        q = np.block([[q, np.zeros((n, 1))], [np.zeros((1, n)), np.full((1, 1), sigma_d**2 * dt)]])
    return FilterModel(
        phi=phi,
        g0=g0,
        g1=g1,
        h_accel=h_accel,
        d_accel=e,
        q=q,
        r_encoder=r_e,
        r_accel=r_a,
        r_camera=r_c,
        dt=dt,
        disturbance_variance=estimator.disturbance_initial**2 if sigma_d > 0.0 else 0.0,
        disturbance_state=sigma_d > 0.0,
    )


def _with_accel_state(ss, e: float, dt: float, estimator: EstimatorParams, tau: float) -> FilterModel:
    """The model with the accelerometer's reading as a last state ``y_a`` (module docstring):
    ``[X, (d,) y_a]``, one continuous system discretised by :func:`foh_blocks`."""
    has_d = estimator.disturbance_noise > 0.0
    n = 4 + has_d + 1
    a, b = ss.A, ss.B[:, 0]
    A = np.zeros((n, n))
    B = np.zeros((n, 1))
    A[:4, :4], B[:4, 0] = a, b
    A[-1, :4], A[-1, -1], B[-1, 0] = a[3] / tau, -1.0 / tau, e / tau  # ẏ_a = (A[3] X + e F − y_a) / τ
    if has_d:  # d acts where F acts, and is held
        A[:4, 4], A[-1, 4] = b, e / tau
    phi, gamma1, gamma2 = foh_blocks(A, B, dt)
    gamma1, gamma2 = gamma1[:, 0], gamma2[:, 0]
    q = np.outer(gamma1, gamma1) * estimator.input_noise**2
    if has_d:
        q[4, 4] += estimator.disturbance_noise**2 * dt
    h_accel = np.zeros(n)
    h_accel[-1] = 1.0
    r_e, r_a, r_c = estimator.measurement_variances
    return FilterModel(phi=phi, g0=gamma1 - gamma2, g1=gamma2, h_accel=h_accel, d_accel=0.0, q=q,
                       r_encoder=r_e, r_accel=r_a, r_camera=r_c, dt=dt,
                       disturbance_variance=estimator.disturbance_initial**2 if has_d else 0.0,
                       accel_state=True, disturbance_state=has_d)
