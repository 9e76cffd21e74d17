"""The per-tick VSC law and Eq. 13."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rasidctl.method.control import SetpointConverter, VSCController
from rasidctl.method.design import design_vsc

def paper_ref(x_d, v_d):
    """The paper's reference [x_d, x_d, ẋ_d, ẋ_d]."""
    return (x_d, x_d, v_d, v_d)


HAND_DESIGN = SimpleNamespace(
    S=[1.0, 2.0, 0.5, 0.1], alpha=[-10.0, -20.0, -1.0, -2.0], beta=[10.0, 20.0, 1.0, 2.0], SB=0.25
)


def test_hand_checked_tick():
    """E = [0.5, -0.5, 10, -20]·1e-3: σ = 2.5e-3 > 0 so gains α1, β2, α3, β4;
    u = -10(0.0005) + 20(-0.0005) - 1(0.01) + 2(-0.02) = -0.065 N."""
    controller = VSCController(HAND_DESIGN, force_limit=100.0, converter=SetpointConverter(1e5, 1e3, 1e-3))
    u = controller.force([0.002, 0.001, 0.01, -0.02], paper_ref(0.0015, 0.0))
    assert controller.sigma == pytest.approx(0.0025, abs=1e-15)
    assert u == pytest.approx(-0.065, abs=1e-15)


def test_force_is_clamped_and_the_saturated_tick_counted():
    controller = VSCController(HAND_DESIGN, force_limit=100.0, converter=SetpointConverter(1e5, 1e3, 1e-3))
    u = controller.force([0.0, 0.0, 0.0, 0.0], paper_ref(100.0, 0.0))  # E = -100 m
    assert abs(controller.force_unclamped) > 100.0
    assert u == pytest.approx(np.sign(controller.force_unclamped) * 100.0)
    assert controller.saturated_ticks == 1


def test_switch_counter_counts_changes_of_the_gain_pattern():
    controller = VSCController(HAND_DESIGN, force_limit=1e9, converter=SetpointConverter(1e5, 1e3, 1e-3))
    states = [[1, 1, 1, 1], [1, 1, 1, 1], [-1, -1, -1, -1], [1, -1, 1, 1]]
    for state in states:
        controller.force(state, paper_ref(0.0, 0.0))
    # all positive → all σe>0 (pattern 15); all negative → σ<0, e<0 → 15 again;
    # mixed → a different pattern: one switch
    assert controller.switches == 1
    assert controller.ticks == 4


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(-0.05, 0.05), min_size=4, max_size=4), st.floats(-0.06, 0.06), st.floats(-0.5, 0.5))
def test_law_matches_a_vectorised_evaluation_of_eq9_to_eq12(default_config, state, x_d, v_d):
    design = design_vsc(default_config)
    controller = VSCController(design, force_limit=1e12, converter=SetpointConverter(1e5, 1e3, 1e-3))
    u = controller.force(state, paper_ref(x_d, v_d))
    E = np.array(state) - np.array([x_d, x_d, v_d, v_d])
    sigma = design.S @ E
    K = np.where(sigma * E > 0, design.alpha, design.beta)
    assert u == pytest.approx(K @ E, rel=1e-9, abs=1e-6)


@settings(max_examples=200, deadline=None)
@given(
    st.floats(-100, 100), st.floats(-0.1, 0.1), st.floats(-0.1, 0.1), st.floats(-0.1, 0.1),
    st.floats(1e3, 1e6), st.floats(0.0, 1e4),
)
def test_eq13_setpoint_makes_the_pd_law_produce_the_commanded_force(u, x1, x1_prev, r_prev, kp, kd):
    converter = SetpointConverter(kp, kd, 1e-3)
    converter.reset(x1_prev, r_prev)
    r = converter(u, x1)
    # round-off: gains up to 1e7 N/m times positions of 0.1 m at double precision
    assert converter.force(r, r_prev, x1, x1_prev) == pytest.approx(u, abs=1e-14 * (kp + kd / 1e-3) + 1e-12)
    assert (converter.r_prev, converter.x1_prev) == (r, x1)


