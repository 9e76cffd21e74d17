"""Kalman predict and scalar updates for the 4-state model, on plain floats.

At this size CPython arithmetic on local floats is several times faster than
numpy calls (each numpy call costs ≈ 1 µs whatever the size), so the state is
a 4-tuple and the symmetric covariance a 10-tuple of its upper triangle::

    P = (p00, p01, p02, p03, p11, p12, p13, p22, p23, p33)

Measurements are fused one scalar at a time (Table 2's R is diagonal), which
needs no matrix inverse::

    s = h P hᵀ + r                      innovation variance
    ν = z − h x                         innovation
    accept if ν² ≤ g² s                 (gate of g standard deviations;
                                         beyond it: reject, or soft-gate)
    k = P hᵀ / s,  x ← x + k ν,  P ← P − k (P hᵀ)ᵀ = P − s k kᵀ

Sequential scalar updates give the joint update's posterior; the test suite
checks the whole filter against filterpy's Joseph-form ``KalmanFilter``.
Only the upper triangle is ever computed, so ``P`` stays exactly symmetric.
"""

from __future__ import annotations

import math

import numpy as np

#: Position of P[i][j] in the 10-tuple.
SYM = ((0, 1, 2, 3), (1, 4, 5, 6), (2, 5, 7, 8), (3, 6, 8, 9))


def pack(P) -> tuple:
    """4×4 symmetric matrix → 10-tuple (upper triangle)."""
    P = np.asarray(P, dtype=float)
    return tuple(float(P[i, j]) for i in range(4) for j in range(i, 4))


def unpack(P: tuple) -> np.ndarray:
    """10-tuple → 4×4 symmetric ndarray."""
    return np.array([[P[SYM[i][j]] for j in range(4)] for i in range(4)])


