"""The ``ideal`` profile is today's emulator, bit for bit (the digests and how they are
computed: :mod:`ideal_digest`)."""

from __future__ import annotations

from ideal_digest import GOLDEN, digest_run


def test_ideal_default_session_is_bit_identical_to_the_emulator_before_profiles():
    assert digest_run("default") == GOLDEN["default"]


def test_ideal_small_angle_session_is_bit_identical_to_the_emulator_before_profiles():
    assert digest_run("small_angle") == GOLDEN["small_angle"]


def test_ideal_safe_stop_session_is_bit_identical_to_the_emulator_before_profiles():
    assert digest_run("stop") == GOLDEN["stop"]