def test_step_returns_force_and_setpoint_and_uses_the_drive_encoder_for_eq13():
    controller = VSCController(HAND_DESIGN, 100.0, SetpointConverter(1e5, 1e3, 1e-3))
    controller.reset(0.0)
    u, r = controller.step([0.002, 0.001, 0.01, -0.02], paper_ref(0.0015, 0.0), x1_drive=0.0021)
    reference = SetpointConverter(1e5, 1e3, 1e-3)
    reference.reset(0.0)
    assert (u, r) == (pytest.approx(-0.065), pytest.approx(reference(-0.065, 0.0021)))


def test_reaching_rate_adds_one_minus_lambda_sigma_over_sb_and_feedforward():
    """u = F_ff + K E + (1 − λ) σ / SB; λ = 1 is the paper's law."""
    state, ref = [0.002, 0.001, 0.01, -0.02], paper_ref(0.0015, 0.0)
    paper = VSCController(HAND_DESIGN, 100.0, SetpointConverter(1e5, 1e3, 1e-3))
    ours = VSCController(HAND_DESIGN, 100.0, SetpointConverter(1e5, 1e3, 1e-3), reaching_rate=0.3)
    u_paper = paper.force(state, ref)
    u_ours = ours.force(state, ref, f_ff=2.0)
    assert u_ours == pytest.approx(u_paper + 2.0 + 0.7 * 0.0025 / 0.25, abs=1e-12)


def test_reaching_rate_outside_zero_one_is_refused():
    with pytest.raises(ValueError, match="reaching_rate"):
        VSCController(HAND_DESIGN, 100.0, SetpointConverter(1e5, 1e3, 1e-3), reaching_rate=0.0)


def test_reaching_law_makes_sigma_decay_geometrically_on_the_design_model(default_config):
    """On the design model, σ(k+1) = (1 − λ) σ(k) + switching term (ε SB ‖E‖₁)."""
    design = design_vsc(default_config)
    lam = 0.3
    controller = VSCController(design, 1e12, SetpointConverter(1e5, 1e3, 1e-3), reaching_rate=lam)
    Ad, Bd = design.discrete.Ad, design.discrete.Bd[:, 0]
    E = np.array([1e-4, 2e-4, 1e-3, -1e-3])
    u = controller.force(tuple(E), (0.0, 0.0, 0.0, 0.0))
    sigma, sigma_next = design.S @ E, design.S @ (Ad @ E + Bd * u)
    switching = design.gains.eps * abs(design.SB) * np.abs(E).sum()
    assert abs(sigma_next - (1 - lam) * sigma) == pytest.approx(switching, rel=1e-6)


def test_setpoint_resolution_rounds_and_remembers_the_rounded_value():
    converter = SetpointConverter(1.5e5, 1200.0, 1e-3, resolution=1e-6)
    converter.reset(0.0)
    r = converter(10.0, 0.0)
    assert r == pytest.approx(round(r / 1e-6) * 1e-6, abs=1e-18)
    assert converter.r_prev == r
    # rounding errors do not accumulate: the force implied by the sent values
    # stays within one quantum's worth of (kp + Kd) of the command
    x1_prev = 0.0
    for u in (10.0, 20.0, -5.0, 30.0):
        r_prev = converter.r_prev
        r = converter(u, 0.0)
        assert abs(converter.force(r, r_prev, 0.0, x1_prev) - u) <= 0.5e-6 * (1.5e5 + 1.2e6) + 1e-9


def test_lqr_controller_is_minus_k_times_the_error_plus_feedforward():
    from rasidctl.method.control import LQRController

    controller = LQRController([1.0, 2.0, 3.0, 4.0], 100.0, SetpointConverter(1e5, 1e3, 1e-3))
    u = controller.force([0.1, 0.2, 0.3, 0.4], (0.0, 0.1, 0.0, 0.0), f_ff=1.0)
    assert u == pytest.approx(1.0 - (0.1 + 0.2 + 0.9 + 1.6))


