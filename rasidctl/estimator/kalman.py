"""Kalman predict and scalar updates for an ``n``-state model, on plain floats.

At this size CPython arithmetic on local floats is several times faster than
numpy calls (each numpy call costs ≈ 1 µs whatever the size), so the state is
an ``n``-tuple and the symmetric covariance an ``n (n + 1) / 2``-tuple of its
upper triangle, row by row; for the 4-state pendulum::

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

The kernels are written out term by term for each size (:func:`kernels`
generates their source once per ``n``, the way :mod:`dataclasses` writes its
methods): no loops, no calls, every product a local float. The module-level
names are the 4-state kernels.
"""

from __future__ import annotations

import functools
import math
from types import SimpleNamespace

import numpy as np

#: Largest state the kernels are generated for (the source grows as n³).
MAX_STATES = 8


def symmetric_index(n: int) -> tuple:
    """``SYM[i][j]``: the position of ``P[i][j]`` in the packed tuple of an ``n × n`` matrix."""
    index, table = 0, [[0] * n for _ in range(n)]
    for i in range(n):
        for j in range(i, n):
            table[i][j] = table[j][i] = index
            index += 1
    return tuple(tuple(row) for row in table)


def pack(P) -> tuple:
    """``n × n`` symmetric matrix → its upper triangle as a tuple."""
    P = np.asarray(P, dtype=float)
    n = P.shape[0]
    return tuple(float(P[i, j]) for i in range(n) for j in range(i, n))


def unpack(P: tuple) -> np.ndarray:
    """Packed upper triangle → ``n × n`` symmetric ndarray."""
    n = int(round((math.sqrt(8 * len(P) + 1) - 1) / 2))
    sym = symmetric_index(n)
    return np.array([[P[sym[i][j]] for j in range(n)] for i in range(n)])


def _sum(terms) -> str:
    return " + ".join(terms)


def _tuple(items) -> str:
    return "(" + ", ".join(items) + ",)"


