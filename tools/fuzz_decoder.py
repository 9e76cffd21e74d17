#!/usr/bin/env python3
"""Fuzz the streaming frame decoder with random, mutated and noise frames.

Three campaigns, all deterministic for a given ``--seed``:

1. **mixed stream** (``--frames`` items): intact frames of random messages,
   mutated frames (bit flips, byte substitutions, truncation, deletion,
   insertion, corrupted LEN / TYPE, splices of two frames) and random garbage,
   concatenated and fed in random chunk sizes (1 ... 512 bytes). Oracle: every
   intact frame must come out, in order, and nothing else should (anything
   else is a false accept, expected at about 2^-16 per corrupted candidate).
2. **noise candidates** (``--noise-candidates``): a sync pair followed by a
   header that passes the TYPE/LEN checks and random bytes for the rest, so
   that each one reaches the CRC gate. Accepted ones are false accepts from
   pure noise; the expected rate is 2^-16 = 1.53e-5 per CRC check.
3. **uniform noise** (``--noise-bytes``): plain random bytes.

For every ``feed`` call it counts a *crash* (any exception), a *hang* (the
call used more than ``--hang-ms`` of thread CPU time, and still does when the
same buffered bytes and chunk are replayed on a fresh decoder -- so machine
noise does not count; a 2 s wall-clock SIGALRM bound also interrupts a true
infinite loop) and an *invariant violation* (buffer not bounded, byte
accounting broken, a result that is not a Frame of a registered message).

Usage::

    python tools/fuzz_decoder.py                      # 10^6 + 10^6, ~1 min
    python tools/fuzz_decoder.py --frames 10000 --noise-candidates 10000

Importable: :func:`run_fuzz` returns a :class:`FuzzReport` (used by the test
suite with ~10^4 frames).
"""

from __future__ import annotations

import argparse
import gc
import math
import random
import signal
import struct
import sys
import threading
import time
from collections import deque
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable

try:
    import firmware_protocol  # noqa: F401
except ImportError:  # run from a checkout without `pip install -e .`
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from firmware_protocol import REGISTRY, Frame, FrameDecoder, encode_frame
from firmware_protocol.constants import INVALID_TYPE_IDS, MAX_FRAME_SIZE, MAX_PAYLOAD, SYNC

__all__ = ["FuzzReport", "run_fuzz", "random_message", "mutate", "main"]

P_FALSE_ACCEPT = 2.0 ** -16
_CLASSES = [REGISTRY[t] for t in sorted(REGISTRY)]
_PRINTABLE = "".join(chr(c) for c in range(0x20, 0x7F))


class _Hang(Exception):
    pass


