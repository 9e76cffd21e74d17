"""The pendulum model of the flexible beam (paper Eq. 1–5) and its analysis.

A base mass ``m1`` moves horizontally under the motor force ``F``; a beam of
length ``L`` carries the lumped beam + tip mass ``m2`` (centre of mass at
``r`` from the joint, moment of inertia ``I`` about it) and bends at a
torsional spring ``k`` with damping ``b`` at the joint::

    m1 ẍ1 = F − f                       (1)
    m2 ẍcg = f                          (2)
    I θ̈ = f r − k θ − b θ̇               (3)

With small angles, ``x2 = x1 + L θ`` (tip) and ``xcg = x1 + r θ``, and the
state ``X = [x1, x2, ẋ1, ẋ2]ᵀ`` (m, m, m/s, m/s)::

    Ẋ = A X + B F                       (4)
    y = C X + D F                       (5)

with ``A``, ``B`` exactly as printed in the paper::

    A = [[0, 0, 1, 0], [0, 0, 0, 1], [ak, −ak, ab, −ab], [−ck, ck, −cb, cb]]
    B = [0, 0, d, e]ᵀ
    a = m2 r / δ,  c = (m1 L + m2 (L − r)) / δ,
    d = −L (I + m2 r²) / δ,  e = L (m2 r (L − r) − I) / δ,
    δ = −m1 L (I + m2 r²) − m2 I L.

The outputs are the encoder ``x1`` [m], the tip accelerometer ``ẍ2``
[m/s²] (the fourth row of ``A`` plus the feedthrough ``e F``) and the camera
``x2`` [m].

One departure from the printed Eq. 5: its third row, ``[0 0 1 0]``, selects
``ẋ1``, while the text says the camera measures the tip position; the
camera row here is ``[0 1 0 0]`` (``x2``), as the camera actually sees it
(and as the multirate filter fuses it, :mod:`rasidctl.estimator.model`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from rasidctl.config import PlantParams

#: Number of states and indices into ``X = [x1, x2, ẋ1, ẋ2]``.
N_STATES = 4
X1, X2, V1, V2 = range(N_STATES)
#: Output indices of ``y = [encoder, accelerometer, camera]``.
Y_ENCODER, Y_ACCEL, Y_CAMERA = range(3)


@dataclass(frozen=True)
class Coefficients:
    """The lumped coefficients of Eq. 4 (SI units; δ in kg² m³)."""

    a: float
    c: float
    d: float
    e: float
    delta: float


def coefficients(p: PlantParams) -> Coefficients:
    """Compute δ, a, c, d, e exactly as printed under Eq. 5."""
    delta = -p.m1 * p.L * (p.I + p.m2 * p.r**2) - p.m2 * p.I * p.L
    return Coefficients(
        a=p.m2 * p.r / delta,
        c=(p.m1 * p.L + p.m2 * (p.L - p.r)) / delta,
        d=-p.L * (p.I + p.m2 * p.r**2) / delta,
        e=p.L * (p.m2 * p.r * (p.L - p.r) - p.I) / delta,
        delta=delta,
    )


@dataclass(frozen=True)
class StateSpace:
    """A continuous-time linear model ``Ẋ = A X + B F``, ``y = C X + D F``."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray


def pendulum_state_space(p: PlantParams) -> StateSpace:
    """Build Eq. 4–5 for parameters ``p``.

    Returns
    -------
    StateSpace
        ``A`` (4×4), ``B`` (4×1), ``C`` (3×4), ``D`` (3×1); outputs are
        encoder ``x1`` [m], tip acceleration ``ẍ2`` [m/s²], camera ``x2`` [m].
    """
    co = coefficients(p)
    ak, ab, ck, cb = co.a * p.k, co.a * p.b, co.c * p.k, co.c * p.b
    A = np.array(
        [
            [0.0, 0.0, 1.0, 0.0],
            [0.0, 0.0, 0.0, 1.0],
            [ak, -ak, ab, -ab],
            [-ck, ck, -cb, cb],
        ]
    )
    B = np.array([[0.0], [0.0], [co.d], [co.e]])
    C = np.array([[1.0, 0.0, 0.0, 0.0], A[3], [0.0, 1.0, 0.0, 0.0]])
    D = np.array([[0.0], [co.e], [0.0]])
    return StateSpace(A=A, B=B, C=C, D=D)


