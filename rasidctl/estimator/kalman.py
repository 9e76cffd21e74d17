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


def _packed(n: int) -> tuple:
    """``(SYM, p)``: the packing table of ``n`` states and the packed covariance's local names
    (``p[SYM[i][j]]`` is ``P[i][j]``'s, e.g. ``"p01"``)."""
    sym = symmetric_index(n)
    return sym, [f"p{i}{j}" for i in range(n) for j in range(i, n)]


def _kalman_class_source(n: int) -> list:
    """Emit the ``Kalman`` class for ``n`` states: ``__init__``, ``predict``,
    ``predict_state``, ``predict_covariance`` and ``propagate``.

    Returns
    -------
    list of str
        Its source lines.
    """
    sym, p = _packed(n)
    idx = range(n)
    phi_rows = ", ".join("(" + ", ".join(f"f{i}{j}" for j in idx) + ",)" for i in idx)
    xs = ", ".join(f"x{i}" for i in idx)
    lines = []
    emit = lines.append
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
            emit(f"        a{i}{j} = " + _sum(f"f{i}{m} * {p[sym[m][j]]}" for m in idx))
    emit("        q = self.q")
    terms = []
    for i in idx:
        for j in range(i, n):
            terms.append(_sum([f"a{i}{m} * f{j}{m}" for m in idx] + [f"q[{sym[i][j]}]"]))
    emit(f"        return {_tuple(terms)}")
    emit("    def propagate(self, v):")
    emit(f"        {phi_rows}, = self.phi")
    vs = ", ".join(f"v{i}" for i in idx)
    emit(f"        {vs}, = v")
    emit(f"        return {_tuple(_sum(f'f{i}{j} * v{j}' for j in idx) for i in idx)}")
    return lines


def _covariance_source(n: int) -> list:
    """Emit the covariance helpers for ``n`` states: ``covariance_column``,
    ``covariance_times`` and ``downdate``.

    Returns
    -------
    list of str
        Their source lines.
    """
    sym, p = _packed(n)
    idx = range(n)
    lines = []
    emit = lines.append
    emit("def covariance_column(P, index):")
    emit("    s = SYM[index]")
    emit(f"    return {_tuple(f'P[s[{i}]]' for i in idx)}")
    emit("def covariance_times(P, h):")
    emit(f"    {', '.join(p)}, = P")
    emit(f"    {', '.join(f'h{i}' for i in idx)}, = h")
    emit(f"    return {_tuple(_sum(f'{p[sym[i][j]]} * h{j}' for j in idx) for i in idx)}")
    emit("def downdate(P, ph, s):")
    emit(f"    {', '.join(f'c{i}' for i in idx)}, = ph")
    emit("    inv = 1.0 / s")
    emit(f"    {', '.join(f'k{i}' for i in idx)} = {', '.join(f'c{i} * inv' for i in idx)}")
    emit(f"    {', '.join(p)}, = P")
    emit(f"    return {_tuple(f'{p[sym[i][j]]} - k{i} * c{j}' for i in idx for j in range(i, n))}")
    return lines


def _update_source(n: int) -> list:
    """Emit the scalar updates for ``n`` states: ``update_state``, ``update_first_soft``,
    ``update_row`` and the gate-and-fuse step ``_fuse`` they share.

    Returns
    -------
    list of str
        Their source lines.
    """
    sym, p = _packed(n)
    idx = range(n)
    lines = []
    emit = lines.append
    emit("def update_state(x, P, index, z, r, gate_sq, soft=False):")
    emit("    ph = covariance_column(P, index)")
    emit("    return _fuse(x, P, ph, ph[index] + r, z - x[index], gate_sq, soft)")
    emit("def update_first_soft(x, P, z, r, gate_sq):")
    emit(f"    {', '.join(p)}, = P")
    emit(f"    s = {p[sym[0][0]]} + r")
    emit("    innovation = z - x[0]")
    emit("    if not s > 0.0 or innovation - innovation != 0.0:")
    emit("        return x, P, None, math.inf")
    emit("    nis = innovation * innovation / s")
    emit("    if nis > gate_sq:")
    emit("        s = innovation * innovation / gate_sq")
    emit("    inv = 1.0 / s")
    emit(f"    {', '.join(f'k{i}' for i in idx)} = {', '.join(f'{p[sym[0][i]]} * inv' for i in idx)}")
    emit(f"    x = {_tuple(f'x[{i}] + k{i} * innovation' for i in idx)}")
    emit(f"    P = {_tuple(f'{p[sym[i][j]]} - k{i} * {p[sym[0][j]]}' for i in idx for j in range(i, n))}")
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
    return lines