class Kalman4:
    """Predict/update kernels bound to one model's matrices (as floats)."""

    def __init__(self, phi, q, g0, g1) -> None:
        self.phi = tuple(tuple(float(v) for v in row) for row in np.asarray(phi))
        self.q = pack(q)
        self.g0 = tuple(float(v) for v in g0)
        self.g1 = tuple(float(v) for v in g1)

    def predict(self, x: tuple, P: tuple, f0: float, f1: float) -> tuple[tuple, tuple]:
        """``x ← Φ x + g0 F(k) + g1 F(k+1)``, ``P ← Φ P Φᵀ + Q``."""
        return self.predict_state(x, f0, f1), self.predict_covariance(P)

    def predict_state(self, x: tuple, f0: float, f1: float) -> tuple:
        """``x ← Φ x + g0 F(k) + g1 F(k+1)`` (the state half of :meth:`predict`)."""
        (f00, f01, f02, f03), (f10, f11, f12, f13), (f20, f21, f22, f23), (f30, f31, f32, f33) = self.phi
        x0, x1, x2, x3 = x
        a, b = self.g0, self.g1
        return (
            f00 * x0 + f01 * x1 + f02 * x2 + f03 * x3 + a[0] * f0 + b[0] * f1,
            f10 * x0 + f11 * x1 + f12 * x2 + f13 * x3 + a[1] * f0 + b[1] * f1,
            f20 * x0 + f21 * x1 + f22 * x2 + f23 * x3 + a[2] * f0 + b[2] * f1,
            f30 * x0 + f31 * x1 + f32 * x2 + f33 * x3 + a[3] * f0 + b[3] * f1,
        )

    def predict_covariance(self, P: tuple) -> tuple:
        """``P ← Φ P Φᵀ + Q`` (the covariance half of :meth:`predict`; it
        needs no measurement, so the daemon computes it after its write)."""
        (f00, f01, f02, f03), (f10, f11, f12, f13), (f20, f21, f22, f23), (f30, f31, f32, f33) = self.phi
        p00, p01, p02, p03, p11, p12, p13, p22, p23, p33 = P
        # A = Φ P (row i of Φ times column j of the symmetric P)
        a00 = f00 * p00 + f01 * p01 + f02 * p02 + f03 * p03
        a01 = f00 * p01 + f01 * p11 + f02 * p12 + f03 * p13
        a02 = f00 * p02 + f01 * p12 + f02 * p22 + f03 * p23
        a03 = f00 * p03 + f01 * p13 + f02 * p23 + f03 * p33
        a10 = f10 * p00 + f11 * p01 + f12 * p02 + f13 * p03
        a11 = f10 * p01 + f11 * p11 + f12 * p12 + f13 * p13
        a12 = f10 * p02 + f11 * p12 + f12 * p22 + f13 * p23
        a13 = f10 * p03 + f11 * p13 + f12 * p23 + f13 * p33
        a20 = f20 * p00 + f21 * p01 + f22 * p02 + f23 * p03
        a21 = f20 * p01 + f21 * p11 + f22 * p12 + f23 * p13
        a22 = f20 * p02 + f21 * p12 + f22 * p22 + f23 * p23
        a23 = f20 * p03 + f21 * p13 + f22 * p23 + f23 * p33
        a30 = f30 * p00 + f31 * p01 + f32 * p02 + f33 * p03
        a31 = f30 * p01 + f31 * p11 + f32 * p12 + f33 * p13
        a32 = f30 * p02 + f31 * p12 + f32 * p22 + f33 * p23
        a33 = f30 * p03 + f31 * p13 + f32 * p23 + f33 * p33
        # P' = A Φᵀ + Q, upper triangle: P'_ij = Σ_m A_im Φ_jm
        q = self.q
        return (
            a00 * f00 + a01 * f01 + a02 * f02 + a03 * f03 + q[0],
            a00 * f10 + a01 * f11 + a02 * f12 + a03 * f13 + q[1],
            a00 * f20 + a01 * f21 + a02 * f22 + a03 * f23 + q[2],
            a00 * f30 + a01 * f31 + a02 * f32 + a03 * f33 + q[3],
            a10 * f10 + a11 * f11 + a12 * f12 + a13 * f13 + q[4],
            a10 * f20 + a11 * f21 + a12 * f22 + a13 * f23 + q[5],
            a10 * f30 + a11 * f31 + a12 * f32 + a13 * f33 + q[6],
            a20 * f20 + a21 * f21 + a22 * f22 + a23 * f23 + q[7],
            a20 * f30 + a21 * f31 + a22 * f32 + a23 * f33 + q[8],
            a30 * f30 + a31 * f31 + a32 * f32 + a33 * f33 + q[9],
        )

    def predict_mean(self, x: tuple, P: tuple, f_mean: float) -> tuple[tuple, tuple]:
        """Predict with the *mean* force over the tick held (``Γ1 = g0 + g1``)."""
        return self.predict(x, P, f_mean, f_mean)

    def propagate(self, v: tuple) -> tuple:
        """``Φ v`` (carries a pending camera correction forward)."""
        (f00, f01, f02, f03), (f10, f11, f12, f13), (f20, f21, f22, f23), (f30, f31, f32, f33) = self.phi
        v0, v1, v2, v3 = v
        return (
            f00 * v0 + f01 * v1 + f02 * v2 + f03 * v3,
            f10 * v0 + f11 * v1 + f12 * v2 + f13 * v3,
            f20 * v0 + f21 * v1 + f22 * v2 + f23 * v3,
            f30 * v0 + f31 * v1 + f32 * v2 + f33 * v3,
        )


def covariance_column(P: tuple, index: int) -> tuple:
    """``P hᵀ`` for ``h`` the unit row selecting state ``index``."""
    s = SYM[index]
    return (P[s[0]], P[s[1]], P[s[2]], P[s[3]])


def covariance_times(P: tuple, h: tuple) -> tuple:
    """``P hᵀ`` for a dense row ``h``."""
    p00, p01, p02, p03, p11, p12, p13, p22, p23, p33 = P
    h0, h1, h2, h3 = h
    return (
        p00 * h0 + p01 * h1 + p02 * h2 + p03 * h3,
        p01 * h0 + p11 * h1 + p12 * h2 + p13 * h3,
        p02 * h0 + p12 * h1 + p22 * h2 + p23 * h3,
        p03 * h0 + p13 * h1 + p23 * h2 + p33 * h3,
    )


