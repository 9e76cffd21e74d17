"""Plausibility of the drive's SENSOR values: reject single bad ones, trip on persistent ones.

A CRC-valid frame can still carry values no machine can have: a dead
accelerometer stuck at ``INT32_MIN``, a force of −2.1 MN, an encoder that
jumps to the end of its range. Fed to the estimator such a value becomes a
fake tip error of tens of millimetres (a "following error" trip for a
sensor fault) or, worse, a plausible-looking wrong estimate. So every SENSOR
value is checked against the session's HELLO_ACK before it is used
(:class:`firmware_protocol.SensorLimits`, docs/protocol.md §11 "valid"):

=============  ==================================================  ==========================
sensor         rejected when                                        instead
=============  ==================================================  ==========================
encoder        outside the announced travel ± 1 mm, or moved more   not fused (the estimator
               than 10 m/s · T (+10 counts) per tick since the      predicts through)
               last accepted reading
accelerometer  ``|raw|`` beyond 1 % over full scale (rejected);    not fused
               within one LSB of full scale (clipped)
force          ``|F|`` beyond the announced clamp + 1 % + 1 N        the last accepted force
=============  ==================================================  ==========================

One bad reading is counted and survived. A sensor whose readings were
rejected or clipped on more than ``runtime.sensor_reject_limit`` of the last
:data:`WINDOW` ticks has failed: the run trips ``estimator`` (exit 26)
naming the sensor and its last value. The clean path costs a few
comparisons in the tick (:meth:`rasidctl.runtime.intake.Intake.sensor`);
this class is only called for a bad value.
"""

from __future__ import annotations

import math
from collections import deque

from firmware_protocol import SensorLimits

#: Ticks over which a sensor's rejections are counted.
WINDOW = 100
#: Sensors checked, in the order the summary lists them.
SENSORS = ("encoder", "accelerometer", "force", "camera")


class SensorGuard:
    """Counts implausible SENSOR values per sensor and judges persistence.

    Parameters
    ----------
    limits : SensorLimits
        Device-unit bounds from the session's HELLO_ACK.
    reject_limit : float
        Fraction of the last :data:`WINDOW` ticks with a rejected or clipped
        reading beyond which a sensor has failed (``runtime.sensor_reject_limit``).
    encoder_step : int
        Largest plausible encoder change per tick [count].
    """

    def __init__(self, limits: SensorLimits, reject_limit: float, encoder_step: int) -> None:
        self.limits = limits
        self.encoder_step = int(encoder_step)
        self._limit = int(math.floor(reject_limit * WINDOW))
        self.counts = {name: {"rejected": 0, "clipped": 0} for name in SENSORS}
        self.last_bad: dict = {}
        self._recent = {name: deque() for name in SENSORS}

    def bad(self, sensor: str, tick: int, value, clipped: bool = False) -> str | None:
        """Count one rejected (or clipped) reading of ``sensor`` at ``tick``.

        Returns
        -------
        str or None
            The trip detail if the sensor has now failed (too many bad
            readings in the window), else ``None``.
        """
        self.counts[sensor]["clipped" if clipped else "rejected"] += 1
        self.last_bad[sensor] = value
        recent = self._recent[sensor]
        if not recent or recent[-1] != tick:  # one tick counts once (force has two fields)
            recent.append(tick)
        while recent and recent[0] <= tick - WINDOW:
            recent.popleft()
        if len(recent) > self._limit:
            what = "clipped or rejected" if self.counts[sensor]["clipped"] else "rejected"
            return (f"{sensor} failed: readings {what} on {len(recent)} of the last {WINDOW} ticks "
                    f"(last value {value!r}; {self.valid_range(sensor)})")
        return None

    def valid_range(self, sensor: str) -> str:
        """The plausible range of a sensor, for messages."""
        lim = self.limits
        if sensor == "encoder":
            return (f"valid {lim.encoder_lo} … {lim.encoder_hi} counts, at most "
                    f"{self.encoder_step} counts per tick")
        if sensor == "accelerometer":
            return f"full scale ±{lim.accel_clip} LSB"
        if sensor == "force":
            return f"valid ±{lim.force_max_mn} mN"
        return "within the beam length of the base"

    def summary(self) -> dict:
        """Per-sensor ``{"rejected": n, "clipped": n}`` for the run summary."""
        return {name: dict(counts) for name, counts in self.counts.items()}
