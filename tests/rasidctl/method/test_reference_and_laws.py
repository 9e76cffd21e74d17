"""The model-based reference (flatness) and the choice of control law."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.integrate

from rasidctl.method.control import SetpointConverter
from rasidctl.errors import InputError
from rasidctl.method.laws import LAWS, build_law
from rasidctl.method.model import pendulum_state_space
from rasidctl.method.reference import plan_reference
from rasidctl.sim import simulate_config
from rasidctl.method.trajectory import resolve


@pytest.fixture(scope="module")
def trajectory(default_config):
    return resolve("55mm", default_config, cycles=1)


def test_paper_reference_is_the_tip_trajectory_for_every_state(default_config, trajectory):
    ref = plan_reference(trajectory, 1000.0, default_config.plant, "paper")
    t, x_d, v_d, _ = trajectory.sampled(1000.0)
    np.testing.assert_array_equal(ref.state, np.column_stack([x_d, x_d, v_d, v_d]))
    assert not np.any(ref.force)


def test_model_reference_force_makes_the_model_tip_follow_the_trajectory(default_config, trajectory):
    """Integrate Eq. 4 from X_d(0) with F_d (linear between ticks): x2 stays on x_d."""
    ref = plan_reference(trajectory, 1000.0, default_config.plant, "model")
    ss = pendulum_state_space(default_config.plant)
    t = ref.t

    def rhs(s, x):
        return ss.A @ x + ss.B[:, 0] * np.interp(s, t, ref.force)

    sol = scipy.integrate.solve_ivp(rhs, (0, t[-1]), ref.state[0], t_eval=t, rtol=1e-10, atol=1e-13, max_step=2e-4)
    tip_error = sol.y[1] - ref.state[:, 1]
    assert np.abs(tip_error).max() < 2e-6  # 2 µm over a 55 mm move, from sampling F_d alone
    np.testing.assert_allclose(sol.y[0], ref.state[:, 0], atol=5e-6)


def test_model_reference_bends_the_beam_against_the_acceleration(default_config, trajectory):
    ref = plan_reference(trajectory, 1000.0, default_config.plant, "model")
    lag = ref.state[:, 0] - ref.state[:, 1]
    _, _, _, a_d = trajectory.sampled(1000.0)
    accelerating = a_d > 4.0
    # the base leads the tip while accelerating forward (≈ 0.08 mm at 5 m/s²)
    assert np.all(lag[accelerating] > 0) and 5e-5 < lag.max() < 1.2e-4
    # at rest the base settles under the tip (the 52 Hz ringing of the tip
    # zeros, ζ = 0.05, has decayed to tens of nm after the 0.2 s dwell)
    assert abs(lag[-1]) < 1e-7 and abs(ref.force[-1]) < 0.1


def test_unknown_reference_mode_is_refused(default_config, trajectory):
    with pytest.raises(ValueError, match="unknown reference mode"):
        plan_reference(trajectory, 1000.0, default_config.plant, "magic")


def test_every_law_builds_and_an_unknown_one_is_refused(default_config, trajectory):
    for name in LAWS:
        law = build_law(default_config, name, trajectory)
        assert len(law.reference) == 1132
    with pytest.raises(InputError, match="unknown controller"):
        build_law(default_config, "mpc", trajectory)


def test_ours_beats_half_the_papers_pd_baseline_robustly_at_level3_on_the_drive_loop(default_config):
    """The goal of the project, offline: tip MSE of vsc ≤ 0.5 × pd-paper at nominal,
    +10.5 % and +15.8 % tip mass, on estimates, with the drive's PD loop."""
    trajectory = resolve("55mm", default_config)
    for factor in (1.0, 1.105, 1.158):
        plant = default_config.plant.scaled(m2=factor)
        ours = simulate_config(default_config, 3, trajectory, plant, "rasid", controller="vsc").metrics
        pd = simulate_config(default_config, 3, trajectory, plant, "rasid", controller="pd-paper").metrics
        assert not ours["diverged"]
        assert ours["tip_mse_mm2"] <= 0.5 * pd["tip_mse_mm2"]


def test_the_model_reference_cuts_the_papers_error_at_least_fourfold_at_level3(default_config):
    """Same surface and gains, same estimator: the flat reference with
    feed-forward (ours) against [x_d x_d v_d v_d] (the paper's)."""
    trajectory = resolve("55mm", default_config)
    ours = simulate_config(default_config, 3, trajectory, None, "rasid", controller="vsc").metrics
    paper = simulate_config(default_config, 3, trajectory, None, "rasid", controller="vsc-paper").metrics
    assert ours["tip_mse_mm2"] * 4 <= paper["tip_mse_mm2"]


# ---------------------------------------------------------------- the drive's PD alone: on-time references