@dataclass
class FuzzReport:
    """Result of :func:`run_fuzz` (all counts; times in seconds)."""

    seed: int
    frames_fed: int = 0
    intact_frames: int = 0
    mutated_frames: int = 0
    garbage_chunks: int = 0
    bytes_fed: int = 0
    feeds: int = 0
    crashes: int = 0
    hangs: int = 0
    invariant_violations: int = 0
    max_feed_ms: float = 0.0
    slow_not_reproduced: int = 0
    intact_delivered: int = 0
    intact_lost: int = 0
    intact_lost_unexplained: int = 0
    mutations_reconstructed: int = 0
    mixed_false_accepts: int = 0
    mixed_crc_checks: int = 0
    noise_candidates_fed: int = 0
    noise_crc_checks: int = 0
    noise_false_accepts: int = 0
    uniform_bytes: int = 0
    uniform_crc_checks: int = 0
    uniform_false_accepts: int = 0
    wall_s: float = 0.0
    examples: list[str] = field(default_factory=list)

    @property
    def noise_rate(self) -> float:
        """False accepts per CRC check in the noise-candidate campaign."""
        return self.noise_false_accepts / self.noise_crc_checks if self.noise_crc_checks else 0.0

    def table(self) -> str:
        """Human-readable report."""
        lo, hi = _poisson_ci(self.noise_false_accepts)
        n = max(self.noise_crc_checks, 1)
        expected = self.noise_crc_checks * P_FALSE_ACCEPT
        rows = [
            ("seed", self.seed),
            ("frames fed (mixed stream)", self.frames_fed),
            ("  intact / mutated / garbage", f"{self.intact_frames} / {self.mutated_frames}"
                                             f" / {self.garbage_chunks}"),
            ("bytes fed (all campaigns)", self.bytes_fed),
            ("feed() calls", self.feeds),
            ("crashes", self.crashes),
            ("hangs", self.hangs),
            ("invariant violations", self.invariant_violations),
            ("slowest feed() [ms CPU, replayed]", f"{self.max_feed_ms:.3f}"),
            ("  slow feeds not reproduced on replay", self.slow_not_reproduced),
            ("intact frames delivered", self.intact_delivered),
            ("intact frames lost", self.intact_lost),
            ("  not after a rebuilt/false frame", self.intact_lost_unexplained),
            ("mutations that rebuilt the frame", self.mutations_reconstructed),
            ("mixed: CRC checks (on real frames) / false accepts",
             f"{self.mixed_crc_checks} ({self.intact_delivered + self.mutations_reconstructed})"
             f" / {self.mixed_false_accepts}"),
            ("noise candidates fed", self.noise_candidates_fed),
            ("noise: CRC checks", self.noise_crc_checks),
            ("noise: false accepts", f"{self.noise_false_accepts} (expected {expected:.1f})"),
            ("noise: false-accept rate", f"{self.noise_rate:.3e} per check "
                                         f"(95% CI {lo / n:.2e} .. {hi / n:.2e})"),
            ("  vs 2^-16 = 1.526e-05", f"ratio {self.noise_rate / P_FALSE_ACCEPT:.2f}"),
            ("uniform noise: bytes / CRC checks / accepts",
             f"{self.uniform_bytes} / {self.uniform_crc_checks} / "
             f"{self.uniform_false_accepts}"),
            ("wall time [s]", f"{self.wall_s:.1f}"),
        ]
        width = max(len(k) for k, _ in rows)
        return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)


def _poisson_ci(k: int) -> tuple[float, float]:
    """Approximate 95% interval for a Poisson count (Wilson-Hilferty)."""
    def q(kk: float, z: float) -> float:
        return kk * (1 - 1 / (9 * kk) + z / (3 * math.sqrt(kk))) ** 3
    lo = 0.0 if k == 0 else q(k, -1.96)
    hi = q(k + 1, 1.96)
    return lo, hi


def random_message(rng: random.Random):
    """A message of a random registered type with random in-range fields."""
    cls = rng.choice(_CLASSES)
    values = []
    for spec in cls.FIELDS:
        if spec.kind == "int":
            values.append(rng.randint(int(spec.lo), int(spec.hi)))
        elif spec.kind == "array":
            values.append(tuple(rng.randint(int(spec.lo), int(spec.hi)) for _ in range(spec.count)))
        elif spec.kind == "float":
            while True:
                (x,) = struct.unpack("<f", rng.randbytes(4))
                if x == x:  # not NaN: the oracle compares with ==
                    values.append(x)
                    break
        else:
            values.append("".join(rng.choices(_PRINTABLE, k=rng.randint(0, spec.size))))
    return cls(**{spec.name: value for spec, value in zip(cls.FIELDS, values)})


def mutate(rng: random.Random, frame: bytes, other: bytes) -> bytes:
    """A corrupted copy of ``frame``: contains neither ``frame`` nor ``other``
    (a splice can rebuild ``other``), so it holds no valid frame by design."""
    while True:
        b = _mutate_once(rng, frame, other)
        if frame not in b and other not in b:
            return b


def _mutate_once(rng: random.Random, frame: bytes, other: bytes) -> bytes:
    b = bytearray(frame)
    kind = rng.randrange(8)
    if kind == 0:                                   # 1 ... 8 bit flips
        for pos in rng.sample(range(len(b) * 8), rng.randint(1, 8)):
            b[pos >> 3] ^= 1 << (pos & 7)
    elif kind == 1:                                 # byte substitution
        i = rng.randrange(len(b))
        b[i] ^= rng.randint(1, 255)
    elif kind == 2:                                 # truncation
        del b[rng.randint(1, len(b) - 1):]
    elif kind == 3:                                 # deletion
        del b[rng.randrange(len(b))]
    elif kind == 4:                                 # insertion
        i = rng.randrange(1, len(b))
        b[i:i] = rng.randbytes(rng.randint(1, 4))
    elif kind == 5:                                 # LEN corrupted
        b[2] = (b[2] + rng.randint(1, 255)) & 0xFF
    elif kind == 6:                                 # TYPE corrupted
        b[3] = (b[3] + rng.randint(1, 255)) & 0xFF
    else:                                           # splice of two frames
        cut = rng.randint(1, len(b) - 1)
        b = b[:cut] + other[rng.randint(1, len(other) - 1):]
    return bytes(b)


