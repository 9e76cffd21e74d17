"""Lockstep with host -> drive faults: a setpoint the injector dropped or
corrupted counts as the host's answer, so the run advances at once (no
lockstep timeout), the drive counts the loss, and faulted runs stay
deterministic; the rasidctl host completes such runs instead of losing the link."""

from __future__ import annotations

import json
import random
import subprocess
import sys

import pytest
import yaml

from firmware_protocol import Direction, Enable, FrameDecoder, FrameEncoder, Setpoint, make_hello

from sim_device.config import load_config
from sim_device.faults import FaultInjector
from sim_device.hostqueue import FaultedHostQueue, HostQueue
from sim_device.truth import read_truth

from emulator_host import lockstep

#: A timeout no answer of a healthy host needs (detects a wait, not speed).
TIMEOUT = {"clock": {"lockstep_timeout": 2.0}}


def _frames(*msgs, start_seq=0) -> bytes:
    enc = FrameEncoder(start_seq)
    return b"".join(enc.encode(m) for m in msgs)


def _injector(*specs, seed=3):
    cfg = load_config(faults=list(specs))
    inj = FaultInjector(cfg.faults, 1000, random.Random(seed))
    inj.start_session(0)
    return inj


def test_a_dropped_setpoint_still_advances_the_lockstep_tick():
    inj = _injector("drop:type=SETPOINT,rate=1,dir=rx")
    q = FaultedHostQueue(FrameDecoder(direction=Direction.HOST_TO_DRIVE), inj, lambda: 10)
    q.feed(_frames(Setpoint(for_tick=7, position_counts=1), Setpoint(for_tick=8, position_counts=2)))
    assert q.take_advancing(7, enabled=True) == []        # the answer came (and was lost)
    assert q.take_advancing(8, enabled=True) == []
    assert q.take_advancing(9, enabled=True) is None      # nothing sent for 9: wait
    assert inj.counts["rx_drop_SETPOINT"] == 2


def test_a_corrupted_setpoint_still_advances_and_the_survivors_are_handed_over_in_order():
    inj = _injector("corrupt:rate=0.02,dir=rx", seed=11)
    dec = FrameDecoder(direction=Direction.HOST_TO_DRIVE)
    q = FaultedHostQueue(dec, inj, lambda: 10)
    msgs = [Setpoint(for_tick=t, position_counts=t) for t in range(100, 300)]
    q.feed(_frames(*msgs))
    got = []
    for t in range(100, 300):
        taken = q.take_advancing(t, enabled=True)
        assert taken is not None                          # every answer advances
        assert all(fr.message.for_tick <= t for fr in taken)
        got += [fr.message.for_tick for fr in taken]
    assert dec.crc_errors + dec.header_errors > 0 and 0 < len(got) < 200
    assert got == sorted(got)                             # survivors, in order, none early


def test_without_rx_faults_the_plain_queue_is_used_and_waits_for_the_answer():
    q = HostQueue(FrameDecoder(direction=Direction.HOST_TO_DRIVE).feed)
    q.feed(_frames(Setpoint(for_tick=5, position_counts=0), Setpoint(for_tick=6, position_counts=0)))
    assert [f.message.for_tick for f in q.take_advancing(6, enabled=True)] == [5, 6]
    assert q.take_advancing(7, enabled=True) is None


@pytest.mark.parametrize("faulted", [False, True], ids=["plain", "rx-faulted"])
def test_a_hello_repeating_the_open_session_is_a_retry_not_the_answer(faulted):
    def queue():
        if faulted:
            return FaultedHostQueue(FrameDecoder(direction=Direction.HOST_TO_DRIVE),
                                    _injector("drop:type=SETPOINT,rate=0,dir=rx"), lambda: 10)
        return HostQueue(FrameDecoder(direction=Direction.HOST_TO_DRIVE).feed)

    retry_then_enable = _frames(make_hello(0xAB), Enable(session=0xAB))
    q = queue()
    q.feed(retry_then_enable)                             # disabled, session 0xAB open
    assert [type(f.message).__name__ for f in q.take_advancing(3, False, 0xAB)] == ["Hello", "Enable"]
    q = queue()
    q.feed(_frames(make_hello(0xAB)))
    assert q.take_advancing(3, False, 0xAB) is None       # a retry alone: wait for the answer
    for enabled, session in ((False, 0xCD), (True, 0xAB)):  # a new session; a HELLO that stops
        q = queue()
        q.feed(retry_then_enable)
        assert [type(f.message).__name__ for f in q.take_advancing(3, enabled, session)] == ["Hello"]


