"""The emulator over a real pty, driven by a minimal lockstep host (pyserial +
firmware_protocol): PD step response, watchdog, limits, injected faults,
true-plant mismatch and determinism."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from firmware_protocol import ClearFault, DriveState, Enable, FaultCode, FaultFlag, Setpoint, make_hello

from sim_device.truth import read_truth

from emulator_host import lockstep

STEP_UM = 50          # small enough that the 100 N clamp never acts
STEP_AT = 50          # host answer index at which the setpoint steps


def paper_matrices(m1=8.0, m2=2.55, L=0.526, r=0.377, I=0.4367, k=32199.0, b=9.8863):
    """Eq. 4 from the paper's printed formulas (independent of sim_device)."""
    delta = -m1 * L * (I + m2 * r ** 2) - m2 * I * L
    a, c = m2 * r / delta, (m1 * L + m2 * (L - r)) / delta
    d, e = -L * (I + m2 * r ** 2) / delta, L * (m2 * r * (L - r) - I) / delta
    A = np.array([[0, 0, 1, 0], [0, 0, 0, 1], [a * k, -a * k, a * b, -a * b],
                  [-c * k, c * k, -c * b, c * b]])
    return A, np.array([0, 0, d, e])


def linear_pd_step(step_m: float, ticks: int, kp=150000.0, kd=1200.0, n=10, T=1e-3):
    """Linear closed loop: Eq. 4 under ZOH at T/n with the drive's
    interpolating PD law, no quantisation, no clamp. Returns x1, x2 per tick."""
    A, B = paper_matrices()
    h = T / n
    M = np.zeros((5, 5))
    M[:4, :4], M[:4, 4] = A * h, B * h
    E = scipy.linalg.expm(M)
    Ad, Bd = E[:4, :4], E[:4, 4]
    X = np.zeros(4)
    x1_prev = 0.0
    r_prev = 0.0                       # the target before the step
    out = []
    for _t in range(ticks):
        out.append((X[0], X[1]))
        for j in range(1, n + 1):      # r_j = r_prev + (r_new - r_prev) j / n
            r = r_prev + (step_m - r_prev) * j / n
            rm1 = r_prev + (step_m - r_prev) * (j - 1) / n
            f = kp * (r - X[0]) + kd / h * (r - rm1 - X[0] + x1_prev)
            x1_prev = X[0]
            X = Ad @ X + Bd * f
        r_prev = step_m
    return np.array(out)


def step_metrics(y: np.ndarray, final: float) -> tuple[float, float]:
    """(10-90 % rise time in ticks, overshoot in % of the step)."""
    t = np.arange(len(y))
    t10 = np.interp(0.1 * final, y[: np.argmax(y > 0.9 * final) + 1],
                    t[: np.argmax(y > 0.9 * final) + 1])
    t90 = np.interp(0.9 * final, y[: np.argmax(y > 0.9 * final) + 1],
                    t[: np.argmax(y > 0.9 * final) + 1])
    return t90 - t10, (y.max() - final) / final * 100


def run_step(sim, host, tmp_path, extra_args=(), ticks=250, config=None, hellos=1):
    """A lockstep step run; ``hellos`` > 1 repeats the HELLO after its ACK, as a
    host's 100 ms retry does when a loaded machine reads the ACK late."""
    truth = tmp_path / f"truth{len(list(tmp_path.glob('truth*')))}.csv"
    s = sim(["--truth", str(truth), *extra_args], config=config or lockstep())
    h = host(s.pty)
    h.handshake()
    for _ in range(hellos - 1):
        h.send(make_hello(h.session))
    seen = h.run(ticks, setpoint=lambda i, _s: STEP_UM if i >= STEP_AT else 0)
    h.close()
    assert s.wait() == 0
    return read_truth(truth), seen, s.report()


def test_pd_alone_step_response_matches_the_linear_closed_loop(sim, host, tmp_path):
    tr, seen, rep = run_step(sim, host, tmp_path)
    assert rep["watchdog_trips"] == 0 and rep["lockstep_timeouts"] == 0
    sp = np.array(tr["setpoint"])
    k0 = int(np.argmax(sp > 0))                   # first tick of the interpolated step
    x1 = np.array(tr["x1"])[k0:k0 + 150]
    x2 = np.array(tr["x2"])[k0:k0 + 150]
    ref = linear_pd_step(STEP_UM * 1e-6, 150)
    rise, over = step_metrics(x1, STEP_UM * 1e-6)
    rise_ref, over_ref = step_metrics(ref[:, 0], STEP_UM * 1e-6)
    print(f"rise {rise:.3f} vs {rise_ref:.3f} ticks, overshoot {over:.2f} vs {over_ref:.2f} %, "
          f"tip max dev {np.max(np.abs(x2 - ref[:, 1])) * 1e6:.3f} um")
    assert rise == pytest.approx(rise_ref, abs=0.3)         # ticks (ms)
    assert over == pytest.approx(over_ref, abs=3.0)         # % (1 um quantisation = 2 %)
    assert 2 < over_ref < 60 and 1 < rise_ref < 20          # a real second-order step
    np.testing.assert_allclose(x2, ref[:, 1], atol=1e-6)  # tip follows the same curve
    assert abs(x1[-1] - STEP_UM * 1e-6) <= 1e-6             # settles within one count
    # closed-loop delay seen by the host: SENSOR(k) answered, applied at k + d + 1
    delays = {s.sp_applied_tick - s.sp_for_tick for s in seen if s.sp_for_tick}
    assert delays == {3}