def transmission_zeros(A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray) -> np.ndarray:
    """Finite invariant zeros of a square system from its Rosenbrock pencil.

    The zeros are the finite generalised eigenvalues ``s`` of
    ``[[A, B], [C, D]] v = s [[I, 0], [0, 0]] v``.  This avoids forming the
    transfer-function numerator, whose leading coefficients are round-off
    (the ``s³`` term of ``x2/F`` is exactly zero in theory).
    """
    n = A.shape[0]
    m = B.shape[1]
    pencil_a = np.block([[A, B], [C, D]])
    pencil_b = np.block([[np.eye(n), np.zeros((n, m))], [np.zeros((C.shape[0], n + m))]])
    eig = scipy.linalg.eigvals(pencil_a, pencil_b)
    finite = eig[np.isfinite(eig)]
    # Generalised eigenvalues at infinity can surface as huge finite numbers.
    scale = max(1.0, np.abs(A).max())
    return np.sort_complex(finite[np.abs(finite) < 1e8 * scale])


@dataclass(frozen=True)
class ModelAnalysis:
    """Facts about the pendulum model that the paper discusses.

    Attributes
    ----------
    poles : ndarray of complex
        Eigenvalues of ``A`` [rad/s]: a rigid-body pair at 0 and the beam mode.
    tip_zeros : ndarray of complex
        Zeros of the force → tip position ``x2/F`` transfer function [rad/s].
    minimum_phase : bool
        All tip zeros strictly in the left half plane.
    mode_frequency_hz, mode_damping : float
        Natural frequency [Hz] and damping ratio of the beam mode (base free).
    clamped_frequency_hz : float
        Natural frequency with the base held still, ``√(k / (I + m2 r²)) / 2π``
        [Hz]; the paper reports 23 Hz measured for this configuration.
    """

    poles: np.ndarray
    tip_zeros: np.ndarray
    minimum_phase: bool
    mode_frequency_hz: float
    mode_damping: float
    clamped_frequency_hz: float


def clamped_inertia(p: PlantParams) -> float:
    """The beam's inertia about the joint with the base held [kg m²]: ``I + m2 r²``; the clamped
    frequency is ``√(k / (I + m2 r²))`` [rad/s] (:func:`analyse`)."""
    return p.I + p.m2 * p.r**2


def analyse(p: PlantParams) -> ModelAnalysis:
    """Poles, tip zeros, minimum-phase verdict and mode frequencies.

    The tip zeros are also available in closed form: the numerator of
    ``x2/F`` is ``e s² − b (a e + c d) s − k (a e + c d)``, so the zeros are
    minimum phase exactly when ``e`` and ``−(a e + c d)`` have the same sign
    (for Table 1: ``e > 0``, i.e. ``I > m2 r (L − r)``).
    """
    ss = pendulum_state_space(p)
    poles = np.linalg.eigvals(ss.A)
    # The rigid-body mode is an exact double eigenvalue at 0 with a Jordan
    # block (A [1, 1, 0, 0]ᵀ = 0); eigvals resolves it only to about
    # ±√(machine ε)·‖A‖, so snap that pair to the exact 0.
    rigid_tolerance = 1e-6 * max(1.0, float(np.abs(poles).max()))
    poles = np.sort_complex(np.where(np.abs(poles) < rigid_tolerance, 0.0, poles))
    tip_zeros = transmission_zeros(ss.A, ss.B, ss.C[Y_CAMERA : Y_CAMERA + 1], ss.D[Y_CAMERA : Y_CAMERA + 1])
    oscillatory = poles[poles != 0.0]
    if oscillatory.size:
        wn = float(np.abs(oscillatory).max())
        zeta = float(-oscillatory[np.argmax(np.abs(oscillatory))].real / wn)
    else:  # pragma: no cover - a positive stiffness always gives a mode
        wn, zeta = 0.0, 0.0
    clamped = float(np.sqrt(p.k / clamped_inertia(p)))
    return ModelAnalysis(
        poles=poles,
        tip_zeros=tip_zeros,
        minimum_phase=bool(np.all(tip_zeros.real < 0.0)),
        mode_frequency_hz=wn / (2.0 * np.pi),
        mode_damping=zeta,
        clamped_frequency_hz=clamped / (2.0 * np.pi),
    )
