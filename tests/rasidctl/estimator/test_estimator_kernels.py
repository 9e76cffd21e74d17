"""The Kalman kernels on plain floats (rasidctl/estimator/kalman.py): generated per state size,
against numpy's matrix expressions and against each other."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rasidctl.estimator.kalman import unpack


def test_packed_covariance_round_trips():
    rng = np.random.default_rng(0)
    A = rng.normal(size=(4, 4))
    P = A @ A.T
    from rasidctl.estimator.kalman import pack

    np.testing.assert_array_equal(unpack(pack(P)), np.triu(P) + np.triu(P, 1).T)


def test_the_inlined_encoder_update_is_bit_identical_to_the_general_one():
    from hypothesis import given, settings, strategies as st

    from rasidctl.estimator.kalman import update_first_soft, update_state

    finite = st.floats(-1e3, 1e3, allow_nan=False)

    @settings(max_examples=300, deadline=None)
    @given(x=st.tuples(finite, finite, finite, finite), a=st.tuples(*[finite] * 10),
           z=st.one_of(finite, st.just(math.nan), st.just(math.inf)), r=st.floats(1e-12, 1.0),
           gate=st.floats(0.5, 10.0))
    def check(x, a, z, r, gate):
        # a positive definite P from a (A Aᵀ + εI), packed upper triangle
        A = np.zeros((4, 4))
        A[np.triu_indices(4)] = a
        M = A @ A.T + 1e-6 * np.eye(4)
        P = tuple(float(M[i, j]) for i in range(4) for j in range(i, 4))
        assert update_first_soft(x, P, z, r, gate * gate) == update_state(x, P, 0, z, r, gate * gate, soft=True)

    check()


def test_the_generated_kernels_of_every_size_equal_the_dense_kalman_formulas():
    """``kernels(n)`` for n = 1 … MAX_STATES against numpy's matrix expressions."""
    from hypothesis import given, settings, strategies as st

    from rasidctl.estimator.kalman import MAX_STATES, kernels, pack

    @settings(max_examples=60, deadline=None)
    @given(n=st.integers(1, MAX_STATES), seed=st.integers(0, 2**32 - 1), soft=st.booleans(),
           gate=st.floats(0.5, 10.0))
    def check(n, seed, soft, gate):
        rng = np.random.default_rng(seed)
        k = kernels(n)
        phi, g0, g1, x, h = (rng.normal(size=(n, n)), rng.normal(size=n), rng.normal(size=n), rng.normal(size=n),
                             rng.normal(size=n))
        A, B = rng.normal(size=(n, n)), rng.normal(size=(n, n))
        P, Q = A @ A.T + 1e-3 * np.eye(n), B @ B.T
        f0, f1, r, z = 2.0, -3.0, 0.5, float(rng.normal(scale=3.0))
        kalman = k.Kalman(phi, Q, g0, g1)
        xp, Pp = kalman.predict(tuple(x), pack(P), f0, f1)
        np.testing.assert_allclose(xp, phi @ x + g0 * f0 + g1 * f1, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(unpack(Pp), phi @ P @ phi.T + Q, rtol=1e-11, atol=1e-11)
        np.testing.assert_allclose(kalman.propagate(tuple(x)), phi @ x, rtol=1e-12, atol=1e-12)
        # one scalar update z = h x + v, var r; gated (hard) or held on the gate (soft)
        s = h @ P @ h + r
        nu = z - h @ x
        x1, P1, gain, nis = k.update_row(tuple(x), pack(P), tuple(h), z, r, gate * gate, soft)
        assert nis == pytest.approx(nu * nu / s, rel=1e-12)
        if nis > gate * gate and not soft:
            assert gain is None and x1 == tuple(x)
            return
        s_used = s if nis <= gate * gate else nu * nu / (gate * gate)
        K = P @ h / s_used
        np.testing.assert_allclose(x1, x + K * nu, rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(unpack(P1), P - s_used * np.outer(K, K), rtol=1e-9, atol=1e-9)
        i = int(rng.integers(n))
        xs, Ps, _, _ = k.update_state(tuple(x), pack(P), i, z, r, 1e300)
        Ki = P[:, i] / (P[i, i] + r)
        np.testing.assert_allclose(xs, x + Ki * (z - x[i]), rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(unpack(Ps), P - np.outer(Ki, P[i]), rtol=1e-9, atol=1e-9)
        assert k.all_finite(tuple(x), pack(P)) and not k.all_finite(tuple(x[:-1]) + (math.nan,), pack(P))
        assert k.positive_diagonal(pack(P))

    check()


def test_the_kernels_refuse_a_size_they_are_not_generated_for():
    from rasidctl.estimator.kalman import MAX_STATES, kernels

    for n in (0, MAX_STATES + 1):
        with pytest.raises(ValueError, match="kernels exist for 1 to"):
            kernels(n)


def test_a_models_written_out_kernels_equal_the_generic_kernels_bit_for_bit():
    """``model_kernel`` (the model's matrices as literals, exact zeros and ones dropped) against the
    generic kernels of the same size: the same floats, compared with ``==``, on random models with
    zeros and ones in Φ, Q and the inputs like the disturbance state's."""
    from hypothesis import given, settings, strategies as st

    from rasidctl.estimator.kalman import kernels, model_kernel, pack

    @settings(max_examples=80, deadline=None)
    @given(n=st.integers(2, 6), seed=st.integers(0, 2**32 - 1))
    def check(n, seed):
        rng = np.random.default_rng(seed)
        k = kernels(n)
        phi = rng.normal(size=(n, n))
        phi[-1] = 0.0
        phi[-1, -1] = 1.0  # a held state (the disturbance force's row)
        phi[0, 1] = 0.0
        g0, g1, h = rng.normal(size=n), rng.normal(size=n), rng.normal(size=n)
        g0[-1] = g1[-1] = 0.0
        B = rng.normal(size=(n, n))
        Q = B @ B.T
        Q[-1, :-1] = Q[:-1, -1] = 0.0
        generic, written = k.Kalman(phi, Q, g0, g1), model_kernel(phi, Q, g0, g1, h, 0.25)
        A = rng.normal(size=(n, n))
        P, x, v = pack(A @ A.T + 1e-3 * np.eye(n)), tuple(rng.normal(size=n)), tuple(rng.normal(size=n))
        assert written.predict_covariance(P) == generic.predict_covariance(P)
        assert written.predict_state(x, 1.5, -2.0) == generic.predict_state(x, 1.5, -2.0)
        assert written.propagate(v) == generic.propagate(v)
        for z, gate in ((float(rng.normal()), 25.0), (1e6, 4.0)):  # accepted, and soft-gated
            assert written.update_row(x, P, z, gate) == k.update_row(x, P, tuple(h), z, 0.25, gate, soft=True)
        k_first, k_row = tuple(rng.normal(size=n)), tuple(rng.normal(size=n))
        w = generic.propagate(v)
        w = k.remove_along(w, k_first, w[0])
        w = k.remove_along(w, k_row, k.dot(tuple(h), w))
        assert written.carry(v, k_first, k_row) == w
        assert written.carry(v, None, None) == generic.propagate(v)
        assert k.healthy(x, P) == (k.all_finite(x, P) and k.positive_diagonal(P))
        assert not k.healthy(x, P[:-1] + (math.nan,)) and not k.healthy(x, (-1.0,) + P[1:])

    check()


def test_both_updates_in_one_call_equal_the_two_kernels_one_after_the_other():
    """``measure`` (the tick's encoder and accelerometer updates together) against
    ``update_first_soft`` then ``update_row``: accepted, soft-gated and refused (a NaN) alike."""
    from rasidctl.estimator.kalman import kernels, model_kernel, pack

    rng = np.random.default_rng(11)
    for n in (4, 5):
        k = kernels(n)
        phi, g = rng.normal(size=(n, n)), rng.normal(size=n)
        h = tuple(float(v) for v in rng.normal(size=n))
        written = model_kernel(phi, np.eye(n), g, g, h, 0.25, 1e-4)
        for trial in range(300):
            A = rng.normal(size=(n, n))
            P, x = pack(A @ A.T + 1e-3 * np.eye(n)), tuple(rng.normal(size=n))
            z_first = float(rng.normal() * (1e3 if trial % 4 == 0 else 1.0))
            z_row = math.nan if trial % 7 == 0 else float(rng.normal() * (1e3 if trial % 5 == 0 else 1.0))
            x1, P1, k1, nis1 = k.update_first_soft(x, P, z_first, 1e-4, 9.0)
            x2, P2, k2, nis2 = k.update_row(x1, P1, h, z_row, 0.25, 9.0, soft=True)
            assert written.measure(x, P, z_first, z_row, 9.0) == (x2, P2, k1, nis1, k2, nis2)