class _Feeder:
    """Calls decoder.feed with crash / hang / invariant accounting."""

    def __init__(self, report: FuzzReport, factory: Callable[[], FrameDecoder],
                 hang_ms: float, hard_timeout_s: float | None) -> None:
        self.report = report
        self.factory = factory
        self.decoder = factory()
        self.hang_s = hang_ms / 1000.0
        self.fed = 0
        self.alarm = (hard_timeout_s is not None and hasattr(signal, "setitimer")
                      and threading.current_thread() is threading.main_thread())
        self.hard = hard_timeout_s or 0.0
        self.tail = b""   # last bytes fed: the decoder's buffer is a suffix of them

    def _example(self, text: str) -> None:
        if len(self.report.examples) < 10:
            self.report.examples.append(text)

    def feed(self, chunk: bytes) -> list:
        r = self.report
        r.feeds += 1
        r.bytes_fed += len(chunk)
        self.fed += len(chunk)
        buffered = self.decoder.buffered
        held_before = self.tail[len(self.tail) - buffered:] if buffered else b""
        t0 = time.thread_time()   # CPU time: immune to being descheduled
        try:
            if self.alarm:
                signal.setitimer(signal.ITIMER_REAL, self.hard)
            try:
                out = self.decoder.feed(chunk)
            finally:
                if self.alarm:
                    signal.setitimer(signal.ITIMER_REAL, 0)
        except _Hang:
            r.hangs += 1
            self._example(f"hang (> {self.hard} s) on chunk {chunk.hex()}")
            self._restart()
            return []
        except Exception as exc:  # noqa: BLE001 - counting crashes is the point
            r.crashes += 1
            self._example(f"crash {type(exc).__name__}: {exc} on chunk {chunk.hex()}")
            self._restart()
            return []
        dt = time.thread_time() - t0
        self.tail = (self.tail + chunk)[-MAX_FRAME_SIZE:]
        if dt > self.hang_s:
            # Replay the same buffered bytes + chunk on a fresh decoder: only a
            # slowness that reproduces is the decoder's (a VM can bill a
            # page-fault storm or stolen time to this thread).
            dt = min(dt, self._replay_time(held_before, chunk))
            if dt > self.hang_s:
                r.hangs += 1
                self._example(f"slow feed {dt * 1e3:.1f} ms CPU on {len(chunk)} bytes")
            else:
                r.slow_not_reproduced += 1
        r.max_feed_ms = max(r.max_feed_ms, dt * 1e3)
        self._check(out)
        return out

    def _replay_time(self, held: bytes, chunk: bytes) -> float:
        d = self.factory()
        d.feed(held)
        t0 = time.thread_time()
        d.feed(chunk)
        return time.thread_time() - t0

    def _restart(self) -> None:
        self.decoder = self.factory()
        self.fed = 0
        self.tail = b""

    def _check(self, out) -> None:
        d = self.decoder
        ok = isinstance(out, list) and d.buffered < MAX_FRAME_SIZE
        ok = ok and d.bytes_in == self.fed == d.bytes_valid + d.bytes_invalid + d.buffered
        if ok:
            for fr in out:
                if not (isinstance(fr, Frame) and 0 <= fr.seq <= 0xFFFF
                        and REGISTRY.get(type(fr.message).TYPE_ID) is type(fr.message)):
                    ok = False
                    break
        if not ok:
            self.report.invariant_violations += 1
            self._example(f"invariant violated: buffered={d.buffered} "
                          f"bytes_in={d.bytes_in} fed={self.fed}")

    def crc_checks_and_accepts(self) -> tuple[int, int]:
        d = self.decoder
        accepts = d.frames + d.unknown_types + d.decode_errors
        return d.crc_errors + accepts, accepts

    def _alarm_handler(self, signum, frame):  # pragma: no cover - only on a hang
        raise _Hang()

    def __enter__(self):
        if self.alarm:
            self._old = signal.signal(signal.SIGALRM, self._alarm_handler)
        return self

    def __exit__(self, *exc):
        if self.alarm:
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, self._old)


