"""The time-optimal jerk-limited stop (rasidctl.method.stopping) against closed forms and ruckig.

ruckig (the reference for time-optimal jerk-limited motion from an arbitrary
state) is run in its velocity control interface with target velocity and
acceleration 0, the same problem as :func:`plan_stop`.

Tolerance against ruckig.  Both evaluate the same closed form in double
precision; where the profile is well conditioned they agree to ~1e-15
(relative).  Near the boundary between the two jerk directions (the velocity
left after ramping the acceleration straight to zero, ``v_z``, close to 0)
the peak acceleration is ``p = sqrt(h)`` with ``h`` a difference of two
rounded terms of size ``a_b² + 2 j_max |v_b|``: a rounding ``δh`` moves ``p``
by up to ``sqrt(δh)`` and the duration by ``2 sqrt(δh) / j_max`` -- the
problem itself is ill-conditioned there (a change of ``v0`` in its last bit
does the same), and ruckig's brake adds 2.2e-14 s (shifting ``h`` by about
``a_max j_max 2.2e-14``).  So durations must agree within

    tol_T = 2 sqrt(16 eps (a_b² + 2 j_max |v_b|) + 4.4e-14 a_max j_max) / j_max + 1e-12 (1 + T),

which is ~1e-15 s away from that boundary and up to ~1e-8 relative on it.  A
time shift ``tol_T`` of a jerk switch moves a sampled state by at most
``V tol_T`` (position), ``A tol_T`` (velocity) and ``2 j_max tol_T``
(acceleration), with ``V``, ``A`` the largest speed and acceleration of the
stop; those, plus 1e-12 of the state's scale for rounding, bound the sampled
comparison.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from ruckig import ControlInterface, InputParameter, Result, Ruckig, Trajectory

from rasidctl.errors import RasidctlError
from rasidctl.method.stopping import MAX_TICKS, StopPlanError, plan_stop, stop_distance, stop_extent

EPS = float(np.finfo(float).eps)

# ----------------------------------------------------------------- helpers


def ruckig_stop(x0, v0, a0, amax, jmax) -> Trajectory:
    """ruckig's time-optimal stop: velocity interface, target v = a = 0."""
    inp = InputParameter(1)
    inp.control_interface = ControlInterface.Velocity
    inp.current_position = [x0]
    inp.current_velocity = [v0]
    inp.current_acceleration = [a0]
    inp.target_velocity = [0.0]
    inp.target_acceleration = [0.0]
    inp.max_acceleration = [amax]
    inp.max_jerk = [jmax]
    traj = Trajectory(1)
    result = Ruckig(1).calculate(inp, traj)
    assert result == Result.Working, result
    return traj


def after_brake(v0, a0, amax, jmax):
    """The state ``(v_b, a_b)`` once ``|a|`` is back within ``amax`` (by hand)."""
    if abs(a0) <= amax:
        return v0, a0
    tb = (abs(a0) - amax) / jmax
    return v0 + a0 * tb - math.copysign(jmax, a0) * tb * tb / 2, math.copysign(amax, a0)


def ruckig_corner(v0, a0, amax, jmax) -> bool:
    """``|a_b| = amax`` (``|a0| ≥ amax``) with ``v_z ≈ 0``: both boundaries at once.

    ruckig 0.19.4 raises "error in step 1" for some of these states (found by
    hypothesis, e.g. ``v0 = -0.0024130798778701644, a0 = amax = 7, jmax =
    10153``, or after a brake ``v0 = -43013.95348837435, a0 = 170, amax = 57,
    jmax = 0.3359375``): its profile checks reject both candidate profiles
    there.  The ruckig comparisons leave these states out; the corner is
    tested by hand in ``test_corner_of_both_boundaries_is_a_single_ramp_to_zero``.
    It also raises for states that are not zero but below ~1e-150 (found by
    hypothesis: ``v0 = -1.55e-316, a0 = 2.8e-158``, where squares underflow);
    those are left out too (our planner treats them as the rest they are).
    """
    vb, ab = after_brake(v0, a0, amax, jmax)
    vz = vb + ab * abs(ab) / (2 * jmax)
    if 0.0 < abs(v0) < 1e-150 or 0.0 < abs(a0) < 1e-150:
        return True
    return abs(a0) >= amax and abs(vz) <= 1e-9 * (abs(vb) + amax * amax / jmax)