def test_pd_baseline_sends_the_tip_reference_as_the_setpoint():
    from rasidctl.method.control import PDPassThrough

    pd = PDPassThrough(1.5e5, 100.0)
    u, r = pd.step([0.0, 0.0, 0.0, 0.0], (0.0001, 0.0002, 0.0, 0.0))
    assert r == 0.0002 and u == pytest.approx(30.0)


# ---------------------------------------------------------------- the drive's PD alone (pd, ff, shapers)


def test_feedforward_pd_setpoint_is_eq13_of_the_rows_force_at_its_base_position():
    """r = (F + Kd r(k−1) + (kp + Kd) b − Kd b(k−1)) / (kp + Kd), Kd = kd / T."""
    from rasidctl.method.control import FeedForwardPD

    kp, kd, T = 1.5e5, 1200.0, 1e-3
    controller = FeedForwardPD(SetpointConverter(kp, kd, T), 100.0)
    controller.reset(0.01)
    u, r = controller.step((0.5, 0.5, 0.0, 0.0), (0.0102, 0.0, 0.0, 0.0), 20.0, x1_drive=0.01)
    Kd = kd / T
    assert r == pytest.approx((20.0 + Kd * 0.01 + (kp + Kd) * 0.0102 - Kd * 0.01) / (kp + Kd), abs=1e-15)
    # with the base on its reference the drive's PD law makes exactly the row's force
    assert SetpointConverter(kp, kd, T).force(r, 0.01, 0.0102, 0.01) == pytest.approx(20.0, abs=1e-9)
    assert u == pytest.approx(20.0, abs=1e-12)  # the base was where the previous target met it


def test_feedforward_pd_force_is_the_rows_less_the_pds_answer_to_the_base_offset():
    """u = F − kp δ − Kd (δ − δ_prev) with δ = x1 − b(k−1)."""
    from rasidctl.method.control import FeedForwardPD

    kp, Kd = 1.5e5, 1.2e6
    controller = FeedForwardPD(SetpointConverter(kp, 1200.0, 1e-3), 1e9)
    controller.reset(0.0)
    controller.step((0.0,) * 4, (0.001, 0.0, 0.0, 0.0), 5.0, x1_drive=0.0)
    u, _ = controller.step((0.0,) * 4, (0.002, 0.0, 0.0, 0.0), 7.0, x1_drive=0.001 + 2e-6)  # 2 µm ahead
    assert u == pytest.approx(7.0 - kp * 2e-6 - Kd * 2e-6, abs=1e-9)
    u, _ = controller.step((0.0,) * 4, (0.003, 0.0, 0.0, 0.0), 7.0, x1_drive=0.002 + 2e-6)  # still 2 µm
    assert u == pytest.approx(7.0 - kp * 2e-6, abs=1e-9)


def test_feedforward_pd_is_open_loop_and_clamps_and_counts_its_force():
    from rasidctl.method.control import FeedForwardPD

    rows = [((0.001 * k, 0.0, 0.0, 0.0), 30.0 * math.sin(k)) for k in range(50)]
    setpoints = []
    for states in (lambda k: (0.0,) * 4, lambda k: (0.01 * k, -0.3, 2.0, 5.0)):
        controller = FeedForwardPD(SetpointConverter(1.5e5, 1200.0, 1e-3, 1e-6), 100.0)
        controller.reset(0.0)
        setpoints.append([controller.step(states(k), row, force)[1] for k, (row, force) in enumerate(rows)])
    assert setpoints[0] == setpoints[1]  # the state never enters the setpoint
    # the force estimate sees a base left 0.5 m behind: clamped at the limit, counted
    assert controller.saturated_ticks > 0 and controller.ticks == 50
    assert abs(controller.force_unclamped) > 100.0


