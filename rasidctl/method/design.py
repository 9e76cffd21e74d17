"""Sliding-mode controller design: discretisation, regular form, surface, gains.

The procedure is the paper's ("Higher Level Control (VSC) Simulation"):

1. Discretise the model (Eq. 4) at the control period ``T`` — by first-order
   hold (the paper) or zero-order hold.
2. Transform to regular form (Eq. 6) with ``z = T_r X``, where
   ``T_r = [[I, −B1 B2⁻¹], [0, I]]`` (for one input this is the paper's
   matrix with last column ``[−b1/b4, −b2/b4, −b3/b4, 1]``), so that
   ``T_r Bd = [0, …, 0, B2]ᵀ``.
3. Design the reduced state feedback ``X2 = −S2⁻¹ S1 X1`` for the pair
   ``(A11, A12)`` by discrete LQR (cost ``Σ X1ᵀ Q X1 + X2ᵀ r X2``) or by pole
   placement, with ``S2 = I`` so ``S1`` is the gain; then ``Ŝ = [S1, I]`` and
   the surface in the original coordinates is ``S = Ŝ T_r`` (Eq. 7).
4. Switched gains from Eq. 12: ``γ = −S Ad / (S Bd)``; for ``S Bd > 0``
   ``α = γ − ε`` and ``β = γ + ε``, for ``S Bd < 0`` the other way round.
   With ``u = K E`` and ``K_i = α_i`` if ``σ e_i > 0`` else ``β_i``, the next
   surface value is ``σ(k+1) = S Bd Σ (K_i − γ_i) e_i``, which has the sign
   opposite to ``σ(k)`` and magnitude ``ε |S Bd| ‖E‖₁`` on the design model:
   the discrete reaching law; ``K = γ`` would be one-step deadbeat.

About the first-order hold: :func:`scipy.signal.cont2discrete` with
``method="foh"`` returns ``Ad = Φ = e^{AT}``, ``Bd = Γ1 + (Φ − I) Γ2``,
``Cd = C`` and ``Dd = D + C Γ2``, with ``Γ1 = ∫₀ᵀ e^{Aτ} dτ B`` and
``Γ2 = (1/T) ∫₀ᵀ e^{Aτ} (T − τ) dτ B``.  That is exact for an input ramped
linearly between samples, but its state is the shifted ``ξ(k) = x(k) − Γ2 u(k)``,
not ``x(k)``.  The paper designs on ``(Ad, Bd)`` as though the state were
``x``; so do we, since that is how the published gains were computed (the
reproduction in ``docs/results.md`` matches only with FOH).  ``Ad`` is the
same for both holds; only the input column differs (about 4 % in ``b4``).
"""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from rasidctl.config import Config
from yamlconf import shorten
from rasidctl.errors import DesignError
from rasidctl.method.model import ModelAnalysis, StateSpace, analyse, pendulum_state_space


#: Sliding eigenvalues closer than this to the unit circle count as marginal.
MARGINAL_TOLERANCE = 1e-9

#: What numerical failures of numpy, scipy and float arithmetic look like.
_NUMERICAL_FAILURES = (np.linalg.LinAlgError, ValueError, ArithmeticError)


@contextmanager
def _computable(what: str):
    """Run a design step so that a numerical failure is a :class:`DesignError`.

    Inside, numpy's floating-point warnings are off (an overflow gives inf
    or NaN, found by :func:`_require_finite`, instead of lines on stderr);
    ``LinAlgError``, ``OverflowError``, ``ZeroDivisionError``,
    ``FloatingPointError`` or a ``ValueError`` from scipy become one
    :class:`DesignError` line saying what could not be computed.
    """
    try:
        with np.errstate(all="ignore"):
            yield
    except DesignError:
        raise
    except _NUMERICAL_FAILURES as exc:
        detail = shorten(str(exc) or type(exc).__name__, 100)
        raise DesignError(f"{what} cannot be computed for these values ({type(exc).__name__}: {detail})") from None