def duration_tolerance(v0, a0, amax, jmax, duration):
    vb, ab = after_brake(v0, a0, amax, jmax)
    dh = 16 * EPS * (ab * ab + 2 * jmax * abs(vb)) + 4.4e-14 * amax * jmax
    return 2 * math.sqrt(dh) / jmax + 1e-12 * (1 + duration)


def scales(p):
    """Scales of acceleration, velocity and position for rounding bounds.

    Besides the largest values, a time is known to ``eps T`` only (segment
    starts are cumulative sums), which moves ``a`` by ``j_max eps T``, ``v`` by
    ``A eps T`` and ``x`` by ``V eps T``: the ``T`` terms.
    """
    peak = max(p.amax, abs(p.accelerations[0]))
    acc = peak + p.jmax * p.duration
    vel = max(abs(v) for v in p.velocities) + peak * peak / p.jmax + acc * p.duration
    pos = abs(p.start) + abs(p.distance) + vel * p.duration
    return acc, vel, pos


def cubic_end(p, i):
    """State at the end of segment ``i`` from its start state and jerk."""
    tau = p.times[i + 1] - p.times[i]
    x, v, a, j = p.positions[i], p.velocities[i], p.accelerations[i], p.jerks[i]
    return (x + v * tau + a * tau**2 / 2 + j * tau**3 / 6, v + a * tau + j * tau**2 / 2, a + j * tau)


limits = st.tuples(st.floats(0.05, 50.0), st.floats(0.5, 5000.0))


@st.composite
def stop_cases(draw):
    """(x0, v0, a0, amax, jmax): rest, v0 = 0, a0 = 0, |a0| = amax, |a0| > amax, v_z ≈ 0."""
    amax, jmax = draw(limits)
    x0 = draw(st.one_of(st.just(0.0), st.floats(-1.0, 1.0)))
    a0 = draw(st.one_of(st.just(0.0), st.just(amax), st.just(-amax), st.floats(-3 * amax, 3 * amax)))
    kind = draw(st.sampled_from(["free", "zero", "boundary"]))
    if kind == "zero":
        v0 = 0.0
    elif kind == "boundary":  # v_z after the brake within a few ulps of 0: the ill-conditioned corner
        _, ab = after_brake(0.0, a0, amax, jmax)
        v_target = -ab * abs(ab) / (2 * jmax) * (1 + draw(st.floats(-1e-12, 1e-12)))
        tb = max(abs(a0) - amax, 0.0) / jmax
        v0 = v_target - a0 * tb + math.copysign(jmax, a0) * tb * tb / 2 if tb else v_target
    else:
        v0 = draw(st.floats(-5.0, 5.0))
    return x0, v0, a0, amax, jmax


# ------------------------------------------------------------ closed forms


def test_stop_from_constant_velocity_with_an_acceleration_plateau_matches_the_hand_formula():
    # v0 >= amax²/jmax: jerk -J for A/J, plateau at -A, jerk +J for A/J;
    # T = v0/A + A/J and, the velocity being point-symmetric about T/2, d = v0 T / 2
    v0, amax, jmax = 1.0, 5.0, 100.0
    p = plan_stop(0.2, v0, 0.0, amax, jmax)
    assert p.duration == pytest.approx(v0 / amax + amax / jmax, rel=1e-15)
    assert p.distance == pytest.approx(v0 * p.duration / 2, rel=1e-14)
    assert p.end == pytest.approx(0.2 + 0.125, rel=1e-14)
    assert p.jerks == (-jmax, 0.0, jmax)
    assert p.times[1:] == pytest.approx([0.05, 0.2, 0.25], rel=1e-14)
    assert p.accelerations[1] == -amax and p.brake_duration == 0.0


def test_stop_from_constant_velocity_without_a_plateau_matches_the_hand_formula():
    # v0 < amax²/jmax: the peak sqrt(v0 J) < A; T = 2 sqrt(v0/J), d = v0 T / 2
    v0, amax, jmax = -0.1, 5.0, 100.0
    p = plan_stop(0.0, v0, 0.0, amax, jmax)
    assert p.duration == pytest.approx(2 * math.sqrt(-v0 / jmax), rel=1e-15)
    assert p.distance == pytest.approx(v0 * p.duration / 2, rel=1e-14)
    assert p.jerks == (jmax, -jmax)
    assert p.accelerations[1] == pytest.approx(math.sqrt(-v0 * jmax), rel=1e-15)