def _vector_source(n: int) -> list:
    """Emit the vector helpers for ``n`` states: ``remove_along``, ``add_scaled`` and ``dot``.

    Returns
    -------
    list of str
        Their source lines.
    """
    idx = range(n)
    return ["def remove_along(v, k, projection):",
            f"    return {_tuple(f'v[{i}] - k[{i}] * projection' for i in idx)}",
            "def add_scaled(x, v, scale):",
            f"    return {_tuple(f'x[{i}] + v[{i}] * scale' for i in idx)}",
            "def dot(h, v):",
            f"    return {_sum(f'h[{i}] * v[{i}]' for i in idx)}"]


def _health_source(n: int) -> list:
    """Emit the finite / health checks for ``n`` states: ``all_finite``,
    ``positive_diagonal`` and ``healthy`` (both in one call).

    Returns
    -------
    list of str
        Their source lines.
    """
    sym, p = _packed(n)
    idx = range(n)
    lines = []
    emit = lines.append
    emit("def all_finite(x, P):")
    emit(f"    s = {_sum([f'x[{i}]' for i in idx] + [f'P[{i}]' for i in range(len(p))])}")
    emit("    return s - s == 0.0")
    emit("def positive_diagonal(P):")
    emit("    return " + " and ".join(f"P[{sym[i][i]}] > 0.0" for i in idx))
    emit("def healthy(x, P):  # all_finite(x, P) and positive_diagonal(P), in one call (asked every tick)")
    emit(f"    {', '.join(f'x{i}' for i in idx)}, = x")
    emit(f"    {', '.join(p)}, = P")
    emit(f"    s = {_sum([f'x{i}' for i in idx] + p)}")
    emit("    return s - s == 0.0 and " + " and ".join(f"{p[sym[i][i]]} > 0.0" for i in idx))
    return lines


def _source(n: int) -> str:
    """The kernels' source for ``n`` states (the arithmetic order of each expression is
    the one the hand-written 4-state kernels had: results are the same to the last bit)."""
    lines = (_kalman_class_source(n) + _covariance_source(n) + _update_source(n)
             + _vector_source(n) + _health_source(n))
    return "\n".join(lines) + "\n"


def _term(coefficient: float, name: str) -> str | None:
    """``coefficient * name`` as source, ``None`` for an exact zero, the name alone for an exact one.

    Dropping ``0.0 * v`` from a sum and writing ``v`` for ``1.0 * v`` changes no
    result of finite operands (``a + 0.0 == a``, ``1.0 * v == v``); a literal is
    the float itself (``repr`` round-trips)."""
    if coefficient == 0.0:
        return None
    if coefficient == 1.0:
        return name
    return f"{coefficient!r} * {name}"


def _sum_of(terms) -> str:
    """A sum in the order given, exact zeros left out; ``0.0`` if nothing is left."""
    kept = [t for t in terms if t is not None]
    return " + ".join(kept) if kept else "0.0"


def _model_source(phi, q, g0, g1, h=None, r: float = 0.0, r_first: float | None = None) -> str:
    """Predict kernels for one model, its matrices written into the code as literals.

    The same sums in the same order as :func:`kernels`'s generic ``Kalman``
    (so the results are the same to the last bit), without the terms whose
    coefficient is an exact zero (the disturbance state's row of Φ, the zeros
    of Q and of the input columns) and without unpacking the matrices."""
    n = len(phi)
    sym = symmetric_index(n)
    idx = range(n)
    p = [f"p{i}{j}" for i in idx for j in range(i, n)]
    qs = pack(q)
    lines = ["class ModelKalman:",
             "    def predict(self, x, P, f0, f1):",
             "        return self.predict_state(x, f0, f1), self.predict_covariance(P)",
             "    def predict_state(self, x, f0, f1):",
             f"        {', '.join(f'x{i}' for i in idx)}, = x"]
    rows = [_sum_of([_term(phi[i][j], f"x{j}") for j in idx] + [_term(g0[i], "f0"), _term(g1[i], "f1")])
            for i in idx]
    lines.append(f"        return {_tuple(rows)}")
    lines += ["    def predict_covariance(self, P):", f"        {', '.join(p)}, = P"]
    for i in idx:
        for j in idx:
            lines.append(f"        a{i}{j} = " + _sum_of(_term(phi[i][m], p[sym[m][j]]) for m in idx))
    entries = []
    for i in idx:
        for j in range(i, n):
            q_ij = qs[sym[i][j]]
            entries.append(_sum_of([_term(phi[j][m], f"a{i}{m}") for m in idx]
                                   + [None if q_ij == 0.0 else repr(q_ij)]))
    lines.append(f"        return {_tuple(entries)}")
    lines += ["    def propagate(self, v):", f"        {', '.join(f'v{i}' for i in idx)}, = v",
              f"        return {_tuple(_sum_of(_term(phi[i][j], f'v{j}') for j in idx) for i in idx)}"]
    if h is not None:
        lines += _row_update_source(h, r, p, sym)
        lines += _carry_source(phi, h)
        if r_first is not None:
            lines += _measure_source(h, r, r_first, p, sym)
    return "\n".join(lines) + "\n"