def _require_finite(what: str, *arrays) -> None:
    """:class:`DesignError` if any element is inf or NaN (an overflow)."""
    if not all(np.all(np.isfinite(np.asarray(a, dtype=complex))) for a in arrays):
        raise DesignError(f"{what} overflows (inf or NaN) for these values; the design cannot be computed")


@dataclass(frozen=True)
class DiscreteModel:
    """A sampled model ``X(k+1) = Ad X(k) + Bd u(k)``, ``y = Cd X + Dd u``.

    Attributes
    ----------
    dt : float
        Sample period [s].
    method : str
        ``"foh"`` or ``"zoh"``.
    gamma2 : ndarray or None
        For FOH, ``Γ2`` (n×m): the discrete state is ``ξ = x − Γ2 u``.
    """

    Ad: np.ndarray
    Bd: np.ndarray
    Cd: np.ndarray
    Dd: np.ndarray
    dt: float
    method: str
    gamma2: np.ndarray | None = None


def discretise(ss: StateSpace, dt: float, method: str) -> DiscreteModel:
    """Sample ``ss`` at period ``dt`` [s] by ``"foh"`` or ``"zoh"``.

    The result is :func:`scipy.signal.cont2discrete`'s to the bit (tested):
    the same matrix exponential (:func:`scipy.linalg.expm` of the same block
    matrix) and the same arithmetic after it. FOH:
    ``Ad = Φ``, ``Bd = Γ1 − Γ2 + Φ Γ2``, ``Cd = C``, ``Dd = D + C Γ2``
    (:func:`foh_blocks`); ZOH: ``Ad = Φ``, ``Bd = Γ1``, ``Cd = C``, ``Dd = D``.
    It does not call ``cont2discrete`` because importing :mod:`scipy.signal`
    (which imports :mod:`scipy.stats`) was 0.6 s of the 1.7 s every daemon
    took to start (``benchmarks/bench_startup.py``, ``docs/decisions.md``).
    """
    if method not in ("foh", "zoh"):
        raise DesignError(f"unknown discretisation method {method!r}; expected foh or zoh")
    if not dt > 0.0:
        raise DesignError(f"sample period must be > 0 s, got {dt!r}")
    A, B, C, D = ss.A, ss.B, ss.C, ss.D
    if method == "foh":
        phi, gamma1, gamma2 = foh_blocks(A, B, dt)
        return DiscreteModel(Ad=phi, Bd=gamma1 - gamma2 + phi @ gamma2, Cd=C, Dd=D + C @ gamma2,
                             dt=dt, method=method, gamma2=gamma2)
    n, m = B.shape
    block = np.zeros((n + m, n + m))
    block[:n, :n] = A
    block[:n, n:] = B
    expm = scipy.linalg.expm(dt * block)[:n, :]
    return DiscreteModel(Ad=expm[:, :n], Bd=expm[:, n:], Cd=C, Dd=D, dt=dt, method=method)


def foh_blocks(A: np.ndarray, B: np.ndarray, dt: float) -> tuple:
    """``(Φ, Γ1, Γ2)`` of the first-order hold at period ``dt`` [s], from one matrix
    exponential (Van Loan)::

        expm([[A dt, B dt, 0], [0, 0, I], [0, 0, 0]]) = [[Φ, Γ1, Γ2], [0, I, I], [0, 0, I]]

    ``Φ = e^{A dt}``, ``Γ1 = ∫₀^dt e^{A s} ds B`` (the ZOH input matrix) and
    ``Γ2 = ∫₀^dt e^{A s} (dt − s)/dt ds B``: with ``F`` linear between ticks,
    ``x(k+1) = Φ x(k) + (Γ1 − Γ2) F(k) + Γ2 F(k+1)``. The design's ``Γ2``
    (the FOH state of :class:`DiscreteModel`) and the estimator's model
    (:func:`rasidctl.estimator.model.filter_model`) both come from here.
    """
    n, m = B.shape
    block = np.zeros((n + 2 * m, n + 2 * m))
    block[:n, :n] = A * dt
    block[:n, n : n + m] = B * dt
    block[n : n + m, n + m :] = np.eye(m)
    expm = scipy.linalg.expm(block)
    return expm[:n, :n], expm[:n, n : n + m], expm[:n, n + m :]