def test_stop_from_acceleration_only_overshoots_velocity_as_the_hand_formula_says():
    # v0 = 0, a0 = a: the acceleration must cross to -a/√2 and come back, so
    # T = (1 + √2) a / J, peak velocity a²/(2J), x_end = (a³/J²)(1/3 + √2/4)
    a, amax, jmax = 3.0, 5.0, 100.0
    p = plan_stop(0.0, 0.0, a, amax, jmax)
    assert p.duration == pytest.approx((1 + math.sqrt(2)) * a / jmax, rel=1e-14)
    assert p.distance == pytest.approx(a**3 / jmax**2 * (1 / 3 + math.sqrt(2) / 4), rel=1e-13)
    assert p.accelerations[1] == pytest.approx(-a / math.sqrt(2), rel=1e-15)
    t = np.linspace(0.0, p.duration, 2001)
    _, v, _, _ = p.sample(t)
    assert v.max() == pytest.approx(a * a / (2 * jmax), rel=1e-6)
    assert np.all(v[1:-1] > 0.0)  # the velocity goes up and back, never below zero


def test_acceleration_beyond_the_limit_is_first_reduced_at_full_jerk():
    # a0 = 8 > amax = 5: jerk -J for (8 - 5)/J, then the stop from (v_b, 5)
    p = plan_stop(0.0, 0.2, 8.0, 5.0, 100.0)
    assert p.jerks[0] == -100.0
    assert p.brake_duration == pytest.approx(0.03, rel=1e-14)
    assert p.times[1] == p.brake_duration and p.accelerations[1] == 5.0
    vb, _ = after_brake(0.2, 8.0, 5.0, 100.0)
    rest = plan_stop(p.positions[1], vb, 5.0, 5.0, 100.0)
    assert p.duration == pytest.approx(p.brake_duration + rest.duration, rel=1e-14)
    assert p.end == pytest.approx(rest.end, rel=1e-14)


@pytest.mark.parametrize("v0, amax, jmax", [(-0.0024130798778701644, 7.0, 10153.0),
                                              (-0.14267690619858509, 51.0, 9115.0), (-0.125, 5.0, 100.0)])
def test_corner_of_both_boundaries_is_a_single_ramp_to_zero(v0, amax, jmax):
    # a0 = amax and v0 = -amax²/(2 jmax) (to rounding): ramp the acceleration straight
    # to zero, T = amax/jmax, x_end - x0 = v0 T + amax T²/2 - jmax T³/6 = -amax³/(6 jmax²)
    p = plan_stop(0.0, v0, amax, amax, jmax)
    tol = duration_tolerance(v0, amax, amax, jmax, amax / jmax)
    assert abs(p.duration - amax / jmax) <= tol
    assert abs(p.distance + amax**3 / (6 * jmax**2)) <= abs(v0) * tol + 1e-15
    for nearby in (v0 * (1 - 1e-9), v0 * (1 + 1e-9)):  # continuous across the corner
        assert abs(plan_stop(0.0, nearby, amax, amax, jmax).duration - p.duration) < 1e-4 * p.duration


def test_rest_state_gives_an_empty_profile_that_stays_put():
    p = plan_stop(0.03, 0.0, 0.0, 5.0, 100.0)
    assert (p.duration, p.distance, p.end, p.jerks) == (0.0, 0.0, 0.03, ())
    assert p.sample(0.0) == (0.03, 0.0, 0.0, 0.0)
    assert p.ticks(1000.0, 3) == [(0.03, 0.0, 0.0, 0.0)] * 3
    assert p.extent() == (0.03, 0.03)


