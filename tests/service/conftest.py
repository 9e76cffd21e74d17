"""The ``service`` fixture: ``service(extra_flags, env)`` starts a real ``rasidctl serve``; all stopped after."""

from __future__ import annotations

import pytest
from service_host import Service


@pytest.fixture
def service(tmp_path):
    started = []

    def start(extra=(), env=None) -> Service:
        s = Service(tmp_path, extra, env)
        started.append(s)
        return s

    yield start
    for s in started:
        s.stop()