def _source(n: int) -> str:
    """The kernels' source for ``n`` states (the arithmetic order of each expression is
    the one the hand-written 4-state kernels had: results are the same to the last bit)."""
    sym = symmetric_index(n)
    idx = range(n)
    p = [f"p{i}{j}" for i in idx for j in range(i, n)]

    def pij(i, j):
        return p[sym[i][j]]

    phi_rows = ", ".join("(" + ", ".join(f"f{i}{j}" for j in idx) + ",)" for i in idx)
    xs = ", ".join(f"x{i}" for i in idx)
    lines = []
    emit = lines.append

    # ---------------------------------------------------------------- predict
    emit("class Kalman:")
    emit("    '''Predict kernels bound to one model's matrices (as floats).'''")
    emit("    def __init__(self, phi, q, g0, g1):")
    emit("        self.phi = tuple(tuple(float(v) for v in row) for row in phi)")
    emit("        self.q = pack(q)")
    emit("        self.g0 = tuple(float(v) for v in g0)")
    emit("        self.g1 = tuple(float(v) for v in g1)")
    emit("    def predict(self, x, P, f0, f1):")
    emit("        return self.predict_state(x, f0, f1), self.predict_covariance(P)")
    emit("    def predict_state(self, x, f0, f1):")
    emit(f"        {phi_rows}, = self.phi")
    emit(f"        {xs}, = x")
    emit("        a, b = self.g0, self.g1")
    rows = [_sum([f"f{i}{j} * x{j}" for j in idx] + [f"a[{i}] * f0", f"b[{i}] * f1"]) for i in idx]
    emit(f"        return {_tuple(rows)}")
    emit("    def predict_covariance(self, P):")
    emit(f"        {phi_rows}, = self.phi")
    emit(f"        {', '.join(p)}, = P")
    for i in idx:
        for j in idx:
            emit(f"        a{i}{j} = " + _sum(f"f{i}{m} * {pij(m, j)}" for m in idx))
    emit("        q = self.q")
    terms = []
    for i in idx:
        for j in range(i, n):
            terms.append(_sum([f"a{i}{m} * f{j}{m}" for m in idx] + [f"q[{sym[i][j]}]"]))
    emit(f"        return {_tuple(terms)}")
    emit("    def predict_mean(self, x, P, f_mean):")
    emit("        return self.predict(x, P, f_mean, f_mean)")
    emit("    def propagate(self, v):")
    emit(f"        {phi_rows}, = self.phi")
    vs = ", ".join(f"v{i}" for i in idx)
    emit(f"        {vs}, = v")
    emit(f"        return {_tuple(_sum(f'f{i}{j} * v{j}' for j in idx) for i in idx)}")

    # ---------------------------------------------------------------- updates
    emit("def covariance_column(P, index):")
    emit("    s = SYM[index]")
    emit(f"    return {_tuple(f'P[s[{i}]]' for i in idx)}")
    emit("def covariance_times(P, h):")
    emit(f"    {', '.join(p)}, = P")
    emit(f"    {', '.join(f'h{i}' for i in idx)}, = h")
    emit(f"    return {_tuple(_sum(f'{pij(i, j)} * h{j}' for j in idx) for i in idx)}")
    emit("def downdate(P, ph, s):")
    emit(f"    {', '.join(f'c{i}' for i in idx)}, = ph")
    emit("    inv = 1.0 / s")
    emit(f"    {', '.join(f'k{i}' for i in idx)} = {', '.join(f'c{i} * inv' for i in idx)}")
    emit(f"    {', '.join(p)}, = P")
    emit(f"    return {_tuple(f'{pij(i, j)} - k{i} * c{j}' for i in idx for j in range(i, n))}")
    emit("def update_state(x, P, index, z, r, gate_sq, soft=False):")
    emit("    ph = covariance_column(P, index)")
    emit("    return _fuse(x, P, ph, ph[index] + r, z - x[index], gate_sq, soft)")
    emit("def update_first_soft(x, P, z, r, gate_sq):")
    emit(f"    {', '.join(p)}, = P")
    emit(f"    s = {pij(0, 0)} + r")
    emit("    innovation = z - x[0]")
    emit("    if not s > 0.0 or innovation - innovation != 0.0:")
    emit("        return x, P, None, math.inf")
    emit("    nis = innovation * innovation / s")
    emit("    if nis > gate_sq:")
    emit("        s = innovation * innovation / gate_sq")
    emit("    inv = 1.0 / s")
    emit(f"    {', '.join(f'k{i}' for i in idx)} = {', '.join(f'{pij(0, i)} * inv' for i in idx)}")
    emit(f"    x = {_tuple(f'x[{i}] + k{i} * innovation' for i in idx)}")
    emit(f"    P = {_tuple(f'{pij(i, j)} - k{i} * {pij(0, j)}' for i in idx for j in range(i, n))}")
    emit(f"    return x, P, {_tuple(f'k{i}' for i in idx)}, nis")
    emit("def update_row(x, P, h, z, r, gate_sq, soft=False):")
    emit("    ph = covariance_times(P, h)")
    emit("    s = " + _sum([f"ph[{i}] * h[{i}]" for i in idx] + ["r"]))
    emit("    innovation = z - (" + _sum(f"h[{i}] * x[{i}]" for i in idx) + ")")
    emit("    return _fuse(x, P, ph, s, innovation, gate_sq, soft)")
    emit("def _fuse(x, P, ph, s, innovation, gate_sq, soft=False):")
    emit("    if not s > 0.0 or not math.isfinite(innovation):")
    emit("        return x, P, None, math.inf")
    emit("    nis = innovation * innovation / s")
    emit("    if nis > gate_sq:")
    emit("        if not soft:")
    emit("            return x, P, None, nis")
    emit("        s = innovation * innovation / gate_sq")
    emit("    inv = 1.0 / s")
    emit(f"    k = {_tuple(f'ph[{i}] * inv' for i in idx)}")
    emit(f"    x = {_tuple(f'x[{i}] + k[{i}] * innovation' for i in idx)}")
    emit("    return x, downdate(P, ph, s), k, nis")
    emit("def remove_along(v, k, projection):")
    emit(f"    return {_tuple(f'v[{i}] - k[{i}] * projection' for i in idx)}")
    emit("def add_scaled(x, v, scale):")
    emit(f"    return {_tuple(f'x[{i}] + v[{i}] * scale' for i in idx)}")
    emit("def dot(h, v):")
    emit(f"    return {_sum(f'h[{i}] * v[{i}]' for i in idx)}")
    emit("def all_finite(x, P):")
    emit(f"    s = {_sum([f'x[{i}]' for i in idx] + [f'P[{i}]' for i in range(len(p))])}")
    emit("    return s - s == 0.0")
    emit("def positive_diagonal(P):")
    emit("    return " + " and ".join(f"P[{sym[i][i]}] > 0.0" for i in idx))
    return "\n".join(lines) + "\n"


