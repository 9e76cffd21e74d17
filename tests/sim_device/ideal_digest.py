"""The ``ideal`` profile's digest: a scripted session of the pure drive, hashed, and the
digests the emulator had before profiles existed (``test_emulator_profile_ideal.py``,
``test_emulator_profiles.py``).

The digests below were computed with this file's :func:`digest_run` at commit
2251ef4 (the last commit before the drive profiles existed): every frame the
drive emits (its wire values) and every ground-truth row (``repr`` of each
float, as the truth file writes them), over a scripted session -- handshake,
enable, a 55 mm-class move with accelerometer and camera noise, a hold, and a
DISABLE with the drive's safe stop. Any change to the plant, the servo, the
sensors, the random streams or the state machine of the default (ideal)
emulator changes them.

(The digests depend on IEEE-754 doubles and the platform's ``sin``/``cos``;
CPython on x86-64 Linux with glibc is what CI and this project run.)
"""

from __future__ import annotations

import hashlib
import math

from firmware_protocol import Disable, Enable, Hello, Setpoint, Status

from sim_device.config import load_config, with_changes
from sim_device.drive import Drive

GOLDEN = {
    "default": "9e3bd92cc359ec05a86dbfb6238e50fc286d28f3a15216693e9cb3944e3b016a",
    "small_angle": "eb63d0c525a1fce0c64866a5b08c6ba08b2f8f5cb464d54bb3f95e11145a4bdd",
    "stop": "3d2e6beeae758e1c91a492a6f942ac623f62f1b4935a6dfed195eb84c1d459fb",
}

TICKS = 1600


def _target_counts(i: int) -> int:
    """A smooth 50 mm move over 400 ticks starting at tick 100, then a hold [counts]."""
    s = min(max((i - 100) / 400.0, 0.0), 1.0)
    return int(round(50000 * (0.5 - 0.5 * math.cos(math.pi * s))))


def digest_run(name: str, **sections) -> str:
    """SHA-256 over the frames and truth rows of a scripted session of the pure drive.

    Parameters
    ----------
    name : {"default", "small_angle", "stop"}
        ``small_angle``: linearised plant; ``stop``: DISABLE in mid-move
        (the safe stop runs to the end).
    **sections
        Extra configuration changes (:func:`sim_device.config.with_changes`),
        e.g. ``profile=...`` once profiles exist.
    """
    cfg = load_config()
    if name == "small_angle":
        cfg = with_changes(cfg, plant={"small_angle": True})
    if sections:
        cfg = with_changes(cfg, **sections)
    d = Drive(cfg)
    h = hashlib.sha256()
    d.receive(Hello(version_major=1, version_minor=0, session=7))
    out: list = []
    disable_at = 300 if name == "stop" else None
    for i in range(TICKS):
        if i == 5:
            d.receive(Enable(session=7))
        elif i > 8:
            if disable_at is not None and i == disable_at:
                d.receive(Disable())
            elif disable_at is None or i < disable_at:
                d.receive(Setpoint(for_tick=d.tick_no - 3, position_counts=_target_counts(i)))
        d.tick(out)
        for cls, values in out:
            if cls is Status:
                values = values[:11]  # 1.1 added plan_fill in the reserved bytes (0 in a 1.0 session)
            h.update(f"{cls.NAME}{values!r}\n".encode())
        out.clear()
        h.update((",".join(repr(v) for v in d.row[:10]) + "\n").encode())  # 1.1 added on_plan
    counters = d.counters()
    assert counters.pop("plan")["ticks_on_plan"] == 0  # 1.1's plan counters: a 1.0 session has no plan
    h.update(repr(counters).encode())
    return h.hexdigest()