def _measure_source(h, r: float, r_first: float, p: list, sym) -> list:
    """``measure(x, P, z_first, z_row, gate_sq)``: both scalar updates of a tick in one call, the
    first state's (``update_first_soft`` with variance ``r_first``) then the row's
    (``update_row`` with ``h`` and ``r``), soft-gated, written out with the same products and sums
    in the same order; ``(x, P, k_first, nis_first, k_row, nis_row)``."""
    n = len(h)
    idx = range(n)
    hs = [repr(float(v)) for v in h]
    xs = [f"x{i}" for i in idx]
    out = ["    def measure(self, x, P, z_first, z_row, gate_sq):", f"        {', '.join(p)}, = P",
           f"        {', '.join(xs)}, = x",
           f"        s = {p[sym[0][0]]} + {float(r_first)!r}",
           "        innovation = z_first - x0",
           "        if not s > 0.0 or innovation - innovation != 0.0:",
           "            k_first, nis_first = None, math.inf",
           "        else:",
           "            nis_first = innovation * innovation / s",
           "            if nis_first > gate_sq:",
           "                s = innovation * innovation / gate_sq",
           "            inv = 1.0 / s",
           f"            {', '.join(f'k{i}' for i in idx)} = {', '.join(f'{p[sym[0][i]]} * inv' for i in idx)}",
           f"            {', '.join(xs)} = {', '.join(f'x{i} + k{i} * innovation' for i in idx)}",
           f"            {', '.join(p)} = " + ", ".join(f"{p[sym[i][j]]} - k{i} * {p[sym[0][j]]}"
                                                   for i in idx for j in range(i, n)),
           f"            k_first = {_tuple(f'k{i}' for i in idx)}"]
    out += [f"        c{i} = " + " + ".join(f"{p[sym[i][j]]} * {hs[j]}" for j in idx) for i in idx]
    out += ["        s = " + " + ".join(f"c{i} * {hs[i]}" for i in idx) + f" + {float(r)!r}",
            "        innovation = z_row - (" + " + ".join(f"{hs[i]} * x{i}" for i in idx) + ")",
            "        if not s > 0.0 or not math.isfinite(innovation):",
            f"            return {_tuple(xs)}, {_tuple(p)}, k_first, nis_first, None, math.inf",
            "        nis = innovation * innovation / s",
            "        if nis > gate_sq:",
            "            s = innovation * innovation / gate_sq",
            "        inv = 1.0 / s",
            f"        {', '.join(f'k{i}' for i in idx)} = {', '.join(f'c{i} * inv' for i in idx)}",
            f"        x = {_tuple(f'x{i} + k{i} * innovation' for i in idx)}",
            f"        P = {_tuple(f'{p[sym[i][j]]} - k{i} * c{j}' for i in idx for j in range(i, n))}",
            f"        return x, P, k_first, nis_first, {_tuple(f'k{i}' for i in idx)}, nis"]
    return out


