"""Slow, independent integrators of the same Lagrange equations.

Used by the tests (integration error of :class:`sim_device.plant.Plant`
against a fine reference, momentum and energy balance) and by the
benchmark (a numpy baseline). They integrate the equations in the original
generalised coordinates ``(x1, theta)``, solving the 2 x 2 mass matrix at
every evaluation -- no centre-of-mass trick, no matrix exponential -- so an
algebra slip in one formulation shows up as a disagreement::

    [ M        m2 r c ] [x1''   ]   [ F + m2 r s theta'^2 ]
    [ m2 r c   J      ] [theta''] = [ -k theta - b theta' ]
"""

from __future__ import annotations

import math

from .plant import PlantParams

__all__ = ["lagrange_rhs", "rk4_step", "integrate_reference", "NumpyRK4Plant", "flex_rhs",
           "integrate_flex_reference"]


def lagrange_rhs(p: PlantParams, state: tuple, force: float,
                 small_angle: bool = False) -> tuple:
    """Time derivative of ``(x1, theta, v1, omega)`` from the Lagrange equations.

    Parameters
    ----------
    p : PlantParams
    state : (x1, theta, v1, omega)
        [m, rad, m/s, rad/s]
    force : float
        Motor force on the base [N].
    small_angle : bool
        Linearised equations (sin -> theta, cos -> 1, theta'^2 terms dropped).
    """
    x1, th, v1, om = state
    if small_angle:
        s, c, quad = th, 1.0, 0.0
    else:
        s, c, quad = math.sin(th), math.cos(th), om * om
    m11 = p.m1 + p.m2
    m12 = p.m2 * p.r * c
    m22 = p.I + p.m2 * p.r ** 2
    r1 = force + p.m2 * p.r * s * quad
    r2 = -p.k * th - p.b * om
    det = m11 * m22 - m12 * m12
    a1 = (m22 * r1 - m12 * r2) / det
    alpha = (m11 * r2 - m12 * r1) / det
    return (v1, om, a1, alpha)


def rk4_step(p: PlantParams, state: tuple, force: float, h: float,
             small_angle: bool = False) -> tuple:
    """One classical RK4 step of :func:`lagrange_rhs` with ``force`` held."""
    k1 = lagrange_rhs(p, state, force, small_angle)
    s2 = tuple(x + 0.5 * h * d for x, d in zip(state, k1))
    k2 = lagrange_rhs(p, s2, force, small_angle)
    s3 = tuple(x + 0.5 * h * d for x, d in zip(state, k2))
    k3 = lagrange_rhs(p, s3, force, small_angle)
    s4 = tuple(x + h * d for x, d in zip(state, k3))
    k4 = lagrange_rhs(p, s4, force, small_angle)
    return tuple(x + h / 6.0 * (a + 2 * b + 2 * c + d)
                 for x, a, b, c, d in zip(state, k1, k2, k3, k4))


def integrate_reference(p: PlantParams, state: tuple, forces, h_force: float,
                        n_fine: int, small_angle: bool = False) -> list[tuple]:
    """Integrate with a piecewise-constant force, ``n_fine`` RK4 steps per piece.

    Returns the state at the end of every piece (same length as ``forces``).
    """
    out = []
    h = h_force / n_fine
    for f in forces:
        for _ in range(n_fine):
            state = rk4_step(p, state, f, h, small_angle)
        out.append(state)
    return out


class NumpyRK4Plant:
    """Benchmark baseline: the same plant as a numpy 4-vector, RK4 per step.

    The straightforward way to write it: state as ``np.ndarray``, the mass
    matrix solved with ``np.linalg.solve`` at every derivative evaluation.
    """

    def __init__(self, p: PlantParams, h: float, substeps: int = 2) -> None:
        import numpy as np

        self.np = np
        self.p = p
        self.h = h / substeps
        self.substeps = substeps
        self.x = np.zeros(4)

    def _rhs(self, x, force):
        np = self.np
        p = self.p
        s, c = np.sin(x[1]), np.cos(x[1])
        m = np.array([[p.m1 + p.m2, p.m2 * p.r * c], [p.m2 * p.r * c, p.I + p.m2 * p.r ** 2]])
        rhs = np.array([force + p.m2 * p.r * s * x[3] ** 2, -p.k * x[1] - p.b * x[3]])
        acc = np.linalg.solve(m, rhs)
        return np.array([x[2], x[3], acc[0], acc[1]])

    def step(self, force: float) -> None:
        """Advance one PD sub-step with ``force`` held [N]."""
        h = self.h
        for _ in range(self.substeps):
            x = self.x
            k1 = self._rhs(x, force)
            k2 = self._rhs(x + 0.5 * h * k1, force)
            k3 = self._rhs(x + 0.5 * h * k2, force)
            k4 = self._rhs(x + h * k3, force)
            self.x = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)

    @property
    def x1(self) -> float:
        return float(self.x[0])


