"""Shared fixtures for the whole test suite."""

from __future__ import annotations

import pytest

from rasidctl.config import Config, load_config


@pytest.fixture(scope="session")
def default_config() -> Config:
    """The packaged defaults (paper Table 1, Table 2 and the reproduced design)."""
    return load_config()