def _carry_source(phi, h) -> list:
    """``carry(v, k_first, k_row)``: one tick of a pending camera correction ``v`` in one call:
    ``propagate`` (``Φ v``), then ``remove_along(v, k_first, v[0])`` (the first state's scalar
    update, if its gain is not ``None``), then ``remove_along(v, k_row, dot(h, v))`` (the row's),
    the same products and sums in the same order as those three kernels."""
    n = len(h)
    idx = range(n)
    hs = [repr(float(v)) for v in h]
    ws = ", ".join(f"w{i}" for i in idx)
    out = ["    def carry(self, v, k_first, k_row):", f"        {', '.join(f'v{i}' for i in idx)}, = v"]
    out += [f"        w{i} = " + _sum_of(_term(phi[i][j], f"v{j}") for j in idx) for i in idx]
    out += ["        if k_first is not None:", f"            {', '.join(f'k{i}' for i in idx)}, = k_first",
            "            c = w0",
            f"            {ws} = {', '.join(f'w{i} - k{i} * c' for i in idx)}",
            "        if k_row is not None:", f"            {', '.join(f'k{i}' for i in idx)}, = k_row",
            "            c = " + " + ".join(f"{hs[i]} * w{i}" for i in idx),
            f"            {ws} = {', '.join(f'w{i} - k{i} * c' for i in idx)}",
            f"        return ({ws},)"]
    return out


def _row_update_source(h, r: float, p: list, sym) -> list:
    """``update_row(x, P, z, gate_sq)`` for the model's one dense row ``h`` and variance ``r``,
    soft-gated: the generic ``update_row(x, P, h, z, r, gate_sq, soft=True)`` written out (the
    same products and sums in the same order, ``_fuse`` and ``downdate`` inlined)."""
    n = len(h)
    idx = range(n)
    hs = [repr(float(v)) for v in h]
    out = ["    def update_row(self, x, P, z, gate_sq):", f"        {', '.join(p)}, = P",
           f"        {', '.join(f'x{i}' for i in idx)}, = x"]
    for i in idx:
        out.append(f"        c{i} = " + " + ".join(f"{p[sym[i][j]]} * {hs[j]}" for j in idx))
    out += ["        s = " + " + ".join(f"c{i} * {hs[i]}" for i in idx) + f" + {float(r)!r}",
            "        innovation = z - (" + " + ".join(f"{hs[i]} * x{i}" for i in idx) + ")",
            "        if not s > 0.0 or not math.isfinite(innovation):",
            "            return x, P, None, math.inf",
            "        nis = innovation * innovation / s",
            "        if nis > gate_sq:",
            "            s = innovation * innovation / gate_sq",
            "        inv = 1.0 / s",
            f"        {', '.join(f'k{i}' for i in idx)} = {', '.join(f'c{i} * inv' for i in idx)}",
            f"        x = {_tuple(f'x{i} + k{i} * innovation' for i in idx)}",
            f"        P = {_tuple(f'{p[sym[i][j]]} - k{i} * c{j}' for i in idx for j in range(i, n))}",
            f"        return x, P, {_tuple(f'k{i}' for i in idx)}, nis"]
    return out


def model_kernel(phi, q, g0, g1, h=None, r: float = 0.0, r_first: float | None = None):
    """The predict kernels of one model: ``predict``, ``predict_state``, ``predict_covariance``
    and ``propagate``, and with a measurement row ``h`` of variance ``r`` its
    soft-gated ``update_row(x, P, z, gate_sq)`` and ``carry``, and with the first state's variance
    ``r_first`` too ``measure`` (both updates in one call), as the generic kernels of :func:`kernels`
    compute them, bit for bit (for finite operands), with the model's matrices in the code
    (:func:`_model_source`): the daemon's filter predicts and fuses every tick."""
    phi = tuple(tuple(float(v) for v in row) for row in np.asarray(phi, dtype=float))
    q_rows = tuple(tuple(float(v) for v in row) for row in np.asarray(q, dtype=float))
    kernel = _model_class(phi, q_rows, tuple(float(v) for v in g0), tuple(float(v) for v in g1),
                          None if h is None else tuple(float(v) for v in h), float(r),
                          None if r_first is None else float(r_first))()
    kernel.phi, kernel.q = phi, pack(q_rows)
    return kernel


@functools.lru_cache(maxsize=64)
def _model_class(phi: tuple, q: tuple, g0: tuple, g1: tuple, h: tuple | None, r: float,
                 r_first: float | None) -> type:
    """The ``ModelKalman`` class of one model, generated and compiled once: every estimator
    of the same model (a run's, its replay's, a study's thousand) shares it (it holds no state)."""
    source = _model_source(phi, q, list(g0), list(g1), None if h is None else list(h), r, r_first)
    namespace: dict = {"math": math}
    exec(compile(source, f"<rasidctl.estimator.kalman model kernel({len(phi)})>", "exec"), namespace)  # noqa: S102
    return namespace["ModelKalman"]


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
