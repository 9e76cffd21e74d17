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

__all__ = ["lagrange_rhs", "rk4_step", "integrate_reference", "NumpyRK4Plant"]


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