def _feed_in_chunks(rng: random.Random, feeder: _Feeder, data: bytes, results: list) -> None:
    gc.collect(0)
    i = 0
    while i < len(data):
        n = rng.randint(1, 512)
        results += feeder.feed(data[i:i + n])
        i += n


def _mixed(rng, report, feeder, frames: int) -> None:
    expected: deque = deque()
    seq = 0
    stream = bytearray()
    delivered: list = []
    overlap = [False]
    prev = encode_frame(random_message(rng), 0)
    for _ in range(frames):
        msg = random_message(rng)
        frame = encode_frame(msg, seq)
        roll = rng.random()
        if roll < 0.4:
            report.intact_frames += 1
            expected.append(((seq, msg), True))
            stream += frame
            seq = (seq + 1) & 0xFFFF
        elif roll < 0.85:
            report.mutated_frames += 1
            expected.append(((seq, msg), False))
            stream += mutate(rng, frame, prev)
            seq = (seq + 1) & 0xFFFF
        else:
            report.garbage_chunks += 1
            junk = bytearray(rng.randbytes(rng.randint(1, 80)))
            if rng.random() < 0.3:  # half a sync, or a sync with a random header
                junk[rng.randrange(len(junk)):] = SYNC[: rng.randint(1, 2)] + junk[:3]
            stream += junk
        prev = frame
        report.frames_fed += 1
        if len(stream) > 4096:
            _feed_in_chunks(rng, feeder, bytes(stream), delivered)
            stream.clear()
            _match(report, expected, delivered, overlap)
    stream += bytes(MAX_FRAME_SIZE)   # zeros flush every pending candidate
    _feed_in_chunks(rng, feeder, bytes(stream), delivered)
    _match(report, expected, delivered, overlap)
    tail_lost = sum(intact for _, intact in expected)
    report.intact_lost += tail_lost
    report.intact_lost_unexplained += tail_lost if not overlap[0] else 0
    expected.clear()
    report.mixed_crc_checks, _ = feeder.crc_checks_and_accepts()


def _match(report, expected: deque, delivered: list, overlap: list) -> None:
    """Greedy in-order match of delivered frames against the frames fed.

    ``expected`` holds ((seq, message), intact) for every intact *and* every
    mutated frame in stream order. A delivered frame equal to an intact one is
    a correct delivery; equal to the original of a mutated one means the
    mutation happened to rebuild the frame bytes (e.g. a deleted last byte
    re-supplied by the next item's first byte) -- correct too; anything else
    passed the CRC by chance: a false accept.

    Intact frames skipped on the way are lost. A rebuilt or false frame may
    legitimately have swallowed the start of the next intact frame(s), so
    ``overlap[0]`` remembers whether one was accepted since the last clean
    delivery; losses without that excuse are counted as unexplained (a
    decoder bug).
    """
    for fr in delivered:
        key = (fr.seq, fr.message)
        intact_passed = 0
        for skip, (candidate, intact) in enumerate(expected):
            if candidate == key:
                for _ in range(skip):
                    if expected.popleft()[1]:
                        report.intact_lost += 1
                        report.intact_lost_unexplained += not overlap[0]
                if expected.popleft()[1]:
                    report.intact_delivered += 1
                    overlap[0] = False
                else:
                    report.mutations_reconstructed += 1
                    overlap[0] = True
                break
            intact_passed += intact
            if intact_passed > 8:   # mutated entries may be skipped freely
                report.mixed_false_accepts += 1
                overlap[0] = True
                break
        else:
            report.mixed_false_accepts += 1
            overlap[0] = True
    delivered.clear()