def _run(sim, host, tmp_path, fault, ticks=1500, seed=4):
    truth = tmp_path / f"t{len(list(tmp_path.glob('t*.csv')))}.csv"
    s = sim(["--fault", fault, "--seed", str(seed), "--truth", str(truth)], config=lockstep(**TIMEOUT))
    h = host(s.pty)
    h.handshake(retry=5.0)  # one HELLO: a repeated one would shift the corrupted bytes (emulator_host.py)
    seen = h.run(ticks, setpoint=lambda i, _s: 0 if i < 100 else 200)
    h.close()
    assert s.wait() == 0
    return s.report(), read_truth(truth), seen


@pytest.mark.parametrize("fault, counter", [
    ("drop:type=SETPOINT,rate=0.02,dir=rx", "rx_drop_SETPOINT"),
    ("corrupt:rate=0.0005,dir=rx", "corrupt_frames"),
])
def test_rx_faults_in_lockstep_advance_without_timeouts_and_are_counted(sim, host, tmp_path,
                                                                         fault, counter):
    rep, truth, seen = _run(sim, host, tmp_path, fault)
    clean, _, _ = _run(sim, host, tmp_path, "drop:type=SETPOINT,rate=0,dir=rx")
    assert len(seen) == 1500 and rep["injected"][counter] > 5
    assert rep["lockstep_timeouts"] == 0                  # never waited for a lost answer
    # this host sends one SETPOINT per SENSOR: every lost one is a missed tick
    lost = rep["missed_setpoints"] - clean["missed_setpoints"]
    if fault.startswith("drop"):
        assert lost == rep["injected"]["rx_drop_SETPOINT"]
    else:
        assert 5 < lost <= rep["injected"]["corrupt_frames"]
        assert rep["rx"]["crc_errors"] + rep["rx"]["header_errors"] > 5


def test_lockstep_runs_with_rx_faults_are_deterministic(sim, host, tmp_path):
    fault = "corrupt:rate=0.0005,dir=rx"
    rep_a, a, _ = _run(sim, host, tmp_path, fault, ticks=800)
    rep_b, b, _ = _run(sim, host, tmp_path, fault, ticks=800)
    assert rep_a["missed_setpoints"] == rep_b["missed_setpoints"] > 0
    assert a == b


def _rasidctl_vs_sim(tmp_path, fault):
    """rasid-sim (lockstep, --truth) + ``rasidctl run --device PTY --json``; both reports."""
    cfg = tmp_path / "sim.yaml"
    cfg.write_text(yaml.safe_dump({"clock": {"lockstep_timeout": 2.0}}))
    host_cfg = tmp_path / "host.yaml"
    host_cfg.write_text("runtime:\n  link_timeout: 0.25\n")
    sim = subprocess.Popen([sys.executable, "-m", "sim_device", "--clock", "lockstep", "--config",
                            str(cfg), "--fault", fault, "--truth", str(tmp_path / "truth.csv")],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        pty = sim.stdout.readline().strip()
        host = subprocess.run([sys.executable, "-m", "rasidctl", "run", "--device", pty, "--config",
                               str(host_cfg), "--json", "--cycles", "1"],
                              capture_output=True, text=True, timeout=180, stdin=subprocess.DEVNULL)
        _, err = sim.communicate(timeout=60)
    finally:
        if sim.poll() is None:
            sim.kill()
            sim.communicate()
    summary = json.loads(host.stdout)
    report = json.loads([ln for ln in err.splitlines() if ln.startswith("{")][-1])
    return host.returncode, summary, report, host.stderr


@pytest.mark.parametrize("fault", ["drop:type=SETPOINT,rate=0.05,dir=rx", "corrupt:rate=0.003,dir=rx"])
def test_rasidctl_completes_a_lockstep_run_with_rx_faults_and_the_drive_counts_them(tmp_path, fault):
    code, summary, report, err = _rasidctl_vs_sim(tmp_path, fault)
    assert code == 0, (summary.get("exit_reason"), err[-2000:])
    assert summary["exit_reason"] == "trajectory complete"
    assert report["lockstep_timeouts"] == 0                # never waited for a lost answer
    if fault.startswith("drop"):
        # the host's bridge setpoints cover most lost closed-loop ones: the
        # drive's missed count barely moves, the losses are in the injector's
        assert report["injected"]["rx_drop_SETPOINT"] > 10
    else:   # what the drive's decoder counted (STATUS rx_crc_errors)
        assert report["rx"]["crc_errors"] + report["rx"]["header_errors"] > 10


def test_the_embedded_emulator_run_with_rx_faults_completes(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "rasidctl", "run", "--clock", "lockstep", "--json",
                           "--cycles", "1", "--sim-fault", "corrupt:rate=0.003,dir=rx"],
                          capture_output=True, text=True, timeout=180, stdin=subprocess.DEVNULL)
    summary = json.loads(proc.stdout)
    assert proc.returncode == 0, (summary["exit_reason"], proc.stderr[-2000:])
    assert summary["exit_reason"] == "trajectory complete"
