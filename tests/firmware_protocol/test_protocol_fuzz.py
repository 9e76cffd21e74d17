"""Reduced fuzz campaign (~10^4 frames) through tools/fuzz_decoder.py.

The full campaign (10^6 frames) is ``python tools/fuzz_decoder.py``; numbers
are in docs/protocol.md §12.
"""

import importlib.util
import sys
import time
from pathlib import Path

import pytest

from firmware_protocol import FrameDecoder

_PATH = Path(__file__).resolve().parents[2] / "tools" / "fuzz_decoder.py"
_spec = importlib.util.spec_from_file_location("fuzz_decoder", _PATH)
fuzz = importlib.util.module_from_spec(_spec)
sys.modules.setdefault("fuzz_decoder", fuzz)   # dataclasses look the module up
_spec.loader.exec_module(fuzz)


@pytest.fixture(scope="module")
def report():
    return fuzz.run_fuzz(frames=10_000, noise_candidates=10_000, noise_bytes=100_000,
                         seed=12345)


def test_ten_thousand_fuzzed_frames_cause_no_crash_hang_or_invariant_violation(report):
    assert report.frames_fed == 10_000
    assert report.noise_candidates_fed == 10_000
    assert (report.crashes, report.hangs, report.invariant_violations) == (0, 0, 0), \
        report.examples


def test_fuzzed_stream_loses_no_intact_frame_except_to_an_overlapping_accept(report):
    assert report.intact_frames > 3000
    assert report.intact_lost_unexplained == 0
    assert report.intact_delivered + report.intact_lost == report.intact_frames


def test_noise_false_accepts_are_rare(report):
    # Expected 10^4 * 2^-16 = 0.15; P(>= 4 | Poisson(0.15)) < 2e-5.
    assert report.noise_crc_checks >= 10_000
    assert report.noise_false_accepts <= 3
    assert report.mixed_false_accepts <= 3


def test_same_seed_gives_the_same_report():
    a = fuzz.run_fuzz(frames=1000, noise_candidates=1000, noise_bytes=10_000, seed=9)
    b = fuzz.run_fuzz(frames=1000, noise_candidates=1000, noise_bytes=10_000, seed=9)
    ignore = {"wall_s", "max_feed_ms"}
    assert {k: v for k, v in vars(a).items() if k not in ignore} == \
        {k: v for k, v in vars(b).items() if k not in ignore}


class _CrashingDecoder(FrameDecoder):
    def feed(self, data):
        if b"\xa5\x5a" in bytes(data):
            raise IndexError("planted bug")
        return super().feed(data)


class _SlowDecoder(FrameDecoder):
    def feed(self, data):
        if len(data) > 100:                 # burn 3 ms of CPU on all but tiny feeds
            end = time.thread_time() + 0.003
            while time.thread_time() < end:
                pass
        return super().feed(data)


def test_the_fuzzer_reports_a_decoder_that_raises():
    r = fuzz.run_fuzz(frames=200, noise_candidates=0, noise_bytes=0, seed=1,
                      decoder_factory=_CrashingDecoder)
    assert r.crashes > 0 and "planted bug" in r.examples[0]


def test_the_fuzzer_reports_a_decoder_that_is_too_slow():
    r = fuzz.run_fuzz(frames=300, noise_candidates=0, noise_bytes=0, seed=1,
                      hang_ms=1.0, decoder_factory=_SlowDecoder)
    assert r.hangs > 0


def test_the_fuzzer_reports_a_decoder_that_loses_frames():
    class Forgetful(FrameDecoder):
        def feed(self, data):
            return super().feed(data)[1:]       # drops one frame per call
    r = fuzz.run_fuzz(frames=2000, noise_candidates=0, noise_bytes=0, seed=1,
                      decoder_factory=Forgetful)
    assert r.intact_lost_unexplained > 0