@functools.lru_cache(maxsize=None)
def kernels(n: int) -> SimpleNamespace:
    """The kernels for ``n`` states (generated once per ``n``, 1 ≤ n ≤ :data:`MAX_STATES`).

    Returns a namespace of:

    * ``Kalman(phi, q, g0, g1)`` — ``predict(x, P, f0, f1)``
      (``x ← Φ x + g0 F(k) + g1 F(k+1)``, ``P ← Φ P Φᵀ + Q``), its halves
      ``predict_state`` and ``predict_covariance`` (the daemon computes the
      covariance after its write: it needs no measurement) and
      ``propagate(v)`` (``Φ v``: a pending camera correction carried forward);
    * ``covariance_column(P, i)`` and ``covariance_times(P, h)`` — ``P hᵀ`` for
      the unit row ``i`` or a dense row ``h``;
    * ``downdate(P, ph, s)`` — ``P − (P hᵀ)(P hᵀ)ᵀ / s``;
    * ``update_state``, ``update_row``, ``update_first_soft`` — fuse one scalar
      (see :func:`update_row`);
    * ``remove_along(v, k, h·v)`` — ``v − k (h·v)``: the factor ``(I − k h)``;
    * ``add_scaled(x, v, c)``, ``dot(h, v)``, ``all_finite(x, P)``,
      ``positive_diagonal(P)``; ``SYM`` the packing table.
    """
    if not 1 <= n <= MAX_STATES:
        raise ValueError(f"kernels exist for 1 to {MAX_STATES} states, not {n!r}")
    namespace = {"math": math, "SYM": symmetric_index(n), "pack": pack}
    exec(compile(_source(n), f"<rasidctl.estimator.kalman kernels({n})>", "exec"), namespace)  # noqa: S102
    return SimpleNamespace(n=n, **{k: v for k, v in namespace.items() if not k.startswith("__")})


_K4 = kernels(4)
#: Position of P[i][j] in the 4-state's packed tuple.
SYM = _K4.SYM
Kalman4 = _K4.Kalman
covariance_column = _K4.covariance_column
covariance_times = _K4.covariance_times
downdate = _K4.downdate
update_state = _K4.update_state
update_first_soft = _K4.update_first_soft
remove_along = _K4.remove_along


def update_row(x: tuple, P: tuple, h: tuple, z: float, r: float, gate_sq: float, soft: bool = False):
    """Fuse ``z = h·x + v`` (4 states); returns ``(x, P, k, nis)``.

    Beyond the gate (``ν² > g² s``) a *hard* gate rejects the measurement
    (``k`` is ``None``); a *soft* gate keeps it but inflates its variance to
    ``ν² / g² − h P hᵀ`` so that it sits exactly on the gate (a Huber-type
    down-weighting): an outlier moves the estimate by at most ``g`` standard
    deviations, and a persistent disagreement (a model error) is followed
    instead of locking the sensor out.  ``nis`` is always the raw ``ν² / s``.
    (Every size's ``update_row`` does the same: :func:`kernels`.)
    """
    return _K4.update_row(x, P, h, z, r, gate_sq, soft)
