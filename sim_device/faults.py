"""Fault injection: spec parsing and the injector the link consults.

Spec strings (``--fault``, repeatable) are ``kind:key=value,key=value``; the
YAML ``faults:`` list takes the same strings or mappings with a ``kind`` key.
Times (``at``, ``from``, ``until``) are seconds after the session started
(the first accepted HELLO), converted to whole ticks.

=============  ==============================================  =================
kind           keys                                            effect
=============  ==============================================  =================
corrupt        rate (per byte), [type, dir, from, until]        XOR a random non-zero byte
drop           rate (per frame), [type, dir, from, until]       frame never sent / never seen
duplicate      rate, [type, dir, from, until]                   frame sent / seen twice (same SEQ)
delay          ms, rate, [type, from, until]                    frame released ``ms`` later (overtaken)
nodetect       rate, [from, until]                              CAMERA quality 0 (no detection)
stall          at, ms                                           drive sends and processes nothing
hostpause      at, ms                                           (lockstep) host frames held ``ms``, then
                                                                delivered in order; the drive ticks on
disconnect     at                                               close the pty, flush truth, exit 0
fault          at, code                                         latch a drive fault (e.g. OVERCURRENT)
=============  ==============================================  =================

``type`` is a message name (``SENSOR``, ``CAMERA``, ``SETPOINT``, ...) or
``ANY`` (default); ``dir`` is ``tx`` (drive -> host, default) or ``rx``
(host -> drive, for corrupt / drop / duplicate).
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass

from firmware_protocol import REGISTRY, Direction, FaultCode

from .errors import FaultSpecError, quote

__all__ = ["FaultSpec", "parse_fault", "FaultInjector", "KINDS"]

_NAMES = {cls.NAME: cls for cls in REGISTRY.values()}

KINDS: dict[str, tuple[set, set]] = {
    # kind: (required keys, optional keys)
    "corrupt": ({"rate"}, {"type", "dir", "from", "until"}),
    "drop": ({"rate"}, {"type", "dir", "from", "until"}),
    "duplicate": ({"rate"}, {"type", "dir", "from", "until"}),
    "delay": ({"ms", "rate"}, {"type", "from", "until"}),
    "nodetect": ({"rate"}, {"from", "until"}),
    "stall": ({"at", "ms"}, set()),
    "hostpause": ({"at", "ms"}, set()),
    "disconnect": ({"at"}, set()),
    "fault": ({"at", "code"}, set()),
}


@dataclass(frozen=True)
class FaultSpec:
    """One validated fault-injection entry.

    Attributes
    ----------
    kind : str
        See the module table.
    rate : float
        Probability per byte (corrupt) or per frame (others), 0 ... 1.
    type : str
        Message name the fault applies to, or ``"ANY"``.
    dir : str
        ``"tx"`` (drive -> host) or ``"rx"`` (host -> drive).
    start, until : float
        Active window [s after session start]; ``until`` may be ``inf``.
    at : float
        Time of a one-shot event [s after session start].
    ms : float
        Stall length or extra delay [ms].
    code : int
        FaultCode for ``fault``.
    text : str
        The spec as given (for messages).
    """

    kind: str
    rate: float = 0.0
    type: str = "ANY"
    dir: str = "tx"
    start: float = 0.0
    until: float = math.inf
    at: float = 0.0
    ms: float = 0.0
    code: int = 0
    text: str = ""


#: Latest time a one-shot event or a window edge may name [s after session start]
#: (11.6 days; keeps every tick count an exact, small integer).
MAX_TIME = 1.0e6
#: Longest stall or extra delay [ms] (one hour).
MAX_MS = 3.6e6

def _number(value, key: str, where: str, lo: float, hi: float, allow_inf: bool = False) -> float:
    """A finite number in ``[lo, hi]`` (``+inf`` too if ``allow_inf``)."""
    if isinstance(value, bool):
        raise FaultSpecError(f"{where}: {key}={quote(value)} is not a number")
    try:
        v = float(value)
    except (TypeError, ValueError, OverflowError):
        raise FaultSpecError(f"{where}: {key}={quote(value)} is not a number") from None
    if allow_inf and v == math.inf:
        return v
    if not math.isfinite(v) or not lo <= v <= hi:
        rng = f"[{lo:g}, {hi:g}]" + (" or inf" if allow_inf else "")
        raise FaultSpecError(f"{where}: {key}={quote(value)} out of range {rng}")
    return v


def _split_pairs(rest: str, where: str) -> dict:
    """The ``key=value,key=value`` part of a spec string, as a dict of stripped strings.

    Raises
    ------
    FaultSpecError
        A part without ``=`` or without a key, or a key given twice.
    """
    kv: dict = {}
    if rest.strip():
        for part in rest.split(","):
            key, eq, value = part.partition("=")
            if not eq or not key.strip():
                raise FaultSpecError(f"{where}: expected key=value, got {quote(part)}")
            if key.strip() in kv:
                raise FaultSpecError(f"{where}: {key.strip()} given twice")
            kv[key.strip()] = value.strip()
    return kv


def _split_item(item, where: str) -> tuple[str, dict, str]:
    """A spec string or mapping as ``(kind, keys, text)``; ``kind`` not yet stripped.

    Raises
    ------
    FaultSpecError
        Neither a string nor a mapping, or a malformed ``key=value`` part.
    """
    if isinstance(item, str):
        text = item.strip()
        kind, _, rest = text.partition(":")
        kv = _split_pairs(rest, where)
    elif isinstance(item, dict):
        kv = {str(k): v for k, v in item.items()}
        kind = str(kv.pop("kind", ""))
        text = kind + ":" + ",".join(f"{k}={v}" for k, v in kv.items())
    else:
        raise FaultSpecError(f"{where}: expected a spec string or a mapping, got {quote(item)}")
    return kind, kv, text


def _check_keys(kind: str, kv: dict, where: str) -> None:
    """Check that ``kind`` is known and ``kv`` has its required keys and no others.

    Raises
    ------
    FaultSpecError
        Unknown kind, unknown key (the first in sorted order) or missing keys.
    """
    if kind not in KINDS:
        raise FaultSpecError(f"{where}: unknown fault kind {quote(kind)} (known: "
                             + ", ".join(KINDS) + ")")
    required, optional = KINDS[kind]
    unknown = set(kv) - required - optional
    if unknown:
        raise FaultSpecError(f"{where}: unknown key {quote(sorted(unknown)[0])} for {kind} "
                             f"(allowed: {', '.join(sorted(required | optional))})")
    missing = required - set(kv)
    if missing:
        raise FaultSpecError(f"{where}: {kind} needs {', '.join(sorted(missing))}")


def _parse_numbers(kv: dict, where: str) -> dict:
    """The numeric keys given: ``rate`` in [0, 1], ``ms`` in (0, MAX_MS] [ms], ``at`` and
    ``from`` (as ``start``) in [0, MAX_TIME] [s], ``until`` in [0, MAX_TIME] [s] or ``inf``.

    Raises
    ------
    FaultSpecError
        A value that is not a number or out of its range.
    """
    f: dict = {}
    if "rate" in kv:
        f["rate"] = _number(kv["rate"], "rate", where, 0.0, 1.0)
    if "ms" in kv:
        f["ms"] = _number(kv["ms"], "ms", where, 0.0, MAX_MS)
        if f["ms"] <= 0:
            raise FaultSpecError(f"{where}: ms must be > 0")
    # at / from must be finite (they become tick numbers); until may be inf
    for key, attr in (("at", "at"), ("from", "start"), ("until", "until")):
        if key in kv:
            f[attr] = _number(kv[key], key, where, 0.0, MAX_TIME, allow_inf=key == "until")
    return f


def _parse_route(kv: dict, where: str) -> tuple[str, str]:
    """The ``(dir, type)`` of a spec: ``tx`` or ``rx`` (default ``tx``), and ``ANY`` (default) or
    a message name sent in that direction; both case-insensitive.

    Raises
    ------
    FaultSpecError
        Unknown direction, unknown message, or a message not sent in that direction.
    """
    direction = str(kv.get("dir", "tx")).lower()
    if direction not in ("tx", "rx"):
        raise FaultSpecError(f"{where}: dir={quote(kv['dir'])}: expected tx or rx")
    mtype = str(kv.get("type", "ANY")).upper()
    if mtype != "ANY":
        cls = _NAMES.get(mtype)
        if cls is None:
            raise FaultSpecError(f"{where}: type={quote(kv['type'])}: unknown message "
                                 f"(known: ANY, {', '.join(_NAMES)})")
        want = Direction.DRIVE_TO_HOST if direction == "tx" else Direction.HOST_TO_DRIVE
        if cls.DIRECTION is not want:
            raise FaultSpecError(f"{where}: type={mtype} is not sent in direction {direction}")
    return direction, mtype


def _parse_code(code_value, where: str) -> int:
    """A :class:`FaultCode` given by name (case-insensitive) or number, as an int; not NONE.

    Raises
    ------
    FaultSpecError
        Not a FaultCode, or NONE.
    """
    code = str(code_value).upper()
    try:
        value = FaultCode[code] if not code.isdigit() else FaultCode(int(code))
    except (KeyError, ValueError):
        raise FaultSpecError(f"{where}: code={quote(code_value)}: expected one of "
                             + ", ".join(c.name for c in FaultCode if c) ) from None
    if value == FaultCode.NONE:
        raise FaultSpecError(f"{where}: code=NONE is not a fault")
    return int(value)


def parse_fault(item, where: str) -> FaultSpec:
    """Validate one spec string or mapping.

    Parameters
    ----------
    item : str or dict
        ``"drop:type=SENSOR,rate=0.01"`` or ``{"kind": "drop", "type": "SENSOR",
        "rate": 0.01}``.
    where : str
        Prefix for error messages (``--fault ...`` or ``file: faults[3]``).

    Raises
    ------
    FaultSpecError
        Unknown kind or key, missing key, bad value.
    """
    kind, kv, text = _split_item(item, where)
    kind = kind.strip()
    _check_keys(kind, kv, where)
    f: dict = {"kind": kind, "text": text}
    f.update(_parse_numbers(kv, where))
    f["dir"], f["type"] = _parse_route(kv, where)
    if "code" in kv:
        f["code"] = _parse_code(kv["code"], where)
    if f.get("until", math.inf) < f.get("start", 0.0):
        raise FaultSpecError(f"{where}: until is before from")
    return FaultSpec(**f)

class FaultInjector:
    """Applies the configured faults; counts every injected event.

    Parameters
    ----------
    specs : sequence of FaultSpec
    tick_rate : int
        Ticks per second (converts times to ticks).
    rng : random.Random
        Dedicated random stream (fault decisions never disturb the noise).

    Attributes
    ----------
    counts : dict
        Event name -> number injected (reported at exit).
    tx_active, rx_active : bool
        Any per-frame fault configured in that direction (fast path).
    """

    def __init__(self, specs, tick_rate: int, rng: random.Random) -> None:
        self.rate = tick_rate
        self.rng = rng
        self.session_n: int | None = None
        self.counts: dict[str, int] = {}
        self.tx = [s for s in specs if s.dir == "tx" and s.kind in
                   ("corrupt", "drop", "duplicate", "delay")]
        self.rx = [s for s in specs if s.dir == "rx" and s.kind in
                   ("corrupt", "drop", "duplicate")]
        self.nodetect_specs = [s for s in specs if s.kind == "nodetect"]
        self.events = sorted((s for s in specs if s.kind in ("stall", "hostpause", "disconnect", "fault")),
                             key=lambda s: s.at)
        self.tx_active = bool(self.tx)
        self.rx_active = bool(self.rx)
        self._skip = {}   # corrupt spec -> bytes until the next corrupted byte

    def _count(self, name: str, n: int = 1) -> None:
        self.counts[name] = self.counts.get(name, 0) + n

    def start_session(self, n: int) -> None:
        """Note the run tick of the first accepted HELLO (time origin); once."""
        if self.session_n is None:
            self.session_n = n

    def _window(self, spec: FaultSpec, n: int) -> bool:
        if self.session_n is None:
            return False
        t = (n - self.session_n) / self.rate
        return spec.start <= t < spec.until

    def ticks(self, seconds: float) -> int:
        """Seconds -> whole ticks (rounded)."""
        return int(round(seconds * self.rate))

    def due_events(self, n: int) -> list[FaultSpec]:
        """One-shot events (stall, disconnect, fault) scheduled for run tick ``n``."""
        if self.session_n is None or not self.events:
            return []
        rel = n - self.session_n
        out = []
        while self.events and self.ticks(self.events[0].at) <= rel:
            out.append(self.events.pop(0))
        return out

    def nodetect(self, n: int) -> bool:
        """Should the CAMERA frame emitted at ``n`` report no detection?"""
        for s in self.nodetect_specs:
            if self._window(s, n) and self.rng.random() < s.rate:
                self._count("nodetect")
                return True
        return False

    def _corrupt(self, spec: FaultSpec, data: bytes) -> bytes:
        # Geometric skipping: draw the distance to the next corrupted byte
        # once per corruption instead of one random number per byte.
        p = spec.rate
        if p <= 0.0:
            return data
        skip = self._skip.get(spec)
        if skip is None:
            skip = self._gap(p)
        n = len(data)
        if skip >= n:
            self._skip[spec] = skip - n
            return data
        buf = bytearray(data)
        i = skip
        hits = 0
        while i < n:
            buf[i] ^= self.rng.randrange(1, 256)
            hits += 1
            i += 1 + self._gap(p)
        self._skip[spec] = i - n
        self._count("corrupt_bytes", hits)
        self._count("corrupt_frames")
        return bytes(buf)

    def _gap(self, p: float) -> int:
        if p >= 1.0:
            return 0
        u = 1.0 - self.rng.random()
        return int(math.log(u) / math.log1p(-p))

    def apply_tx(self, name: str, frame: bytes, n: int) -> list[tuple[bytes, int, bool]]:
        """Drive -> host: what to put on the wire for one frame.

        Returns
        -------
        list of (bytes, extra_delay_ticks, intact)
            Empty if dropped; two entries if duplicated; ``intact`` is False if
            bytes were corrupted.
        """
        out = [(frame, 0, True)]
        for s in self.tx:
            if (s.type != "ANY" and s.type != name) or not self._window(s, n):
                continue
            kind = s.kind
            if kind == "corrupt":
                out = [(d2, dl, ok and d2 == d) for d, dl, ok in out
                       for d2 in (self._corrupt(s, d),)]
            elif self.rng.random() < s.rate:
                if kind == "drop":
                    self._count(f"drop_{name}")
                    return []
                if kind == "duplicate":
                    self._count(f"duplicate_{name}")
                    out = out + [out[-1]]
                elif kind == "delay":
                    self._count(f"delay_{name}")
                    extra = max(1, math.ceil(s.ms * self.rate / 1000.0))
                    out = [(d, dl + extra, ok) for d, dl, ok in out]
        return out

    def apply_rx_bytes(self, data: bytes, n: int) -> bytes:
        """Host -> drive byte corruption (before the decoder)."""
        for s in self.rx:
            if s.kind == "corrupt" and self._window(s, n):
                data = self._corrupt(s, data)
        return data

    def apply_rx_frames(self, frames: list, n: int) -> list:
        """Host -> drive frame drop / duplication (after the decoder)."""
        specs = [s for s in self.rx if s.kind in ("drop", "duplicate") and self._window(s, n)]
        if not specs:
            return frames
        out = []
        for fr in frames:
            name = fr.message.NAME
            copies = 1
            for s in specs:
                if s.type != "ANY" and s.type != name:
                    continue
                if self.rng.random() < s.rate:
                    if s.kind == "drop":
                        copies = 0
                        self._count(f"rx_drop_{name}")
                        break
                    copies += 1
                    self._count(f"rx_duplicate_{name}")
            out.extend([fr] * copies)
        return out