def test_on_time_lead_is_the_tick_less_one_pd_substep(default_config):
    import dataclasses

    from rasidctl.config import Rates
    from rasidctl.method.pd_reference import on_time_lead

    assert on_time_lead(default_config.rates) == pytest.approx(0.9e-3, abs=1e-15)
    assert on_time_lead(Rates(control_hz=1000.0, pd_hz=1000.0)) == 0.0
    assert on_time_lead(dataclasses.replace(default_config.rates, pd_hz=4000.0)) == pytest.approx(0.75e-3)


def test_rigid_rows_hold_the_tip_of_the_tick_and_base_and_force_of_the_lead(default_config, trajectory):
    from rasidctl.method.pd_reference import plan_on_time

    lead, mass, damping = 0.9e-3, 10.0, 3.0
    ref = plan_on_time(trajectory, 1000.0, default_config.plant, lead, "rigid", mass=mass, damping=damping)
    t, x_d, v_d, a_d = trajectory.sampled(1000.0)
    x, v, a, _ = trajectory.sample(t + lead)
    np.testing.assert_array_equal(ref.state, np.column_stack([x, x_d, v, v_d]))
    np.testing.assert_array_equal(ref.force, mass * a + damping * v)
    assert ref.mode == "rigid" and ref.lead == lead and ref.tip_accel is a_d or np.array_equal(ref.tip_accel, a_d)


def rigid_mass(mass):
    from rasidctl.method.model import StateSpace

    A = np.zeros((4, 4))
    A[0, 2] = A[1, 3] = 1.0
    return StateSpace(A, np.array([[0.0], [0.0], [1 / mass], [1 / mass]]), np.eye(3, 4), np.zeros((3, 1)))


@pytest.mark.parametrize("lead, mass, worst_um", [(0.9e-3, 10.55, 2.0), (0.0, 10.55, None), (0.9e-3, 0.0, None)])
def test_setpoint_on_time_with_feedforward_puts_a_rigid_mass_on_its_reference(default_config, trajectory, lead,
                                                                               mass, worst_um):
    """The derivation of pd_reference on the drive's own PD law (10 kHz, setpoint
    interpolation): a rigid 10.55 kg mass whose base is to follow x_d stays on it within
    2 µm; one tick late (no lead) or without the force feed-forward it is off by ~0.37 mm."""
    from rasidctl.method.control import FeedForwardPD
    from rasidctl.method.pd_reference import plan_on_time
    from rasidctl.sim.plants import SetpointInterpolatingPD

    cfg = default_config
    ref = plan_on_time(trajectory, 1000.0, cfg.plant, lead, "rigid", mass=mass)
    plant = SetpointInterpolatingPD(rigid_mass(10.55), cfg.pd, 1e-3, cfg.rates.pd_substeps, 1e9)
    controller = FeedForwardPD(SetpointConverter(cfg.pd.kp, cfg.pd.kd, 1e-3), 1e9)
    plant.reset((0.0,) * 4)
    controller.reset(0.0)
    state, errors = plant.state, []
    for row, force in ref.rows():
        errors.append(state[0] - row[1])
        state = plant.advance(*controller.step(state, row, force))
    worst = 1e6 * np.max(np.abs(errors))
    if worst_um is not None:
        assert worst < worst_um
    else:
        assert 300.0 < worst < 450.0