def flex_rhs(p: PlantParams, e, state: tuple, f_cmd: float) -> tuple:
    """Time derivative of the realistic plant's state while the base slides.

    ``state = (x1, theta, q, v1, omega, qd, y, yd)`` [m, rad, m, m/s, rad/s, m/s,
    m/s^2, m/s^3]; ``e`` a :class:`sim_device.flexmodel.Effects`. The 3 x 3 mass
    matrix of ``(x1, theta, q)`` is solved at every evaluation (Gaussian
    elimination); friction (sliding only: ``-F_c sgn(v1) - b_v v1``), cogging
    and ``k_f`` are evaluated at the instant, not held; the accelerometer's
    low-pass is driven by the full nonlinear tip acceleration. An independent
    formulation of :mod:`sim_device.flexplant` (no centre-of-mass trick, no
    matrix exponential, no modal mass inverse).
    """
    x1, th, q, v1, om, qd, y, yd = state
    s, c = math.sin(th), math.cos(th)
    M = p.m1 + p.m2
    m2r = p.m2 * p.r
    J = p.I + p.m2 * p.r ** 2
    if e.mode2:
        m_q, c2 = e.meff2 / e.p2 ** 2, e.meff2 / e.p2
    else:
        m_q, c2 = 1.0, 0.0
    w2sq, zw = e.w2 * e.w2, 2.0 * e.zeta2 * e.w2
    force = e.kf * f_cmd
    if e.cog_amp:
        force += e.cog_amp * math.sin(e.cog_wavenumber * x1 + e.cog_phase)
    if e.friction:
        force += (-e.fc if v1 > 0 else e.fc if v1 < 0 else 0.0) - e.bv * v1
    a = [[M, m2r * c, c2, force + m2r * s * om * om],
         [m2r * c, J, 0.0, -p.k * th - p.b * om],
         [c2, 0.0, m_q, -m_q * (w2sq * q + zw * qd)]]
    for col in range(3):   # Gaussian elimination (the matrix is positive definite)
        for row in range(col + 1, 3):
            f = a[row][col] / a[col][col]
            for k in range(col, 4):
                a[row][k] -= f * a[col][k]
    acc = [0.0, 0.0, 0.0]
    for row in (2, 1, 0):
        acc[row] = (a[row][3] - sum(a[row][k] * acc[k] for k in range(row + 1, 3))) / a[row][row]
    a1, thdd, qdd = acc
    a2 = a1 + p.L * (c * thdd - s * om * om) + qdd
    if e.forder == 1:
        return (v1, om, qd, a1, thdd, qdd, e.wf * (a2 - y), 0.0)
    ydd = e.wf * e.wf * (a2 - y) - 2.0 * e.zf * e.wf * yd
    return (v1, om, qd, a1, thdd, qdd, yd, ydd)


def integrate_flex_reference(p: PlantParams, e, state: tuple, forces, h_force: float,
                             n_fine: int) -> list[tuple]:
    """RK4 on :func:`flex_rhs`, the command held over each piece, ``n_fine`` steps each.

    Returns the state at the end of every piece.
    """
    out = []
    h = h_force / n_fine
    for f in forces:
        for _ in range(n_fine):
            k1 = flex_rhs(p, e, state, f)
            k2 = flex_rhs(p, e, tuple(x + 0.5 * h * d for x, d in zip(state, k1)), f)
            k3 = flex_rhs(p, e, tuple(x + 0.5 * h * d for x, d in zip(state, k2)), f)
            k4 = flex_rhs(p, e, tuple(x + h * d for x, d in zip(state, k3)), f)
            state = tuple(x + h / 6.0 * (a + 2 * b + 2 * c + d)
                          for x, a, b, c, d in zip(state, k1, k2, k3, k4))
        out.append(state)
    return out