def test_hard_braking_while_moving_turns_back_so_the_extent_is_not_start_or_end():
    # v0 = 0.1 forward, a0 = -5: the velocity crosses zero, goes negative and returns;
    # the highest position is at the crossing, beyond both start and end
    p = plan_stop(0.0, 0.1, -5.0, 5.0, 100.0)
    low, high = p.extent()
    t = np.linspace(0.0, p.duration, 20001)
    x, _, _, _ = p.sample(t)
    assert high > max(0.0, p.end) + 1e-4
    # the true maximum lies within dt/2 of a sample, where x is below it by <= amax (dt/2)²/2
    dt = t[1] - t[0]
    assert 0.0 <= high - x.max() <= 5.0 * dt * dt / 8 + 1e-15
    assert low == min(0.0, p.end) == x.min()


# --------------------------------------------------------------- properties


@settings(max_examples=300, deadline=None)
@given(stop_cases())
def test_profile_is_continuous_in_position_velocity_and_acceleration(case):
    p = plan_stop(*case)
    acc, vel, pos = scales(p)
    for i in range(len(p.jerks)):
        x, v, a = cubic_end(p, i)
        assert x == pytest.approx(p.positions[i + 1], abs=1e-11 * pos)
        assert v == pytest.approx(p.velocities[i + 1], abs=1e-11 * vel)
        assert a == pytest.approx(p.accelerations[i + 1], abs=1e-11 * acc)


@settings(max_examples=300, deadline=None)
@given(stop_cases())
def test_profile_respects_the_jerk_limit_and_the_acceleration_limit_after_the_brake(case):
    x0, v0, a0, amax, jmax = case
    p = plan_stop(*case)
    assert set(p.jerks) <= {-jmax, 0.0, jmax}
    t = np.concatenate([np.linspace(0.0, p.duration, 4001), np.array(p.times)])
    _, _, a, j = p.sample(t)
    assert np.all(np.abs(j) <= jmax)
    after = t >= p.brake_duration
    assert np.all(np.abs(a[after]) <= amax * (1 + 1e-12))
    assert np.all(np.abs(a[~after]) <= abs(a0))
    assert (p.brake_duration > 0.0) == (abs(a0) > amax)


@settings(max_examples=300, deadline=None)
@given(stop_cases())
def test_profile_ends_exactly_at_rest_and_rests_after_the_end(case):
    p = plan_stop(*case)
    assert (p.velocities[-1], p.accelerations[-1]) == (0.0, 0.0)
    assert p.end == p.start + p.distance
    assert p.sample(p.duration) == (p.end, 0.0, 0.0, 0.0)
    x, v, a, j = p.sample(np.array([p.duration, p.duration + 1.0, 1e9]))
    assert np.all(x == p.end) and np.all(v == 0.0) and np.all(a == 0.0) and np.all(j == 0.0)
    if p.jerks:  # the last cubic itself lands on v = a = 0 (to rounding)
        acc, vel, _ = scales(p)
        _, v_end, a_end = cubic_end(p, len(p.jerks) - 1)
        assert abs(v_end) <= 1e-11 * vel and abs(a_end) <= 1e-11 * acc


@settings(max_examples=400, deadline=None)
@given(stop_cases())
def test_duration_and_distance_match_ruckig(case):
    x0, v0, a0, amax, jmax = case
    assume(not ruckig_corner(v0, a0, amax, jmax))
    p = plan_stop(*case)
    traj = ruckig_stop(*case)
    tol = duration_tolerance(v0, a0, amax, jmax, p.duration)
    assert abs(p.duration - traj.duration) <= tol
    _, vel, pos = scales(p)
    x_end = traj.at_time(traj.duration)[0][0]
    assert abs(p.end - x_end) <= vel * tol + 1e-12 * pos


@settings(max_examples=300, deadline=None)
@given(stop_cases())
def test_sampled_trajectory_matches_ruckig_at_the_same_times(case):
    x0, v0, a0, amax, jmax = case
    assume(not ruckig_corner(v0, a0, amax, jmax))
    p = plan_stop(*case)
    traj = ruckig_stop(*case)
    tol = duration_tolerance(v0, a0, amax, jmax, p.duration)
    acc, vel, pos = scales(p)
    times = np.linspace(0.0, 1.2 * p.duration, 37)
    x, v, a, _ = p.sample(times)
    for k, t in enumerate(times):
        (rx,), (rv,), (ra,) = traj.at_time(float(t))
        assert abs(x[k] - rx) <= vel * tol + 1e-12 * pos
        assert abs(v[k] - rv) <= acc * tol + 1e-12 * vel
        assert abs(a[k] - ra) <= 2 * jmax * tol + 1e-12 * acc


