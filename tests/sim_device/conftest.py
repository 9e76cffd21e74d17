"""Fixtures for the emulator tests (helpers live in emulator_host.py)."""

from __future__ import annotations

import pytest

from emulator_host import Host, Sim, lockstep


@pytest.fixture
def sim(tmp_path):
    """Factory: ``sim(args, config=dict)`` -> running :class:`Sim` (terminated after)."""
    started: list[Sim] = []

    def start(args=(), config=None) -> Sim:
        s = Sim(list(args), tmp_path, config)
        started.append(s)
        return s

    yield start
    for s in started:
        if s.proc.poll() is None:
            s.proc.kill()
            s.proc.communicate()


@pytest.fixture
def host():
    """Factory: ``host(pty)`` -> connected :class:`Host` (closed after)."""
    made: list[Host] = []

    def connect(pty: str, **kw) -> Host:
        h = Host(pty, **kw)
        made.append(h)
        return h

    yield connect
    for h in made:
        try:
            h.close()
        except Exception:  # noqa: BLE001
            pass


@pytest.fixture
def lockstep_config():
    return lockstep