def test_model_rows_are_the_model_reference_of_the_trajectory_advanced_by_the_lead(default_config, trajectory):
    from rasidctl.method.pd_reference import plan_on_time
    from rasidctl.method.trajectory import Segments, Trajectory

    lead = 0.9e-3
    ref = plan_on_time(trajectory, 1000.0, default_config.plant, lead, "model")
    seg = trajectory.segments
    advanced = Trajectory(Segments(seg.t0 - lead, seg.p0, seg.v0, seg.a0, seg.jerk))  # x_d(t + L)
    model = plan_reference(advanced, 1000.0, default_config.plant, "model")
    n = len(model)
    assert n == len(ref) - 1
    np.testing.assert_allclose(ref.state[:n, [0, 2]], model.state[:, [0, 2]], rtol=0, atol=1e-12)
    np.testing.assert_allclose(ref.force[:n], model.force, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(ref.state[:, [1, 3]], np.column_stack(trajectory.sampled(1000.0)[1:3]))
    assert ref.mode == "model" and ref.lead == lead


def test_closed_loop_rows_hold_the_model_state_of_the_tick_and_the_force_of_the_lead(default_config, trajectory):
    """vsc and lqr on time: the state the estimate is compared with is the model reference's
    own (same tick), only the force is that of t + L -- the ff rows' force; lead 0 gives the
    model reference itself."""
    from rasidctl.method.pd_reference import plan_closed_loop, plan_on_time

    lead = 0.9e-3
    ref = plan_closed_loop(trajectory, 1000.0, default_config.plant, lead)
    model = plan_reference(trajectory, 1000.0, default_config.plant, "model")
    ff = plan_on_time(trajectory, 1000.0, default_config.plant, lead, "model")
    np.testing.assert_array_equal(ref.state, model.state)
    np.testing.assert_array_equal(ref.force, ff.force)
    assert np.max(np.abs(ref.force - model.force)) > 1.0  # the lead matters: Ḟ L at the jerk phases
    assert ref.mode == "model" and ref.lead == 0.0 and ref.flat.state_now
    at_zero = plan_closed_loop(trajectory, 1000.0, default_config.plant, 0.0)
    np.testing.assert_allclose(at_zero.force, model.force, rtol=0, atol=1e-9)


def _on_time_reference(kind, trajectory, plant):
    from rasidctl.method.pd_reference import plan_closed_loop, plan_on_time

    if kind == "closed-loop":
        return plan_closed_loop(trajectory, 1000.0, plant, 0.9e-3)
    return plan_on_time(trajectory, 1000.0, plant, 0.9e-3, kind, mass=10.55)


@pytest.mark.parametrize("kind", ["rigid", "model", "closed-loop"])
def test_continuing_along_the_same_trajectory_gives_the_moves_rows(default_config, trajectory, kind):
    """The controlled stop's continuation: along x_d itself it reproduces the planned rows
    (the lead bridged by the Taylor polynomial of the tip reference, exact on its constant-
    jerk segments; at a jerk switch the force is off by at most m Δj L ≈ 1 N)."""
    ref = _on_time_reference(kind, trajectory, default_config.plant)
    start = 260  # accelerating
    cont = ref.flat.continued(start)
    steps = cont.SUBSTEPS
    base_errors, force_errors = [], []
    for k in range(start, start + 80):
        t = k / 1000.0
        x, v, a, _ = trajectory.sample(np.array([t]))
        row, force = cont.row(float(x[0]), float(v[0]), float(a[0]))
        base_errors.append(abs(row[0] - ref.state[k, 0]))
        force_errors.append(abs(force - ref.force[k]))
        assert (row[1], row[3]) == (pytest.approx(ref.state[k, 1], abs=1e-15), pytest.approx(ref.state[k, 3]))
        cont.advance(trajectory.sample(t + np.arange(steps + 1) / (1000.0 * steps))[0].tolist())
    assert max(base_errors) < 5e-8 and np.median(base_errors) < 1e-11
    assert max(force_errors) < 3.0 and np.median(force_errors) < 1e-6


def test_continuing_along_another_profile_starts_on_the_move_and_blends_onto_its_own(default_config, trajectory):
    """At the switch the stop's base reference and force start where the move's are (no
    setpoint jump, e.g. from a shaped command to the tip reference) and are the stop's own
    after OnTimeContinuation.BLEND."""
    from rasidctl.method.pd_reference import OnTimeContinuation, plan_on_time

    ref = plan_on_time(trajectory, 1000.0, default_config.plant, 0.9e-3, "rigid", mass=10.55)
    shifted = ref.state[:, 0] + 3e-4  # as if the move's base reference were a shaped command 0.3 mm ahead
    cont = OnTimeContinuation(1000.0, 0.9e-3, shifted, ref.force + 4.0, None, 10.55, 0.0).continued(300)
    rows = [cont.row(0.02 + 0.1 * i / 1000.0, 0.1, 0.0) for i in range(80)]  # a different profile
    base = np.array([row[0] for row, _ in rows])
    own = 0.02 + 0.1 * np.arange(80) / 1000.0 + 0.1 * 0.9e-3
    assert base[0] == pytest.approx(shifted[300], abs=1e-15) and rows[0][1] == pytest.approx(ref.force[300] + 4.0)
    blend = int(OnTimeContinuation.BLEND * 1000)
    np.testing.assert_allclose(base[blend:], own[blend:], rtol=0, atol=1e-15)
    assert all(force == 0.0 for _, force in rows[blend:])
    offset = shifted[300] - own[0]
    assert np.max(np.abs(np.diff(base - own))) < 1.9 * abs(offset) / blend  # the smoothstep's 1.875 |δ| / n


# ---------------------------------------------------------------- the laws


def test_the_competitors_are_laws_of_the_drives_pd_with_their_parameters(default_config, trajectory):
    import dataclasses

    from rasidctl.method.control import FeedForwardPD, PDPassThrough
    from rasidctl.method.laws import feedforward_mass, shaper_mode
    from rasidctl.method.shaping import pd_beam_mode

    assert set(LAWS) >= {"pd", "pd-paper", "ff", "shaper-zv", "shaper-zvd", "shaper-ei", "shaper-mzv"}
    assert isinstance(build_law(default_config, "pd-paper", trajectory).controller, PDPassThrough)
    assert feedforward_mass(default_config) == pytest.approx(default_config.plant.m1 + default_config.plant.m2)
    assert shaper_mode(default_config) == pd_beam_mode(default_config.plant, default_config.pd)
    for name in ("pd", "ff", "shaper-zv", "shaper-zvd", "shaper-ei", "shaper-mzv"):
        law = build_law(default_config, name, trajectory)
        assert isinstance(law.controller, FeedForwardPD) and law.reference.lead == pytest.approx(0.9e-3)
    control = dataclasses.replace(default_config.control, pd_accel_ff=7.0, pd_velocity_ff=2.0,
                                  shaper_hz=30.0, shaper_damping=0.05)
    cfg = dataclasses.replace(default_config, control=control)
    pd = build_law(cfg, "pd", trajectory).reference
    t = pd.t
    _, v, a, _ = trajectory.sample(t + pd.lead)
    np.testing.assert_allclose(pd.force, 7.0 * a + 2.0 * v, rtol=0, atol=1e-12)
    law = build_law(cfg, "shaper-ei", trajectory)
    assert (law.shaper.name, law.shaper.frequency, law.shaper.damping) == ("ei", 30.0, 0.05)
    # the daemon plays the shaped command's base reference; the tip is scored against x_d
    np.testing.assert_array_equal(law.reference.state[:, 1], trajectory.sampled(1000.0)[1])
    np.testing.assert_allclose(law.reference.state[:, 0], law.commanded.sample(t + law.reference.lead)[0], atol=0)
    assert law.commanded is not trajectory


def test_a_shaper_parameter_out_of_its_range_is_refused_with_its_key():
    from rasidctl.config import load_config
    from rasidctl.errors import ConfigError

    for key, value, expected in (("shaper_damping", 0.5, "<= 0.4"), ("shaper_hz", 0.5, ">= 1"),
                                 ("shaper_tolerance", 0.0, "> 0"), ("pd_accel_ff", -1.0, ">= 0"),
                                 ("pd_velocity_ff", 1e6, "<= 100000")):
        with pytest.raises(ConfigError, match=rf"control\.{key}: expected .*{expected}"):
            load_config(overrides=[("test", {"control": {key: value}})])


def test_vsc_and_lqr_on_time_track_far_better_than_with_the_papers_timing_at_level3(default_config):
    """Level 3 on the drive's PD, nominal plant, same surface, gains, estimator and reference:
    the force and Eq. 13's base of the instant the PD meets the setpoint (control.on_time)
    against the paper's timing, each force a tick late (measured vsc 1.1e-6 vs 0.0017 mm²,
    lqr 4.3e-7 vs 0.00097)."""
    import dataclasses

    trajectory = resolve("55mm", default_config)
    late = dataclasses.replace(default_config, control=dataclasses.replace(default_config.control, on_time=False))
    for name in ("vsc", "lqr"):
        on_time = simulate_config(default_config, 3, trajectory, None, "rasid", controller=name).metrics
        paper = simulate_config(late, 3, trajectory, None, "rasid", controller=name).metrics
        assert on_time["tip_mse_mm2"] * 300 < paper["tip_mse_mm2"], name
        assert on_time["peak_force_N"] < 100.0 and not on_time["diverged"]


def test_the_fair_pd_tracks_far_better_than_the_papers_and_ff_is_exact_on_its_own_model(default_config):
    """Level 3 on the drive's PD, nominal plant: setpoint on time with feed-forward cuts the
    paper's PD tip MSE 50× (measured 0.0017 vs 0.084 mm²); model inversion on the model it
    inverts leaves only the sensors and the encoder's quantisation (measured 2.7 µm)."""
    trajectory = resolve("55mm", default_config)
    run = {name: simulate_config(default_config, 3, trajectory, None, "rasid", controller=name).metrics
           for name in ("pd", "pd-paper", "ff")}
    assert run["pd"]["tip_mse_mm2"] * 20 < run["pd-paper"]["tip_mse_mm2"]
    assert run["ff"]["max_tip_error_mm"] < 0.01
    assert all(r["peak_force_N"] < 100.0 and not r["diverged"] for r in run.values())


def test_every_law_name_the_configuration_accepts_is_built_and_every_shaper_has_one(default_config):
    from rasidctl.config import LAW_NAMES
    from rasidctl.method.laws import LAWS, build_law, law_of
    from rasidctl.method.shaping import SHAPERS
    from rasidctl.method.trajectory import resolve

    assert LAWS == LAW_NAMES and {f"shaper-{name}" for name in SHAPERS} <= set(LAWS)
    trajectory = resolve("55mm", default_config, cycles=1)
    assert [build_law(default_config, name, trajectory).name for name in LAWS] == list(LAWS)
    assert law_of(None, default_config) == "vsc" and law_of("pd", default_config) == "pd"