def test_the_stall_bridge_plans_exactly_the_setpoints_of_a_perfect_run_of_every_law(default_config):
    """The daemon's bridge (TickPipeline.planned_setpoint: the law's planned_setpoints) gives
    the setpoints each law sends with the state on its reference, bit for bit, from any start
    position -- Eq. 13 at the law's own base (with the on-time lead for vsc and lqr), the tip
    reference for pd-paper -- and for the PD laws the module's planned_setpoints too."""
    from rasidctl.method.control import FeedForwardPD, planned_setpoints
    from rasidctl.estimator import build_estimator
    from rasidctl.method.laws import LAWS, build_law
    from rasidctl.tick.pipeline import TickPipeline
    from rasidctl.method.trajectory import resolve

    trajectory = resolve("55mm", default_config, cycles=1)
    for name in LAWS:
        law = build_law(default_config, name, trajectory)
        rows, x0 = law.reference.rows(), 0.0123
        law.controller.reset(x0)
        sent = [law.controller.step((x1 + x0, x2 + x0, v1, v2), (x1 + x0, x2 + x0, v1, v2), force)[1]
                for (x1, x2, v1, v2), force in rows]
        pipe = TickPipeline(law, build_estimator(default_config), delay=6, bridge_ticks=15)
        pipe.reset((x0, x0, 0.0, 0.0))
        bridge = [pipe.planned_setpoint(k, -1.0) for k in range(len(rows))]
        assert sent == bridge, name
        assert len(set(sent)) > 100, name  # a moving plan, not a constant
        if isinstance(law.controller, FeedForwardPD):
            converter = SetpointConverter(default_config.pd.kp, default_config.pd.kd, 1e-3, 1e-6)
            assert bridge == planned_setpoints(converter, rows, x0), name


def test_vsc_on_time_sends_the_ff_setpoints_on_its_reference_and_the_paper_timing_does_not(default_config):
    """On its reference (state = reference), the on-time vsc's setpoints are those of the
    model-inversion law ff (Eq. 13 at the base of t + L with the force of t + L) to within a
    fifth of the wire's 1 um quantum -- the second-order extrapolation of the base over the
    lead, worst at the jerk switches -- while with
    control.on_time false they trail by the one-tick lag, ~0.37 mm at the move's speed."""
    import dataclasses

    from rasidctl.method.laws import build_law
    from rasidctl.method.trajectory import resolve

    trajectory = resolve("55mm", default_config, cycles=1)
    exact = dataclasses.replace(default_config, control=dataclasses.replace(default_config.control,
                                                                            setpoint_resolution=0.0))
    ff = build_law(exact, "ff", trajectory)
    ff_sent = ff.controller.planned_setpoints(ff.reference.rows(), 0.0)
    gaps = {}
    for on_time in (True, False):
        cfg = dataclasses.replace(exact, control=dataclasses.replace(exact.control, on_time=on_time))
        vsc = build_law(cfg, "vsc", trajectory)
        assert vsc.controller.lead == pytest.approx(0.0009 if on_time else 0.0, abs=1e-15)
        sent = vsc.controller.planned_setpoints(vsc.reference.rows(), 0.0)
        gaps[on_time] = max(abs(a - b) for a, b in zip(sent, ff_sent))
    assert gaps[True] < 2e-7
    assert 2e-4 < gaps[False] < 1e-3


def test_a_lead_needs_a_period_and_stays_below_a_second():
    """The lead is checked where the law is built: no period, a negative or absurd lead is refused."""
    from rasidctl.method.control import VSCController

    design = type("D", (), {"S": (1.0, 1.0, 1.0, 1.0), "alpha": (0.0,) * 4, "beta": (0.0,) * 4, "SB": 1.0})()
    converter = SetpointConverter(1.5e5, 1200.0, 1e-3)
    for lead, period in ((0.0009, None), (-1e-3, 1e-3), (1.0, 1e-3), (float("nan"), 1e-3)):
        with pytest.raises(ValueError):
            VSCController(design, 100.0, converter, lead=lead, period=period)
    assert VSCController(design, 100.0, converter, lead=0.0009, period=1e-3).lead == 0.0009
