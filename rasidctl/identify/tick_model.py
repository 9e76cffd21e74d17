"""The pendulum model under the drive's PD loop, simulated over a whole experiment.

What the drive does at every tick ``i`` (docs/protocol.md §9,
:mod:`rasidctl.method.drive_pd`): it samples the encoder ``x1(i)`` and the
accelerometer ``ẍ2(i)``, takes the PD target ``r(i)`` for the interval
``(i, i+1]``, interpolates from ``r(i−1)`` over ``N`` sub-steps and runs
its PD law at ``T / N``. With the pendulum model of Eq. 4 (and an optional
viscous friction ``c_v ẋ1`` and a force ``d(i)`` on the base the PD does
not command) one tick is the exact linear map

.. math::  z(i+1) = M\\,[z(i),\\ r(i−1),\\ r(i),\\ d(i)],
           \\qquad z = [x_1, x_2, ẋ_1, ẋ_2, x_{1,prev}]

and the sensors are (SI units)

* encoder ``x1(i)`` [m];
* ``force_mean(i+1)`` [N], the mean PD force over ``(i, i+1]``: the mean row
  of ``G`` (the drive's ``SENSOR.force_mean_mn`` of tick ``i+1``);
* accelerometer ``ẍ2(i) = A₄ x(i) + e (F₁(i) + d(i)) + bias`` [m/s²]
  (Eq. 5's second row, ``F₁`` the first sub-step's force, the one applied at
  the sample instant);
* camera ``x2(c)`` [m] at each capture tick ``c``.

:func:`simulate` runs a whole experiment at once: the map is diagonalised
(``M_z = V Λ V⁻¹``) and each mode is a first-order recursion run by
``scipy.signal.lfilter``: a 17 001-tick experiment in 2.5 ms against 47 ms
for the same recursion as a Python loop (``benchmarks/bench_identify.py``,
19×); a map whose eigenvectors are
ill-conditioned (``cond(V) > 10⁸``) falls back to the loop.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.signal

from rasidctl.config import PlantParams
from rasidctl.method.design import zoh
from rasidctl.method.drive_pd import lifted_tick
from rasidctl.method.model import StateSpace, pendulum_state_space

#: Largest eigenvector condition number the modal simulation accepts.
MAX_MODAL_CONDITION = 1e8


@dataclass(frozen=True)
class DriveLoop:
    """What the drive announces about its PD loop (HELLO_ACK).

    Attributes
    ----------
    kp : float
        Proportional gain [N/m].
    kd : float
        Derivative gain [N s/m] (continuous time; the drive uses ``kd / T_f``).
    period : float
        Tick period ``T`` [s].
    substeps : int
        PD sub-steps per tick ``N``.
    """

    kp: float
    kd: float
    period: float
    substeps: int


@dataclass(frozen=True)
class Prediction:
    """The model's outputs over an experiment (index = tick since its start).

    Attributes
    ----------
    state : ndarray, shape (n, 5)
        ``z(i) = [x1, x2, ẋ1, ẋ2, x1_prev]`` at each sample instant [m, m/s].
    force_first : ndarray, shape (n,)
        The PD force of the first sub-step of interval ``i`` [N] (``SENSOR.force_mn``).
    force_mean : ndarray, shape (n,)
        The mean PD force over ``(i−1, i]`` [N] (``SENSOR.force_mean_mn``;
        ``force_mean[0]`` is that of the interval before the experiment: the
        hold force, 0).
    accel : ndarray, shape (n,)
        The tip acceleration at each sample instant [m/s²], without bias.
    """

    state: np.ndarray
    force_first: np.ndarray
    force_mean: np.ndarray
    accel: np.ndarray

    @property
    def base(self) -> np.ndarray:
        return self.state[:, 0]

    @property
    def tip(self) -> np.ndarray:
        return self.state[:, 1]


class TickModel:
    """One tick of the drive's PD loop around the pendulum model, as a linear map.

    Parameters
    ----------
    plant : PlantParams
        The pendulum's parameters (Eq. 4).
    drive : DriveLoop
    viscous : float
        Viscous friction on the base [N s/m] (``F_friction = c_v ẋ1``), in ``A``.
    """

    def __init__(self, plant: PlantParams, drive: DriveLoop, viscous: float = 0.0) -> None:
        ss = pendulum_state_space(plant)
        A = ss.A.copy()
        if viscous:
            A = A - viscous * ss.B @ np.array([[0.0, 0.0, 1.0, 0.0]])
        fine = drive.period / drive.substeps
        phi, gamma = zoh(StateSpace(A=A, B=ss.B, C=ss.C, D=ss.D), fine)
        M, G = lifted_tick(phi, gamma, drive.kp, drive.kd / fine, drive.substeps, disturbance=True)
        #: z(i+1) = M [z(i), r(i−1), r(i), d(i)]  (5 × 8)
        self.M = M
        #: the PD force of each sub-step, G [z, r(i−1), r(i), d]  (N × 8; the d column is 0)
        self.G = G
        #: ẍ2 = accel_row · x + e (F + d)  (Eq. 5, second row)
        self.accel_row = A[3].copy()
        self.accel_feedthrough = float(ss.B[3, 0])

    @property
    def poles(self) -> np.ndarray:
        """Eigenvalues of the tick map of ``z`` (inside the unit circle: a stable loop)."""
        return np.linalg.eigvals(self.M[:, :5])

    def simulate(self, targets: np.ndarray, target_before: float, z0: np.ndarray,
                 disturbance: np.ndarray | None = None) -> Prediction:
        """Run the experiment: ``targets[i]`` is ``r(i)``, the PD target of interval ``(i, i+1]``.

        Parameters
        ----------
        targets : ndarray, shape (n,)
            [m].
        target_before : float
            ``r(−1)``, the target held before the first tick [m].
        z0 : ndarray, shape (5,)
            The state at tick 0.
        disturbance : ndarray, shape (n,), optional
            ``d(i)`` [N] (default 0).

        Returns
        -------
        Prediction
        """
        r = np.asarray(targets, dtype=float)
        n = r.size
        d = np.zeros(n) if disturbance is None else np.asarray(disturbance, dtype=float)
        inputs = np.column_stack((np.concatenate(([target_before], r[:-1])), r, d))  # (n, 3)
        Mz, Mu = self.M[:, :5], self.M[:, 5:]
        drive = inputs @ Mu.T  # (n, 5): z(i+1) = Mz z(i) + drive(i)
        states = run_linear(Mz, drive, np.asarray(z0, dtype=float))  # z(0..n-1)
        w = np.hstack((states, inputs))
        force_first = w @ self.G[0]
        force_mean = np.concatenate(([0.0], (w[:-1] @ self.G.mean(axis=0))))
        accel = states[:, :4] @ self.accel_row + self.accel_feedthrough * (force_first + d)
        return Prediction(state=states, force_first=force_first, force_mean=force_mean, accel=accel)


def run_linear(Mz: np.ndarray, drive: np.ndarray, z0: np.ndarray, modal: bool = True) -> np.ndarray:
    """``z(i+1) = Mz z(i) + drive(i)`` from ``z(0) = z0``: the states ``z(0) … z(n−1)``.

    Modal (``lfilter`` per eigenvalue) unless ``modal`` is false or the
    eigenvectors are ill-conditioned; then a plain loop (the same numbers to
    round-off, tested)."""
    n = drive.shape[0]
    values, vectors = np.linalg.eig(Mz)
    if modal and np.all(np.isfinite(values)) and np.linalg.cond(vectors) <= MAX_MODAL_CONDITION:
        inverse = np.linalg.inv(vectors)
        modal_drive = drive[:-1] @ inverse.T  # (n-1, 5), complex
        xi0 = inverse @ z0
        modal = np.empty((n, values.size), dtype=complex)
        modal[0] = xi0
        for j, lam in enumerate(values):
            if n > 1:
                modal[1:, j] = scipy.signal.lfilter([1.0], [1.0, -lam], modal_drive[:, j], zi=[lam * xi0[j]])[0]
        return (modal @ vectors.T).real
    states = np.empty((n, Mz.shape[0]))
    z = z0
    for i in range(n):
        states[i] = z
        z = Mz @ z + drive[i]
    return states