@settings(max_examples=200, deadline=None)
@given(stop_cases())
def test_extent_matches_ruckig_position_extrema_and_dense_samples(case):
    _, v0, a0, amax, jmax = case
    assume(not ruckig_corner(v0, a0, amax, jmax))
    # ruckig's extrema (velocity interface) always include position 0: compare from x0 = 0
    p = plan_stop(0.0, v0, a0, amax, jmax)
    bound = ruckig_stop(0.0, v0, a0, amax, jmax).position_extrema[0]
    tol = duration_tolerance(v0, a0, amax, jmax, p.duration)
    _, vel, pos = scales(p)
    low, high = p.extent()
    assert abs(low - bound.min) <= vel * tol + 1e-12 * pos
    assert abs(high - bound.max) <= vel * tol + 1e-12 * pos
    x, _, _, _ = p.sample(np.linspace(0.0, p.duration, 2001))
    assert x.min() >= low - 1e-12 * pos and x.max() <= high + 1e-12 * pos


@settings(max_examples=300, deadline=None)
@given(stop_cases())
def test_stop_distance_equals_plan_stop_distance_and_duration_bit_for_bit(case):
    x0, v0, a0, amax, jmax = case
    p = plan_stop(*case)
    d, t = stop_distance(np.array([v0]), np.array([a0]), amax, jmax, with_duration=True)
    assert d[0] == p.distance and t[0] == p.duration
    assert plan_stop(x0 + 0.5, v0, a0, amax, jmax).distance == p.distance  # x0 does not enter


@settings(max_examples=200, deadline=None)
@given(stop_cases())
def test_mirrored_state_gives_the_mirrored_stop(case):
    x0, v0, a0, amax, jmax = case
    p, q = plan_stop(*case), plan_stop(-x0, -v0, -a0, amax, jmax)
    assert q.duration == p.duration and q.distance == -p.distance


@settings(max_examples=200, deadline=None)
@given(limits, st.floats(-2.0, 2.0), st.floats(-1.0, 1.0), st.floats(1e-6, 0.5), st.floats(1e-6, 0.5))
def test_stop_distance_grows_with_velocity_and_acceleration(lims, v, frac, dv, da):
    # so over a box |v| <= V, |a| <= A the worst case is its corner (V, A)
    amax, jmax = lims
    a = frac * amax
    d0, d_v, d_a = stop_distance(np.array([v, v + dv, v]), np.array([a, a, min(a + da * amax, amax)]),
                                 amax, jmax)
    rounding = 8 * EPS * abs(d0)
    assert d_v >= d0 - rounding and d_a >= d0 - rounding


def test_vectorised_stop_distance_handles_ten_thousand_states_and_keeps_their_shape():
    rng = np.random.default_rng(13)
    amax, jmax = 5.0, 100.0
    v = rng.uniform(-1.0, 1.0, (100, 100))
    a = rng.uniform(-1.5 * amax, 1.5 * amax, (100, 100))
    v[0, :10] = 0.0
    a[1, :10] = 0.0
    d, t = stop_distance(v, a, amax, jmax, with_duration=True)
    low, high = stop_extent(v, a, amax, jmax)
    assert d.shape == t.shape == low.shape == high.shape == (100, 100)
    for index in np.ndindex(v.shape):
        p = plan_stop(0.0, float(v[index]), float(a[index]), amax, jmax)
        assert d[index] == p.distance and t[index] == p.duration
    assert np.all(low <= np.minimum(d, 0.0)) and np.all(high >= np.maximum(d, 0.0))


def test_ticks_are_plain_float_tuples_equal_to_sample_and_rest_after_the_end():
    p = plan_stop(0.01, 0.414, 5.0, 5.0, 100.0)
    ticks = p.ticks(1000.0, 300, offset=0.002)
    assert len(ticks) == 300
    assert all(type(value) is float for tick in ticks for value in tick)
    for k in (0, 1, 57, 150, 207):
        assert ticks[k] == pytest.approx(p.sample(0.002 + k / 1000.0), rel=1e-15, abs=1e-18)
    n_moving = math.ceil((p.duration - 0.002) * 1000.0)
    assert all(tick == (p.end, 0.0, 0.0, 0.0) for tick in ticks[n_moving:])
    assert ticks[n_moving - 1] != (p.end, 0.0, 0.0, 0.0)
    assert p.ticks(1000.0, 0) == []