def test_watchdog_trips_latches_and_clears_only_with_clear_fault(sim, host):
    # the drive advances on its own after 100 ms of host silence: short enough for the quiet
    # phases, long enough that a host hiccup under CI load is not taken for silence
    s = sim(config=lockstep(clock={"lockstep_timeout": 0.1}))
    h = host(s.pty)
    h.handshake()
    h.run(20)                                   # enable, then answer 19 SENSOR frames
    # the host goes quiet: the drive advances on its timeout, misses 5 ticks, trips
    while not h.faults:
        assert h.next_sensor() is not None
    f = h.faults[0]
    assert f.code == FaultCode.WATCHDOG and f.detail == "no setpoint for 5 ticks"
    assert f.fault_flags == FaultFlag.WATCHDOG
    # controlled stop, then FAULT (latched)
    states = []
    while True:
        sn = h.next_sensor()
        states.append(sn.state)
        if sn.state == DriveState.FAULT:
            break
    assert DriveState.STOPPING in states
    # ENABLE and a late SETPOINT do not leave FAULT; a wrong session does not clear it
    def answer(i, sn):
        if i == 0:
            return [Enable(session=h.session)]
        if i == 3:
            return [ClearFault(session=h.session + 1)]
        if i == 6:
            return [h.clear_fault()]
        return [Setpoint(for_tick=sn.tick, position_counts=0)]
    seen = h.run(12, answer=answer)
    assert [x.state for x in seen[:9]] == [DriveState.FAULT] * 9
    assert seen[-1].state == DriveState.DISABLED and seen[-1].fault_flags == 0
    assert len(h.faults) == 1                        # reported once
    h.close()
    assert s.wait() == 0
    assert s.report()["watchdog_trips"] == 1


def test_travel_limit_trips_limit_fault_with_reason(sim, host):
    s = sim(config=lockstep(drive={"travel_max": 0.0005}))
    h = host(s.pty)
    h.handshake()
    seen = h.run(400, setpoint=lambda i, _s: min(5 * i, 2000))   # ramp through 0.5 mm
    f = h.faults[0]
    assert f.code == FaultCode.LIMIT and f.detail.startswith("encoder 50") and "> max 500" in f.detail
    assert seen[-1].state == DriveState.FAULT and seen[-1].fault_flags == FaultFlag.LIMIT
    assert max(x.encoder_counts for x in seen) < 700          # stopped promptly
    h.close()
    assert s.wait() == 0


def _ticks(seen):
    return [x.tick for x in seen]


def test_injected_corruption_is_counted_by_the_host_decoder(sim, host):
    s = sim(["--fault", "corrupt:rate=0.002"], config=lockstep(clock={"lockstep_timeout": 0.02}))
    h = host(s.pty)
    h.handshake()
    seen = h.run(600)
    h.close()
    assert s.wait() == 0
    st = h.dec.stats()
    assert st.crc_errors + st.header_errors > 5 and st.bytes_invalid > 0
    assert s.report()["injected"]["corrupt_bytes"] > 5
    assert len(seen) == 600 and len(set(_ticks(seen))) == 600     # the rest got through


def test_injected_drop_leaves_missing_sensor_ticks(sim, host):
    s = sim(["--fault", "drop:type=SENSOR,rate=0.05"], config=lockstep())
    h = host(s.pty)
    h.handshake()
    seen = h.run(400)
    h.close()
    assert s.wait() == 0
    ticks = _ticks(seen)
    missing = (ticks[-1] - ticks[0] + 1) - len(ticks)
    assert missing == s.report()["injected"]["drop_SENSOR"] > 5
    assert h.dec.stats().seq_gaps >= 5 and s.report()["lockstep_timeouts"] == 0


def test_injected_duplicates_arrive_twice_with_the_same_seq(sim, host):
    s = sim(["--fault", "duplicate:type=SENSOR,rate=0.05"], config=lockstep())
    h = host(s.pty)
    h.handshake()
    h.run(400)
    h.close()
    assert s.wait() == 0
    dups = len(h.sensors) - len(set(_ticks(h.sensors)))
    assert dups == h.dec.stats().seq_duplicates > 5
    assert s.report()["late_setpoints"] >= dups - 1      # the answers to copies are stale