def downdate(P: tuple, ph: tuple, s: float) -> tuple:
    """``P − (P hᵀ)(P hᵀ)ᵀ / s`` (the covariance after a scalar update)."""
    c0, c1, c2, c3 = ph
    inv = 1.0 / s
    k0, k1, k2, k3 = c0 * inv, c1 * inv, c2 * inv, c3 * inv
    p00, p01, p02, p03, p11, p12, p13, p22, p23, p33 = P
    return (
        p00 - k0 * c0, p01 - k0 * c1, p02 - k0 * c2, p03 - k0 * c3,
        p11 - k1 * c1, p12 - k1 * c2, p13 - k1 * c3,
        p22 - k2 * c2, p23 - k2 * c3,
        p33 - k3 * c3,
    )


def update_state(x: tuple, P: tuple, index: int, z: float, r: float, gate_sq: float, soft: bool = False):
    """Fuse ``z = x[index] + v``; returns ``(x, P, k, nis)`` (see :func:`update_row`)."""
    ph = covariance_column(P, index)
    return _fuse(x, P, ph, ph[index] + r, z - x[index], gate_sq, soft)


def update_first_soft(x: tuple, P: tuple, z: float, r: float, gate_sq: float):
    """:func:`update_state` for ``index = 0`` (the encoder, every tick) with
    the soft gate, fully inlined: the same arithmetic in the same order, so
    the same result to the last bit, without its four calls."""
    p00, p01, p02, p03, p11, p12, p13, p22, p23, p33 = P
    s = p00 + r
    innovation = z - x[0]
    if not s > 0.0 or innovation - innovation != 0.0:  # not finite
        return x, P, None, math.inf
    nis = innovation * innovation / s
    if nis > gate_sq:
        s = innovation * innovation / gate_sq  # inflated onto the gate (see update_row)
    inv = 1.0 / s
    k0, k1, k2, k3 = p00 * inv, p01 * inv, p02 * inv, p03 * inv
    x = (x[0] + k0 * innovation, x[1] + k1 * innovation, x[2] + k2 * innovation, x[3] + k3 * innovation)
    # downdate(P, ph, s) with ph = P's first column: P − k phᵀ
    P = (
        p00 - k0 * p00, p01 - k0 * p01, p02 - k0 * p02, p03 - k0 * p03,
        p11 - k1 * p01, p12 - k1 * p02, p13 - k1 * p03,
        p22 - k2 * p02, p23 - k2 * p03,
        p33 - k3 * p03,
    )
    return x, P, (k0, k1, k2, k3), nis


def update_row(x: tuple, P: tuple, h: tuple, z: float, r: float, gate_sq: float, soft: bool = False):
    """Fuse ``z = h·x + v``; returns ``(x, P, k, nis)``.

    Beyond the gate (``ν² > g² s``) a *hard* gate rejects the measurement
    (``k`` is ``None``); a *soft* gate keeps it but inflates its variance to
    ``ν² / g² − h P hᵀ`` so that it sits exactly on the gate (a Huber-type
    down-weighting): an outlier moves the estimate by at most ``g`` standard
    deviations, and a persistent disagreement (a model error) is followed
    instead of locking the sensor out.  ``nis`` is always the raw ``ν² / s``.
    """
    ph = covariance_times(P, h)
    s = ph[0] * h[0] + ph[1] * h[1] + ph[2] * h[2] + ph[3] * h[3] + r
    innovation = z - (h[0] * x[0] + h[1] * x[1] + h[2] * x[2] + h[3] * x[3])
    return _fuse(x, P, ph, s, innovation, gate_sq, soft)


def _fuse(x, P, ph, s, innovation, gate_sq, soft=False):
    if not s > 0.0 or not math.isfinite(innovation):
        return x, P, None, math.inf
    nis = innovation * innovation / s
    if nis > gate_sq:
        if not soft:
            return x, P, None, nis
        s = innovation * innovation / gate_sq  # inflated: h P hᵀ + r' = ν² / g²
    inv = 1.0 / s
    k = (ph[0] * inv, ph[1] * inv, ph[2] * inv, ph[3] * inv)
    x = (x[0] + k[0] * innovation, x[1] + k[1] * innovation, x[2] + k[2] * innovation, x[3] + k[3] * innovation)
    return x, downdate(P, ph, s), k, nis


def remove_along(v: tuple, k: tuple, projection: float) -> tuple:
    """``v − k (h·v)`` given ``projection = h·v``: the factor ``(I − k h)``."""
    return (v[0] - k[0] * projection, v[1] - k[1] * projection, v[2] - k[2] * projection, v[3] - k[3] * projection)
