"""Real-time hardening: SCHED_FIFO, CPU affinity, mlockall — applied when permitted, a clear refusal when not.

Every measure that changes the process runs in a forked child, so the test
runner itself never becomes SCHED_FIFO or locks its memory.  The
unprivileged cases drop to ``nobody`` in the child when the tests run as
root (CI), which gives the real EPERM/ENOMEM of an unprivileged service.
"""

from __future__ import annotations

import json
import os

import pytest

from rasidctl.config import RealtimeParams, load_config
from rasidctl.errors import ConfigError
from rasidctl.runtime.realtime import apply_realtime, realtime_permitted

NOBODY = 65534


def require_root():
    if os.geteuid() != 0:
        if os.environ.get("CI"):
            pytest.fail("CI runs as root; these tests need it")
        pytest.skip("needs root to compare privileged and unprivileged processes")


def in_child(function, unprivileged: bool = False):
    """Run ``function()`` in a forked child (optionally as ``nobody``); return its JSON result."""
    read, write = os.pipe()
    pid = os.fork()
    if pid == 0:  # child
        try:
            os.close(read)
            if unprivileged and os.geteuid() == 0:
                os.setgroups([])
                os.setgid(NOBODY)
                os.setuid(NOBODY)
            result = {"ok": function()}
        except BaseException as exc:  # report, never return into pytest
            result = {"error": repr(exc)}
        os.write(write, json.dumps(result).encode())
        os._exit(0)
    os.close(write)
    chunks = []
    while chunk := os.read(read, 65536):
        chunks.append(chunk)
    os.close(read)
    os.waitpid(pid, 0)
    result = json.loads(b"".join(chunks))
    assert "error" not in result, result
    return result["ok"]


def settings(**values) -> RealtimeParams:
    return RealtimeParams(**{"sched_priority": None, "cpu_affinity": None, "lock_memory": False, **values})


def test_every_measure_is_off_by_default_and_nothing_changes():
    config = load_config()
    assert config.runtime.realtime == settings()
    before = (os.sched_getscheduler(0), os.sched_getaffinity(0))
    report = apply_realtime(config.runtime.realtime)
    assert report.applied == [] and report.refused == []
    assert (os.sched_getscheduler(0), os.sched_getaffinity(0)) == before
    assert report.state["cpus"] == sorted(os.sched_getaffinity(0))
    assert report.state["scheduling"].startswith("SCHED_")


def test_a_privileged_process_gets_fifo_its_cpu_and_locked_memory():
    require_root()

    def apply():
        report = apply_realtime(settings(sched_priority=10, cpu_affinity=[0], lock_memory=True))
        # SCHED_RESET_ON_FORK: a child does not inherit the real-time policy
        pid = os.fork()
        if pid == 0:
            os._exit(0 if os.sched_getscheduler(0) == os.SCHED_OTHER else 1)
        _, status = os.waitpid(pid, 0)
        return {**report.as_dict(), "child_other": os.waitstatus_to_exitcode(status) == 0,
                "policy_fifo": os.sched_getscheduler(0) & ~os.SCHED_RESET_ON_FORK == os.SCHED_FIFO}

    report = in_child(apply)
    assert report["refused"] == []
    assert len(report["applied"]) == 3
    assert report["scheduling"] == "SCHED_FIFO 10" and report["policy_fifo"]
    assert report["cpus"] == [0]
    assert report["locked_kib"] > 1000  # the interpreter and numpy are resident
    assert report["child_other"]


def test_an_unprivileged_process_is_refused_with_the_cause_and_runs_on():
    require_root()
    report = in_child(lambda: apply_realtime(settings(sched_priority=50, cpu_affinity=[0], lock_memory=True)).as_dict(),
                      unprivileged=True)
    assert report["scheduling"] == "SCHED_OTHER"  # unchanged, no crash
    assert report["applied"] == ["CPU affinity [0] for the control thread"]  # one's own affinity is always allowed
    fifo, memory = report["refused"]
    assert fifo.startswith("SCHED_FIFO priority 50 not permitted: needs CAP_SYS_NICE or RLIMIT_RTPRIO >= 50")
    assert "LimitRTPRIO=" in fifo and fifo.endswith("running SCHED_OTHER")
    assert memory.startswith("memory locking not permitted: needs CAP_IPC_LOCK or RLIMIT_MEMLOCK unlimited")
    assert "LimitMEMLOCK=infinity" in memory
    assert report["locked_kib"] == 0


def test_check_config_predicts_the_same_refusals_without_changing_anything():
    require_root()
    wanted = settings(sched_priority=50, cpu_affinity=[0], lock_memory=True)
    assert in_child(lambda: realtime_permitted(wanted)) == []
    problems = in_child(lambda: realtime_permitted(wanted), unprivileged=True)
    assert len(problems) == 2
    assert problems[0].startswith("runtime.realtime.sched_priority 50: RLIMIT_RTPRIO is 0 here")
    assert problems[1].startswith("runtime.realtime.lock_memory: RLIMIT_MEMLOCK is")


def test_a_cpu_that_does_not_exist_is_refused_by_number():
    cpu = (os.cpu_count() or 1) + 3
    before = os.sched_getaffinity(0)
    report = apply_realtime(settings(cpu_affinity=[cpu]))
    assert report.applied == []
    assert report.refused == [(f"CPU affinity [{cpu}] refused: CPU {cpu} does not exist "
                               f"(this machine has CPUs 0-{os.cpu_count() - 1})")]
    assert os.sched_getaffinity(0) == before
    assert "does not exist" in realtime_permitted(settings(cpu_affinity=[cpu]))[0]


@pytest.mark.parametrize("key, value, expected", [
    ("sched_priority", 0, "a whole number from 1 to 99 (SCHED_FIFO priority), got 0"),
    ("sched_priority", 100, "a whole number from 1 to 99 (SCHED_FIFO priority), got 100"),
    ("sched_priority", 50.0, "a whole number from 1 to 99 (SCHED_FIFO priority), got 50.0"),
    ("cpu_affinity", [], "a non-empty list of distinct CPU numbers (whole numbers >= 0), e.g. [1], got []"),
    ("cpu_affinity", [1, 1], "a non-empty list of distinct CPU numbers (whole numbers >= 0), e.g. [1], got [1, 1]"),
    ("cpu_affinity", [-1], "a non-empty list of distinct CPU numbers (whole numbers >= 0), e.g. [1], got [-1]"),
    ("cpu_affinity", 1, "a non-empty list of distinct CPU numbers (whole numbers >= 0), e.g. [1], got 1"),
    ("lock_memory", "yes", "true or false, got 'yes'"),
    ("lock_memory", 1, "true or false, got 1"),
])
def test_bad_realtime_values_are_refused_naming_the_key(tmp_path, key, value, expected):
    path = tmp_path / "rt.yaml"
    path.write_text(f"runtime:\n  realtime:\n    {key}: {json.dumps(value)}\n")
    with pytest.raises(ConfigError) as info:
        load_config(path)
    assert str(info.value) == f"{path}: runtime.realtime.{key}: expected {expected}"


def test_good_realtime_values_load(tmp_path):
    path = tmp_path / "rt.yaml"
    path.write_text("runtime:\n  realtime:\n    sched_priority: 80\n    cpu_affinity: [1, 0]\n    lock_memory: true\n")
    assert load_config(path).runtime.realtime == settings(sched_priority=80, cpu_affinity=(1, 0), lock_memory=True)