# --------------------------------------------------------------- validation


@pytest.mark.parametrize("name, value", [
    ("amax", 0.0), ("amax", -5.0), ("amax", math.nan), ("amax", math.inf), ("amax", "5"), ("amax", True),
    ("jmax", 0.0), ("jmax", -1.0), ("jmax", math.inf), ("jmax", None),
])
def test_plan_stop_refuses_limits_that_are_not_finite_and_positive(name, value):
    args = {"x0": 0.0, "v0": 0.1, "a0": 0.0, "amax": 5.0, "jmax": 100.0, name: value}
    with pytest.raises(StopPlanError, match=f"^{name} must be"):
        plan_stop(**args)


@pytest.mark.parametrize("name", ["x0", "v0", "a0"])
@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf, "0.1", None])
def test_plan_stop_refuses_states_that_are_not_finite_numbers(name, value):
    args = {"x0": 0.0, "v0": 0.1, "a0": 0.0, "amax": 5.0, "jmax": 100.0, name: value}
    with pytest.raises(StopPlanError, match=f"^{name} must be"):
        plan_stop(**args)


def test_stop_errors_belong_to_the_rasidctl_family_and_quote_at_most_80_characters():
    assert issubclass(StopPlanError, RasidctlError) and issubclass(StopPlanError, ValueError)
    with pytest.raises(StopPlanError) as info:
        plan_stop(0.0, "x" * 500, 0.0, 5.0, 100.0)
    assert len(str(info.value)) < 120


def test_a_stop_beyond_the_float_range_is_refused_not_returned_as_infinity():
    with pytest.raises(StopPlanError, match="float range"):
        plan_stop(0.0, 1e300, 0.0, 1e-300, 1e-300)
    with pytest.raises(StopPlanError, match="float range"):
        stop_distance(np.array([0.0, 1e300]), np.zeros(2), 1e-300, 1e-300)


def test_stop_distance_refuses_mismatched_shapes_and_non_finite_states():
    with pytest.raises(StopPlanError, match="differ in shape"):
        stop_distance(np.zeros(3), np.zeros(4), 5.0, 100.0)
    with pytest.raises(StopPlanError, match="finite"):
        stop_distance(np.array([0.0, math.nan]), np.zeros(2), 5.0, 100.0)
    with pytest.raises(StopPlanError, match="finite"):
        stop_extent(np.zeros(2), np.array([math.inf, 0.0]), 5.0, 100.0)
    with pytest.raises(StopPlanError, match="^jmax must be"):
        stop_distance(np.zeros(2), np.zeros(2), 5.0, -1.0)
    with pytest.raises(StopPlanError, match="numeric"):
        stop_distance(["a", "b"], np.zeros(2), 5.0, 100.0)


@pytest.mark.parametrize("t", [-1e-9, math.nan, math.inf, np.array([0.1, -0.1]), np.array([math.nan])])
def test_sample_refuses_negative_or_non_finite_times(t):
    p = plan_stop(0.0, 0.3, 0.0, 5.0, 100.0)
    with pytest.raises(StopPlanError, match="sample time"):
        p.sample(t)


@pytest.mark.parametrize("kwargs, match", [
    ({"rate_hz": 0.0, "count": 3}, "rate_hz"), ({"rate_hz": math.nan, "count": 3}, "rate_hz"),
    ({"rate_hz": 1000.0, "count": -1}, "count"), ({"rate_hz": 1000.0, "count": 2.5}, "count"),
    ({"rate_hz": 1000.0, "count": MAX_TICKS + 1}, "count"), ({"rate_hz": 1000.0, "count": True}, "count"),
    ({"rate_hz": 1000.0, "count": 3, "offset": -0.001}, "offset"),
    ({"rate_hz": 1000.0, "count": 3, "offset": math.inf}, "offset"),
])
def test_ticks_refuses_bad_rate_count_or_offset(kwargs, match):
    p = plan_stop(0.0, 0.3, 0.0, 5.0, 100.0)
    with pytest.raises(StopPlanError, match=f"^{match}"):
        p.ticks(**kwargs)
