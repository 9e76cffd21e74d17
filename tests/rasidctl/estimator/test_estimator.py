"""The multirate estimator against an oracle, its robustness, and its consistency.

The oracle is filterpy 2.0.0's ``KalmanFilter`` (Joseph-form update) driven
with the same model, which receives every camera frame at its capture tick
with no delay — an independent implementation of the optimal filter.

Every test on ``model`` runs twice: on the paper's 4-state filter (Table 2,
``estimator.disturbance_noise: 0``) and on the default 5-state filter with
the disturbance force (whose kernels are generated for n = 5).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.integrate
import scipy.linalg
import scipy.stats
from filterpy.kalman import KalmanFilter

from rasidctl.config import load_config
from rasidctl.estimator import CameraOutcome, MultirateEstimator, build_estimator, filter_model

DELAY = 25
NO_GATE = 1e9
#: the paper's filter: Table 2's variances, no disturbance state
PAPER_FILTER = {"estimator": {"measurement_variances": [2.08e-12, 2.41e-3, 2.03e-9], "disturbance_noise": 0.0}}


def initial_covariance(model) -> np.ndarray:
    """The test's P0: the estimator's default diagonal (and the disturbance's variance)."""
    return np.diag([1e-12, 1e-8, 1e-8, 1e-6, model.disturbance_variance][: model.n])


@pytest.fixture(scope="module")
def config():
    return load_config()


@pytest.fixture(scope="module", params=["paper-4-state", "disturbance-5-state"])
def model(request, config):
    cfg = load_config(overrides=[("test", PAPER_FILTER)]) if request.param == "paper-4-state" else config
    built = filter_model(cfg.plant, cfg.rates.control_period, cfg.estimator)
    assert built.n == (4 if request.param == "paper-4-state" else 5)
    return built


def estimator(model, gate_sigma=NO_GATE, window=64):
    return MultirateEstimator(model, camera_period=1000 / 30, camera_delay=DELAY, window=window, gate_sigma=gate_sigma)


def is_capture(k: int) -> bool:
    return math.floor(k * 30 / 1000) > math.floor((k - 1) * 30 / 1000)


def scenario(model, n=700, seed=0, sigma_w=None):
    """Truth from the filter's own model with force noise, and noisy sensors."""
    rng = np.random.default_rng(seed)
    gamma1 = model.g0 + model.g1
    sigma_w = math.sqrt(model.q[3, 3]) / abs(gamma1[3]) if sigma_w is None else sigma_w
    force = np.zeros(n + 1)
    force[1:] = 40 * np.sin(np.arange(1, n + 1) * 0.013) + rng.normal(0, 5, n)
    x0 = rng.multivariate_normal(np.zeros(model.n), initial_covariance(model))
    truth = [x0]
    # the disturbance's random walk, drawn from its own generator (the 4-state draws stay as they were)
    walk = np.random.default_rng(seed + 10_000).normal(0.0, math.sqrt(model.q[-1, -1]), n + 1)
    for k in range(1, n + 1):
        x = model.phi @ truth[-1] + model.g0 * force[k - 1] + model.g1 * force[k] + gamma1 * rng.normal(0, sigma_w)
        if model.n == 5:
            x[4] += walk[k]
        truth.append(x)
    truth = np.array(truth)
    enc = truth[:, 0] + rng.normal(0, math.sqrt(model.r_encoder), n + 1)
    acc = truth @ model.h_accel + model.d_accel * force + rng.normal(0, math.sqrt(model.r_accel), n + 1)
    frames = {k: truth[k, 1] + rng.normal(0, math.sqrt(model.r_camera)) for k in range(1, n + 1) if is_capture(k)}
    return {"n": n, "truth": truth, "enc": enc, "acc": acc, "force": force, "frames": frames}


def run_oracle(model, data, fused: dict, skip_encoder=(), skip_accel=(), missing=()):
    n = model.n
    kf = KalmanFilter(dim_x=n, dim_z=1, dim_u=2)
    kf.F, kf.B, kf.Q = model.phi, np.column_stack([model.g0, model.g1]), model.q
    kf.x, kf.P = np.zeros(n), initial_covariance(model)
    h_encoder, h_camera = np.eye(n)[[0]], np.eye(n)[[1]]
    xs, Ps = [kf.x.copy()], [kf.P.copy()]
    for k in range(1, data["n"] + 1):
        kf.predict(u=np.array([data["force"][k - 1], data["force"][k]]))
        if k not in missing:
            if k not in skip_encoder:
                kf.update(np.array([data["enc"][k]]), R=np.array([[model.r_encoder]]), H=h_encoder)
            if k not in skip_accel:
                z = data["acc"][k] - model.d_accel * data["force"][k]
                kf.update(np.array([z]), R=np.array([[model.r_accel]]), H=model.h_accel.reshape(1, n))
        if k in fused:
            kf.update(np.array([fused[k]]), R=np.array([[model.r_camera]]), H=h_camera)
        xs.append(kf.x.copy())
        Ps.append(kf.P.copy())
    return np.array(xs), np.array(Ps)


def run_estimator(est, data, deliveries: dict, encoder=None, accel=None, force=None, missing=()):
    """``deliveries``: arrival tick → list of (capture tick, tip); the full state (``d`` too)."""
    P0 = initial_covariance(est.model)
    est.reset(np.zeros(est.n), P0, tick=0)
    enc = data["enc"] if encoder is None else encoder
    acc = data["acc"] if accel is None else accel
    frc = data["force"] if force is None else force
    xs, Ps, outcomes = [np.zeros(est.n)], [P0.copy()], []
    for k in range(1, data["n"] + 1):
        if k not in missing:
            est.step(k, enc[k], acc[k], frc[k])
        for capture, tip in deliveries.get(k, []):
            outcomes.append(est.add_camera(capture, tip))
        xs.append(np.array(est.x))
        Ps.append(est.covariance)
    return np.array(xs), np.array(Ps), outcomes


def nominal_deliveries(frames, delay=DELAY):
    out: dict = {}
    for capture, tip in frames.items():
        out.setdefault(capture + delay, []).append((capture, tip))
    return out


def settled_ticks(n, deliveries, missing=(), lost=(), expiry=DELAY + 6):
    """Ticks at which every frame captured so far has been delivered.

    ``lost`` are capture ticks the estimator expects but whose frame never
    comes in time: until their expiry it has (rightly) assumed they would.
    """
    arrival = {c: a for a, frames in deliveries.items() for c, _ in frames}
    ticks = []
    for k in range(1, n + 1):
        if k in missing or any(c <= k <= c + expiry for c in lost):
            continue
        if all(a <= k for c, a in arrival.items() if c <= k):
            ticks.append(k)
    return ticks


def assert_matches_oracle(ours, oracle, ticks, rtol=1e-9):
    (xs, Ps), (xo, Po) = ours, oracle
    assert len(ticks) > 50
    for k in ticks:
        scale_x = max(np.abs(xo[k]).max(), 1e-12)
        assert np.abs(xs[k] - xo[k]).max() <= rtol * scale_x, f"state differs at tick {k}"
        assert np.abs(Ps[k] - Po[k]).max() <= rtol * np.abs(Po[k]).max(), f"covariance differs at tick {k}"


def test_delayed_camera_fusion_equals_an_oracle_that_receives_frames_without_delay(model):
    data = scenario(model, seed=1)
    deliveries = nominal_deliveries(data["frames"])
    est = estimator(model)
    xs, Ps, outcomes = run_estimator(est, data, deliveries)
    oracle = run_oracle(model, data, data["frames"])
    assert_matches_oracle((xs, Ps), oracle, settled_ticks(data["n"], deliveries))
    # after the phase is learnt, frames are fused in O(1), not by replay
    assert outcomes.count(CameraOutcome.FUSED) >= len(outcomes) - 3
    assert est.stats["replays"] <= 3


def test_frames_arriving_out_of_order_give_the_oracle_result(model):
    data = scenario(model, seed=2)
    captures = sorted(data["frames"])
    deliveries = nominal_deliveries(data["frames"])
    c1, c2 = captures[6], captures[7]
    # c1 delayed until after c2 has arrived
    deliveries[c1 + DELAY].remove((c1, data["frames"][c1]))
    deliveries.setdefault(c2 + DELAY + 1, []).append((c1, data["frames"][c1]))
    est = estimator(model, window=80)
    xs, Ps, outcomes = run_estimator(est, data, deliveries)
    assert_matches_oracle((xs, Ps), run_oracle(model, data, data["frames"]), settled_ticks(data["n"], deliveries))
    assert CameraOutcome.DEFERRED in outcomes or CameraOutcome.REPLAYED in outcomes


def test_duplicate_frames_are_counted_and_ignored(model):
    data = scenario(model, seed=3)
    deliveries = nominal_deliveries(data["frames"])
    for arrival in list(deliveries):
        deliveries.setdefault(arrival + 2, []).extend(deliveries[arrival])
    est = estimator(model)
    xs, Ps, outcomes = run_estimator(est, data, deliveries)
    delivered_twice = [c for c in data["frames"] if c + DELAY + 2 <= data["n"]]
    assert outcomes.count(CameraOutcome.DUPLICATE) == len(delivered_twice)
    assert_matches_oracle((xs, Ps), run_oracle(model, data, data["frames"]), settled_ticks(data["n"], deliveries))


def test_a_frame_later_than_the_window_is_dropped_as_late(model):
    data = scenario(model, seed=4)
    late = sorted(data["frames"])[8]
    deliveries = nominal_deliveries({c: t for c, t in data["frames"].items() if c != late})
    deliveries.setdefault(late + 64 + 5, []).append((late, data["frames"][late]))
    est = estimator(model, window=64)
    xs, Ps, outcomes = run_estimator(est, data, deliveries)
    assert outcomes.count(CameraOutcome.LATE) == 1
    assert est.stats["camera_missing"] >= 1
    fused = {c: t for c, t in data["frames"].items() if c != late}
    ticks = settled_ticks(data["n"], nominal_deliveries(fused), lost=[late], expiry=est.expiry)
    assert_matches_oracle((xs, Ps), run_oracle(model, data, fused), ticks)


def test_a_frame_past_its_expiry_but_inside_the_window_is_fused_by_replay(model):
    data = scenario(model, seed=5)
    slow = sorted(data["frames"])[9]
    deliveries = nominal_deliveries({c: t for c, t in data["frames"].items() if c != slow})
    deliveries.setdefault(slow + 45, []).append((slow, data["frames"][slow]))
    est = estimator(model, window=64)
    xs, Ps, outcomes = run_estimator(est, data, deliveries)
    assert est.stats["camera_missing"] >= 1  # its speculative update was undone at expiry
    assert outcomes.count(CameraOutcome.REPLAYED) >= 2  # the first frame, and this one
    assert_matches_oracle((xs, Ps), run_oracle(model, data, data["frames"]), settled_ticks(data["n"], deliveries))


def test_an_outlier_frame_is_gated_counted_and_leaves_no_trace(model):
    data = scenario(model, seed=6)
    bad = sorted(data["frames"])[10]
    frames = dict(data["frames"])
    frames[bad] += 5e-3  # 5 mm off: > 100 standard deviations
    deliveries = nominal_deliveries(frames)
    est = estimator(model, gate_sigma=5.0)
    xs, Ps, outcomes = run_estimator(est, data, deliveries)
    assert outcomes.count(CameraOutcome.GATED) == 1
    assert est.stats["camera_gated"] == 1
    fused = {c: t for c, t in frames.items() if c != bad}
    assert_matches_oracle((xs, Ps), run_oracle(model, data, fused), settled_ticks(data["n"], deliveries))


def test_camera_missing_for_seconds_stops_speculation_and_resumes(model):
    data = scenario(model, n=3000, seed=7)
    gap = {c: t for c, t in data["frames"].items() if not 500 <= c < 2500}
    deliveries = nominal_deliveries(gap)
    est = estimator(model)
    absent_seen = False
    P0 = initial_covariance(model)
    xs, Ps = [np.zeros(model.n)], [P0.copy()]
    est.reset(np.zeros(model.n), P0, tick=0)
    for k in range(1, data["n"] + 1):
        est.step(k, data["enc"][k], data["acc"][k], data["force"][k])
        for capture, tip in deliveries.get(k, []):
            est.add_camera(capture, tip)
        absent_seen |= est.schedule.absent
        xs.append(np.array(est.x))
        Ps.append(est.covariance)
    assert absent_seen and not est.schedule.absent
    # three expected frames expire, then no more speculation during the gap
    assert est.stats["camera_missing"] == MultirateEstimator.MISSING_BEFORE_ABSENT
    assert est.healthy
    lost = [c for c in data["frames"] if 500 <= c < 2500]
    ticks = settled_ticks(data["n"], deliveries, lost=lost, expiry=est.expiry)
    assert_matches_oracle((np.array(xs), np.array(Ps)), run_oracle(model, data, gap), ticks)


def test_non_finite_inputs_are_rejected_without_corrupting_the_state(model):
    data = scenario(model, seed=8)
    enc, acc, force = data["enc"].copy(), data["acc"].copy(), data["force"].copy()
    enc[[50, 51, 300]] = np.nan
    acc[[60, 400]] = [np.inf, -np.inf]
    force[[200]] = np.nan
    frames = dict(data["frames"])
    deliveries = nominal_deliveries(frames)
    deliveries.setdefault(150, []).append((140, float("nan")))
    est = estimator(model)
    xs, Ps, outcomes = run_estimator(est, data, deliveries, encoder=enc, accel=acc, force=force)
    assert CameraOutcome.INVALID in outcomes
    assert est.healthy and np.all(np.isfinite(xs))
    # the oracle skips the same measurements and holds the force over the NaN
    held = dict(data)
    held["force"] = force.copy()
    held["force"][200] = held["force"][199]
    oracle = run_oracle(model, held, frames, skip_encoder={50, 51, 300}, skip_accel={60, 400})
    assert_matches_oracle((xs, Ps), oracle, settled_ticks(data["n"], deliveries))


def test_missing_sensor_ticks_are_predicted_through(model):
    data = scenario(model, seed=9)
    missing = {120, 121, 122, 333}
    # hold the force linear across the gap, as the estimator assumes
    force = data["force"].copy()
    force[120:123] = force[119] + (force[123] - force[119]) * np.arange(1, 4) / 4
    force[333] = (force[332] + force[334]) / 2
    held = dict(data)
    held["force"] = force
    deliveries = nominal_deliveries(data["frames"])
    est = estimator(model)
    xs, Ps, _ = run_estimator(est, held, deliveries, missing=missing)
    assert est.stats["missing_ticks"] == len(missing)
    oracle = run_oracle(model, held, data["frames"], missing=missing)
    assert_matches_oracle((xs, Ps), oracle, settled_ticks(data["n"], deliveries, missing))


def test_stale_and_repeated_sensor_ticks_are_ignored(model):
    est = estimator(model)
    est.reset(np.zeros(model.n), initial_covariance(model), tick=0)
    est.step(5, 0.0, 0.0, 0.0)
    before = (est.state, est.covariance.copy())
    est.step(5, 1.0, 1.0, 1.0)
    est.step(3, 1.0, 1.0, 1.0)
    assert est.stats["stale_sensor"] == 2
    assert est.state == before[0] and np.array_equal(est.covariance, before[1])


def test_future_capture_ticks_are_refused(model):
    est = estimator(model)
    est.reset(np.zeros(model.n), initial_covariance(model), tick=0)
    est.step(1, 0.0, 0.0, 0.0)
    assert est.add_camera(10, 0.0) == CameraOutcome.FUTURE


def test_covariance_stays_symmetric_positive_definite_over_a_long_run(model):
    data = scenario(model, n=20_000, seed=10)
    est = estimator(model, gate_sigma=5.0)
    est.reset(np.zeros(model.n), initial_covariance(model), tick=0)
    deliveries = nominal_deliveries(data["frames"])
    for k in range(1, data["n"] + 1):
        est.step(k, data["enc"][k], data["acc"][k], data["force"][k])
        for capture, tip in deliveries.get(k, []):
            est.add_camera(capture, tip)
        if k % 997 == 0:
            P = est.covariance
            assert np.array_equal(P, P.T)
            scipy.linalg.cholesky(P)  # raises if not positive definite
    assert est.healthy


def test_nees_and_nis_are_within_their_95_percent_chi_square_bounds(model):
    """Monte Carlo consistency: 40 runs of 400 ticks from the filter's own model."""
    runs, n = 40, 400
    nees, nis_e, nis_a = [], [], []
    for seed in range(runs):
        data = scenario(model, n=n, seed=100 + seed)
        deliveries = nominal_deliveries(data["frames"])
        est = estimator(model)
        est.reset(np.zeros(model.n), initial_covariance(model), tick=0)
        settled = settled_ticks(n, deliveries)
        checkpoints = {min(t for t in settled if t >= target) for target in (200, 300, 380)}
        for k in range(1, n + 1):
            est.step(k, data["enc"][k], data["acc"][k], data["force"][k])
            if k > 50:
                nis_e.append(est.last_nis["encoder"])
                nis_a.append(est.last_nis["accel"])
            for capture, tip in deliveries.get(k, []):
                est.add_camera(capture, tip)
            if k in checkpoints:
                error = np.array(est.x) - data["truth"][k]
                nees.append(float(error @ np.linalg.solve(est.covariance, error)))
    dof = model.n * len(nees)
    lo, hi = scipy.stats.chi2.ppf([0.025, 0.975], dof) / len(nees)
    assert len(nees) >= runs
    assert lo <= np.mean(nees) <= hi
    for values in (nis_e, nis_a):
        lo, hi = scipy.stats.chi2.ppf([0.025, 0.975], len(values)) / len(values)
        assert lo <= np.mean(values) <= hi


def test_predict_carries_the_estimate_forward_with_the_given_forces(model):
    est = estimator(model)
    x = np.array([0.001, 0.0011, 0.01, 0.012, 3.0][: model.n])  # with d = 3 N on the base
    est.reset(x, initial_covariance(model), tick=0, force=5.0)
    forces = [10.0, -20.0, 30.0]
    previous = 5.0
    for f in forces:
        x = model.phi @ x + model.g0 * previous + model.g1 * f
        previous = f
    np.testing.assert_allclose(est.predict(forces), x[:4], rtol=1e-12)
    assert est.predict([]) == est.state


def test_built_estimator_uses_the_configured_variances_force_noise_and_disturbance_walk(config):
    est = build_estimator(config)
    m, e = est.model, config.estimator
    assert (m.r_encoder, m.r_accel, m.r_camera) == e.measurement_variances
    assert m.n == 5 and e.disturbance_noise > 0.0
    gamma1 = (m.g0 + m.g1)[:4]
    dt = config.rates.control_period
    np.testing.assert_allclose(m.q[:4, :4], np.outer(gamma1, gamma1) * e.input_noise**2)
    assert m.q[4, 4] == pytest.approx(e.disturbance_noise**2 * dt) and not m.q[:4, 4].any()
    # d acts where the reported force acts, is held over the tick, and is seen by the accelerometer as F is
    np.testing.assert_array_equal(m.phi[:4, 4], gamma1)
    np.testing.assert_array_equal(m.phi[4], [0.0, 0.0, 0.0, 0.0, 1.0])
    assert m.g0[4] == m.g1[4] == 0.0 and m.h_accel[4] == m.d_accel
    assert m.disturbance_variance == e.disturbance_initial**2
    assert est.expiry > DELAY and est.expiry < est.window


def test_filter_model_input_columns_integrate_a_linear_force_ramp_exactly(config, model):
    """g0 F(k) + g1 F(k+1) equals the exact response to a force ramping linearly."""
    from rasidctl.method.model import pendulum_state_space

    ss = pendulum_state_space(config.plant)
    f0, f1, dt = 12.0, -30.0, config.rates.control_period
    sol = scipy.integrate.solve_ivp(
        lambda t, x: ss.A @ x + ss.B[:, 0] * (f0 + (f1 - f0) * t / dt), (0, dt), np.zeros(4), rtol=1e-12, atol=1e-16
    )
    np.testing.assert_allclose((model.g0 * f0 + model.g1 * f1)[:4], sol.y[:, -1], rtol=1e-7, atol=1e-15)



def test_the_camera_schedule_cache_answers_exactly_as_the_formula():
    """A camera at a hidden phase: its frames arrive ``delay`` ticks after
    capture and are observed then (the phase estimate moves); the estimator
    asks every tick, and sometimes again for older ticks (a replay)."""
    from hypothesis import given, settings, strategies as st

    from rasidctl.estimator.multirate import CameraSchedule

    def formula(schedule, tick):
        phase = schedule.origin + 0.5 * (schedule.lo + schedule.hi)
        m = round((tick - phase) / schedule.period)
        return math.ceil(phase + m * schedule.period - 1e-9) == tick

    @settings(max_examples=200, deadline=None)
    @given(period=st.floats(2.5, 60.0), phase=st.floats(0.0, 1.0), delay=st.integers(0, 40),
           replays=st.lists(st.integers(1, 30), max_size=20), drift=st.floats(-0.01, 0.01))
    def check(period, phase, delay, replays, drift):
        true_period = period * (1.0 + drift)  # the camera's clock need not match ours
        captures = [math.ceil((phase + m) * true_period) for m in range(1, 40)]
        arrivals = {c + delay: c for c in captures}
        schedule = CameraSchedule(period)
        schedule.observe(captures[0])
        replay_at = {captures[0] + 5 * (i + 1): back for i, back in enumerate(replays)}
        for tick in range(captures[0] + 1, captures[-1] + delay + 1):
            if tick in arrivals:
                schedule.observe(arrivals[tick])
            assert schedule.expects(tick) == formula(schedule, tick), tick
            if tick in replay_at:  # a replay asks again for the ticks since an older one
                for old in range(tick - replay_at[tick], tick + 1):
                    assert schedule.expects(old) == formula(schedule, old), (tick, old)

    check()


def test_preparing_the_prior_covariance_ahead_changes_no_bit_of_the_estimate(model):
    """The daemon computes Φ P Φᵀ + Q after its write (prepare_next); with
    camera frames, out-of-order arrivals and replays in between, the estimate
    and covariance must be exactly those of the plain filter."""
    data = scenario(model, seed=4)
    deliveries = nominal_deliveries(data["frames"])
    captures = sorted(data["frames"])
    late = captures[5]  # one frame arrives late: it is fused by a replay
    deliveries = {a: [f for f in fs if f[0] != late] for a, fs in deliveries.items()}
    deliveries.setdefault(late + DELAY + 4, []).append((late, data["frames"][late]))
    plain, ahead = estimator(model), estimator(model)
    for est in (plain, ahead):
        est.reset(np.zeros(model.n), initial_covariance(model), tick=0)
    for k in range(1, data["n"] + 1):
        for est in (plain, ahead):
            est.step(k, data["enc"][k], data["acc"][k], data["force"][k])
        ahead.prepare_next()
        for capture, tip in deliveries.get(k, []):
            plain.add_camera(capture, tip)
            ahead.add_camera(capture, tip)
        assert ahead.x == plain.x and ahead.P == plain.P, f"differs at tick {k}"
    assert ahead.stats["replays"] >= 1


def test_a_gap_longer_than_the_history_reinitialises_in_constant_work_from_the_encoder(default_config):
    from rasidctl.estimator import build_estimator

    est = build_estimator(default_config)
    est.reset((0.0, 0.0, 0.0, 0.0), tick=0)
    for tick in range(1, 200):
        est.step(tick, 0.0, 0.0, 0.0, 0.0)
        if tick % 33 == 0:
            est.add_camera(tick - 25, 0.0)
    est.step(2_000_200, 0.004, 0.0, 0.0, 0.0)  # two million ticks later: no loop over the gap
    assert est.tick == 2_000_200 and est.stats["reinitialised"] == 1
    assert est.state[0] == 0.004 and est.state[1] == 0.004
    assert est.stats["missing_ticks"] == 0 and est.healthy
    assert est.add_camera(150, 0.0).value == "late"  # from before the gap: dropped, no exception
    est.step(2_000_201, 0.004, 0.0, 0.0, 0.0)
    assert est.healthy


def test_a_pending_capture_pushed_out_of_the_history_is_dropped_not_raised(default_config):
    """Regression (issue 13): a stall of ~63 ticks made the replay's lookup raise StopIteration."""
    from rasidctl.estimator import build_estimator

    est = build_estimator(default_config)
    est.reset((0.0, 0.0, 0.0, 0.0), tick=0)
    for tick in range(1, 120):
        est.step(tick, 0.0, 0.0, 0.0, 0.0)
        if tick % 33 == 0:
            est.add_camera(tick - 25, 0.0)
    est.step(120 + 62, 0.0, 0.0, 0.0, 0.0)  # 62 missing ticks: predicted through, captures expire
    assert est.healthy and est.tick == 182


def test_the_disturbance_state_finds_a_constant_force_the_drive_does_not_report(config):
    """The base feels 8 N more than reported (friction, cogging, k_f): the 5-state
    filter estimates it within 1 N and its tip estimate is several times closer than
    the paper's 4-state filter's, which explains the force by nothing (no camera here)."""
    five = build_estimator(config)
    four = build_estimator(load_config(overrides=[("test", PAPER_FILTER)]))
    assert (five.n, four.n) == (5, 4)
    m, n, unreported = five.model, 3000, 8.0
    rng = np.random.default_rng(42)
    phi = m.phi[:4, :4]
    truth = np.zeros(4)
    force = 30.0 * np.sin(np.arange(n + 1) * 0.004)
    errors = {5: [], 4: []}
    for est in (five, four):
        est.reset(np.zeros(4), tick=0)
    for k in range(1, n + 1):
        truth = phi @ truth + m.g0[:4] * (force[k - 1] + unreported) + m.g1[:4] * (force[k] + unreported)
        encoder = round((truth[0] + rng.normal(0, 1e-6)) / 1e-6) * 1e-6
        accel = m.h_accel[:4] @ truth + m.d_accel * (force[k] + unreported) + rng.normal(0, 0.05)
        for est in (five, four):
            est.step(k, encoder, accel, force[k])
            if k > n // 2:
                errors[est.n].append(abs(est.state[1] - truth[1]))
    assert five.disturbance == pytest.approx(unreported, abs=1.0)
    assert four.disturbance == 0.0
    assert five.healthy and four.healthy
    rms = {n: float(np.sqrt(np.mean(np.square(e)))) for n, e in errors.items()}
    assert rms[5] < 0.33 * rms[4], rms