def zoh(ss: StateSpace, period: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold ``(Φ, Γ)`` of ``Ẋ = A X + B F`` at ``period`` [s] (one input)."""
    n = ss.A.shape[0]
    block = np.zeros((n + 1, n + 1))
    block[:n, :n] = ss.A * period
    block[:n, n] = ss.B[:, 0] * period
    expm = scipy.linalg.expm(block)
    return expm[:n, :n], expm[:n, n]


def regular_form_transform(Bd: np.ndarray) -> np.ndarray:
    """The regular-form transformation ``T_r`` with ``T_r Bd = [0; B2]`` (Eq. 6).

    Parameters
    ----------
    Bd : ndarray, shape (n, m)
        Input matrix; its last ``m`` rows ``B2`` must be invertible.

    Returns
    -------
    ndarray, shape (n, n)
        ``[[I, −B1 B2⁻¹], [0, I]]``.
    """
    Bd = np.atleast_2d(np.asarray(Bd, dtype=float))
    if Bd.shape[0] < Bd.shape[1]:
        Bd = Bd.T
    n, m = Bd.shape
    B1, B2 = Bd[: n - m], Bd[n - m :]
    if abs(np.linalg.det(B2)) <= 1e-300 or np.linalg.cond(B2) > 1e12:
        raise DesignError("the last rows of B are singular: no regular form with this state order")
    T = np.eye(n)
    T[: n - m, n - m :] = -B1 @ np.linalg.inv(B2)
    return T


@dataclass(frozen=True)
class SlidingSurface:
    """A sliding surface ``σ = S X`` designed in regular form.

    Attributes
    ----------
    S : ndarray, shape (m, n)
        Surface in the original coordinates, ``S = Ŝ T_r`` (Eq. 7).
    S_hat : ndarray, shape (m, n)
        Surface in regular-form coordinates, ``[S1, S2]`` with ``S2 = I``.
    T : ndarray, shape (n, n)
        Regular-form transformation.
    A11, A12 : ndarray
        Blocks of ``T_r Ad T_r⁻¹`` (Eq. 6).
    sliding_eigenvalues : ndarray of complex
        Eigenvalues of ``A11 − A12 S1``: the z-plane dynamics on the surface.
    how : str
        ``"lqr"`` or ``"poles"``.
    """

    S: np.ndarray
    S_hat: np.ndarray
    T: np.ndarray
    A11: np.ndarray
    A12: np.ndarray
    sliding_eigenvalues: np.ndarray
    how: str


def _reduced_pair(Ad: np.ndarray, Bd: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    Bd = np.asarray(Bd, dtype=float).reshape(Ad.shape[0], -1)
    T = regular_form_transform(Bd)
    m = Bd.shape[1]
    n = Ad.shape[0]
    Az = T @ Ad @ np.linalg.inv(T)
    return T, Az[: n - m, : n - m], Az[: n - m, n - m :], m


def _surface_from_gain(T, A11, A12, S1, how: str) -> SlidingSurface:
    m = A12.shape[1]
    S_hat = np.hstack([S1, np.eye(m)])
    eig = np.linalg.eigvals(A11 - A12 @ S1)
    # A weight that ignores a rigid-body direction leaves that mode at z = 1
    # up to round-off; such a surface never removes a position error.
    if np.any(np.abs(eig) >= 1.0 - MARGINAL_TOLERANCE):
        raise DesignError(
            "the sliding-mode dynamics A11 - A12 S1 are not asymptotically stable "
            f"(max |z| = {np.abs(eig).max():.6f}); weight the tip position in Q"
            if how == "lqr"
            else f"the sliding-mode dynamics are not asymptotically stable (max |z| = {np.abs(eig).max():.6f})"
        )
    return SlidingSurface(
        S=S_hat @ T, S_hat=S_hat, T=T, A11=A11, A12=A12,
        sliding_eigenvalues=np.sort_complex(eig), how=how,
    )


def lqr_surface(Ad: np.ndarray, Bd: np.ndarray, Q: np.ndarray, R: np.ndarray | float) -> SlidingSurface:
    """Sliding surface by discrete LQR on the reduced pair ``(A11, A12)``.

    Minimises ``J = Σ X1ᵀ Q X1 + X2ᵀ R X2`` for ``X1(k+1) = A11 X1 + A12 X2``
    (the paper's cost, with the reduced state ``X1`` and the "input" ``X2``)
    with ``S1 = (R + A12ᵀ P A12)⁻¹ A12ᵀ P A11`` from the discrete Riccati
    equation (:func:`scipy.linalg.solve_discrete_are`).

    Parameters
    ----------
    Ad, Bd : ndarray
        Discrete model (n×n, n×m).
    Q : ndarray, shape (n−m, n−m)
        Weight of the reduced state (the paper: ``diag[0, q_x2, q_v1]``).
    R : float or ndarray, shape (m, m)
        Weight of ``X2``.
    """
    T, A11, A12, m = _reduced_pair(Ad, Bd)
    Q = np.asarray(Q, dtype=float)
    R = np.atleast_2d(np.asarray(R, dtype=float)) * (np.eye(m) if np.ndim(R) == 0 else 1.0)
    if Q.shape != A11.shape:
        raise DesignError(f"Q must be {A11.shape[0]}x{A11.shape[0]} (order n-m), got {Q.shape}")
    try:
        P = scipy.linalg.solve_discrete_are(A11, A12, Q, R)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise DesignError(f"the Riccati equation of the surface design has no solution: {shorten(str(exc), 100)}") from None
    S1 = np.linalg.solve(R + A12.T @ P @ A12, A12.T @ P @ A11)
    return _surface_from_gain(T, A11, A12, S1, "lqr")


def pole_placement_surface(Ad: np.ndarray, Bd: np.ndarray, poles) -> SlidingSurface:
    """Sliding surface by placing the z-plane poles of ``A11 − A12 S1``.

    The paper's "future work": choose the sliding dynamics directly instead of
    through ``Q`` and ``r`` (:func:`scipy.signal.place_poles`).
    """
    T, A11, A12, _ = _reduced_pair(Ad, Bd)
    poles = np.asarray(poles, dtype=complex)
    if poles.shape != (A11.shape[0],):
        raise DesignError(f"need {A11.shape[0]} sliding poles, got {poles.size}")
    import scipy.signal  # here: the import takes 0.6 s, and only this option needs it (see discretise)

    try:
        result = scipy.signal.place_poles(A11, A12, poles)
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise DesignError(f"cannot place the sliding poles {shorten(str(poles.tolist()), 80)}: {shorten(str(exc), 100)}") from None
    return _surface_from_gain(T, A11, A12, np.real(result.gain_matrix), "poles")


@dataclass(frozen=True)
class SwitchingGains:
    """Switched feedback gains of Eq. 9 chosen by Eq. 12.

    All arrays have shape (m, n) for m inputs; ``SB`` has shape (m,).
    ``alpha`` applies where ``σ e_i > 0`` and ``beta`` where ``σ e_i < 0``.
    """

    gamma: np.ndarray
    alpha: np.ndarray
    beta: np.ndarray
    SB: np.ndarray
    eps: float


def switching_gains(S: np.ndarray, Ad: np.ndarray, Bd: np.ndarray, eps: float) -> SwitchingGains:
    """Eq. 12: ``γ_j = −S_j Ad / (S_j b_j)`` and ``α, β = γ ∓ ε sign(S_j b_j)``.

    For several inputs the paper's extension is used: one surface row ``S_j``
    per input and the input column ``b_j``.
    """
    S = np.atleast_2d(np.asarray(S, dtype=float))
    Bd = np.asarray(Bd, dtype=float).reshape(Ad.shape[0], -1)
    if S.shape != (Bd.shape[1], Ad.shape[0]):
        raise DesignError(f"S must be {Bd.shape[1]}x{Ad.shape[0]}, got {S.shape}")
    if not eps > 0.0:
        raise DesignError(f"eps must be > 0, got {eps!r}")
    SB = np.einsum("ji,ij->j", S, Bd)
    if np.any(np.abs(SB) < 1e-300):
        raise DesignError("S B = 0: the surface cannot be reached through this input")
    gamma = -(S @ Ad) / SB[:, None]
    margin = eps * np.sign(SB)[:, None]
    return SwitchingGains(gamma=gamma, alpha=gamma - margin, beta=gamma + margin, SB=SB, eps=float(eps))


@dataclass(frozen=True)
class VSCDesign:
    """Everything the single-input VSC law needs, plus how it was obtained.

    Attributes
    ----------
    S, alpha, beta, gamma : ndarray, shape (4,)
        Surface and switched gains for ``E = [e1, e2, ė1, ė2]`` (SI units:
        gains in N/m and N s/m).
    SB : float
        ``S Bd``.
    """

    discrete: DiscreteModel
    surface: SlidingSurface
    gains: SwitchingGains
    analysis: ModelAnalysis

    @property
    def S(self) -> np.ndarray:
        return self.surface.S[0]

    @property
    def alpha(self) -> np.ndarray:
        return self.gains.alpha[0]

    @property
    def beta(self) -> np.ndarray:
        return self.gains.beta[0]

    @property
    def gamma(self) -> np.ndarray:
        return self.gains.gamma[0]

    @property
    def SB(self) -> float:
        return float(self.gains.SB[0])


def design_vsc(config: Config) -> VSCDesign:
    """Run the whole design for a configuration (plant, rates, design).

    Raises
    ------
    DesignError
        If the design is impossible (no stabilising surface, ``S B = 0``, ...)
        or cannot be computed for these values (an overflow, a singular or
        non-converging linear-algebra step): one line, never a traceback.
    """
    with _computable("the sliding-mode design"):
        ss = pendulum_state_space(config.plant)
        _require_finite("the plant model (Eq. 4)", ss.A, ss.B)
        discrete = discretise(ss, config.rates.control_period, config.design.method)
        _require_finite("the discrete model", discrete.Ad, discrete.Bd)
        if config.design.surface == "lqr":
            surface = lqr_surface(discrete.Ad, discrete.Bd, config.design.q_matrix, config.design.r)
        else:
            surface = pole_placement_surface(discrete.Ad, discrete.Bd, config.design.sliding_poles)
        gains = switching_gains(surface.S, discrete.Ad, discrete.Bd, config.design.eps)
        _require_finite("the sliding surface and gains (Eq. 7, 12)", surface.S, gains.alpha, gains.beta)
        analysis = analyse(config.plant)
        _require_finite("the model analysis", analysis.poles, analysis.tip_zeros)
        return VSCDesign(discrete=discrete, surface=surface, gains=gains, analysis=analysis)


def lqr_gain(Ad: np.ndarray, Bd: np.ndarray, Q: np.ndarray, R: float) -> np.ndarray:
    """Full-state discrete LQR gain ``K`` (``u = −K X``) for the LQR baseline.

    Minimises ``Σ Xᵀ Q X + r u²`` (:func:`scipy.linalg.solve_discrete_are`).
    A numerical failure is a :class:`DesignError`, as in :func:`design_vsc`.
    """
    with _computable("the LQR gain"):
        Rm = np.atleast_2d(float(R))
        try:
            P = scipy.linalg.solve_discrete_are(Ad, Bd, np.asarray(Q, dtype=float), Rm)
        except (np.linalg.LinAlgError, ValueError) as exc:
            raise DesignError(f"the LQR Riccati equation has no solution: {shorten(str(exc), 100)}") from None
        K = np.linalg.solve(Rm + Bd.T @ P @ Bd, Bd.T @ P @ Ad)
        _require_finite("the LQR gain", K)
        if np.any(np.abs(np.linalg.eigvals(Ad - Bd @ K)) >= 1.0 - MARGINAL_TOLERANCE):
            raise DesignError("the LQR closed loop is not asymptotically stable; weight x2 in control.lqr_q")
        return K[0]