def test_injected_delay_reorders_frames(sim, host):
    s = sim(["--fault", "delay:type=SENSOR,ms=5,rate=0.05"], config=lockstep())
    h = host(s.pty)
    h.handshake()
    seen = h.run(400)
    h.close()
    assert s.wait() == 0
    ticks = _ticks(seen)
    out_of_order = sum(1 for a, b in zip(ticks, ticks[1:]) if b < a)
    assert out_of_order >= 5 and h.dec.stats().seq_late >= 5


def test_injected_stall_leaves_a_gap_in_sensor_ticks(sim, host):
    s = sim(["--fault", "stall:at=0.2,ms=50"], config=lockstep())
    h = host(s.pty)
    h.handshake()
    seen = h.run(300)
    h.close()
    assert s.wait() == 0
    ticks = _ticks(seen)
    gaps = [b - a for a, b in zip(ticks, ticks[1:]) if b != a + 1]
    assert gaps == [51] and ticks.index(ticks[0] + 199) >= 0
    assert seen[-1].state == DriveState.ENABLED                # the watchdog was paused


def test_scripted_disconnect_closes_the_pty_and_exits_0(sim, host, tmp_path):
    truth = tmp_path / "t.csv"
    s = sim(["--fault", "disconnect:at=0.1", "--truth", str(truth)], config=lockstep())
    h = host(s.pty)
    h.handshake()
    seen = h.run(1000)
    assert s.wait() == 0
    assert 95 <= len(seen) <= 100 and h.eof
    rep = s.report()
    assert rep["reason"] == "scripted disconnect" and rep["truth_rows"] == len(read_truth(truth)["tick"])


def test_injected_drive_fault_latches_with_its_code(sim, host):
    s = sim(["--fault", "fault:at=0.1,code=OVERCURRENT"], config=lockstep())
    h = host(s.pty)
    h.handshake()
    seen = h.run(300)
    h.close()
    assert s.wait() == 0
    assert [f.code for f in h.faults] == [FaultCode.OVERCURRENT]
    assert h.faults[0].detail == "injected OVERCURRENT" and h.faults[0].tick == 100
    assert seen[-1].state == DriveState.FAULT


def test_camera_frames_arrive_with_their_capture_tick_and_no_detection_fault(sim, host):
    s = sim(["--fault", "nodetect:rate=0.5"], config=lockstep())
    h = host(s.pty)
    h.handshake()
    h.run(400)
    h.close()
    assert s.wait() == 0
    caps = [c.capture_tick for c in h.cameras]
    assert caps[:6] == [0, 34, 67, 100, 134, 167]
    assert {c.quality for c in h.cameras} == {0, 255}


def test_mismatched_tip_mass_gives_measurably_different_ground_truth(sim, host, tmp_path):
    nominal, _, _ = run_step(sim, host, tmp_path, ticks=200)
    heavy, _, _ = run_step(sim, host, tmp_path, ["--true", "m2=2.95"], ticks=200)
    # the host answered 200 SENSOR frames; after it closed the port each drive
    # made its own safe stop, which ends when that plant is at rest
    x2n, x2h = np.array(nominal["x2"][:200]), np.array(heavy["x2"][:200])
    assert len(x2n) == len(x2h) == 200
    assert np.max(np.abs(x2n - x2h)) > 2e-6                     # > 2 um on a 50 um step
    assert np.array_equal(nominal["setpoint"][:100], heavy["setpoint"][:100])


def test_lockstep_runs_are_deterministic(sim, host, tmp_path):
    args = ["--fault", "drop:type=SENSOR,rate=0.02", "--seed", "5"]
    a, sa, _ = run_step(sim, host, tmp_path, args, ticks=300)
    b, sb, _ = run_step(sim, host, tmp_path, args, ticks=300)
    assert a == b
    assert [x.accel_raw for x in sa] == [x.accel_raw for x in sb]


def test_a_hello_retry_crossing_its_ack_does_not_shift_the_lockstep_run(sim, host, tmp_path):
    # the retry repeats the open session's HELLO while the drive is DISABLED: a no-op
    # for the drive, so it must not be the frame that advances a tick (it used to be:
    # the ENABLE then came one tick later, a flaky difference between two runs)
    one, s1, _ = run_step(sim, host, tmp_path, ticks=150)
    two, s2, rep = run_step(sim, host, tmp_path, ticks=150, hellos=2)
    assert one == two
    assert [x.state for x in s1] == [x.state for x in s2]
    assert rep["lockstep_timeouts"] == 0