def _noise_candidates(rng, report, feeder, count: int) -> None:
    valid_unknown = [t for t in range(256)
                     if t not in REGISTRY and t not in INVALID_TYPE_IDS]
    stream = bytearray()
    sink: list = []
    for _ in range(count):
        if rng.random() < 0.5:
            cls = rng.choice(_CLASSES)
            type_id, length = cls.TYPE_ID, cls.SIZE
        else:
            type_id, length = rng.choice(valid_unknown), rng.randint(0, MAX_PAYLOAD)
        stream += SYNC + bytes((length, type_id)) + rng.randbytes(length + 4)
        report.noise_candidates_fed += 1
        if len(stream) > 8192:
            _feed_in_chunks(rng, feeder, bytes(stream), sink)
            stream.clear()
            sink.clear()
    stream += bytes(MAX_FRAME_SIZE)
    _feed_in_chunks(rng, feeder, bytes(stream), sink)
    report.noise_crc_checks, report.noise_false_accepts = feeder.crc_checks_and_accepts()


def _uniform(rng, report, feeder, nbytes: int) -> None:
    sink: list = []
    left = nbytes
    while left > 0:
        block = rng.randbytes(min(left, 65536))
        left -= len(block)
        _feed_in_chunks(rng, feeder, block, sink)
        sink.clear()
    report.uniform_bytes = nbytes
    report.uniform_crc_checks, report.uniform_false_accepts = feeder.crc_checks_and_accepts()


def run_fuzz(frames: int = 1_000_000, noise_candidates: int | None = None,
             noise_bytes: int | None = None, seed: int = 0, hang_ms: float = 50.0,
             hard_timeout_s: float | None = 2.0,
             decoder_factory: Callable[[], FrameDecoder] = FrameDecoder) -> FuzzReport:
    """Run the three campaigns and return the report.

    Parameters
    ----------
    frames : int
        Items in the mixed stream.
    noise_candidates : int, optional
        Noise frames reaching the CRC gate (default: ``frames``).
    noise_bytes : int, optional
        Uniform random bytes (default: ``10 * frames``).
    seed : int
        Seed of the generator; the same seed gives the same report counts.
    hang_ms : float
        A ``feed`` call using more CPU time than this counts as a hang.
    hard_timeout_s : float or None
        SIGALRM bound that interrupts a stuck call (main thread only).
    decoder_factory : callable
        Makes a fresh decoder (lets tests plug in a deliberately broken one).
    """
    rng = random.Random(seed)
    report = FuzzReport(seed=seed)
    t0 = time.perf_counter()
    gc_was_enabled = gc.isenabled()
    gc.disable()   # collections run between batches, outside the timed calls
    campaigns = [(_mixed, frames),
                 (_noise_candidates, frames if noise_candidates is None else noise_candidates),
                 (_uniform, 10 * frames if noise_bytes is None else noise_bytes)]
    try:
        for campaign, size in campaigns:
            with _Feeder(report, decoder_factory, hang_ms, hard_timeout_s) as feeder:
                campaign(rng, report, feeder, size)
    finally:
        if gc_was_enabled:
            gc.enable()
    report.wall_s = time.perf_counter() - t0
    return report


def main(argv: list[str] | None = None) -> int:
    """CLI entry point; exit status 1 on any crash, hang or invariant violation."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=1_000_000,
                        help="items in the mixed stream (default 1e6)")
    parser.add_argument("--noise-candidates", type=int, default=None,
                        help="noise frames reaching the CRC gate (default = --frames)")
    parser.add_argument("--noise-bytes", type=int, default=None,
                        help="uniform random bytes (default = 10 x --frames)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--hang-ms", type=float, default=50.0,
                        help="per-feed CPU-time bound counted as a hang")
    parser.add_argument("--json", action="store_true", help="print the report as JSON")
    args = parser.parse_args(argv)
    report = run_fuzz(args.frames, args.noise_candidates, args.noise_bytes,
                      args.seed, args.hang_ms)
    if args.json:
        import json
        print(json.dumps({**asdict(report), "noise_rate": report.noise_rate}, indent=2))
    else:
        print(report.table())
        for line in report.examples:
            print("example:", line[:300])
    bad = report.crashes or report.hangs or report.invariant_violations
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
