"""Sensor models: encoder quantisation, accelerometer, camera queue.

* **Encoder**: ``count = floor(x1 / resolution + 0.5)`` -- round to the
  nearest count, so ``count * resolution`` is an unbiased reading with a
  uniform +/- 0.5 count error (the servo reads it inline, see
  :mod:`sim_device.pd`).
* **Accelerometer**: the tip's true along-track acceleration at the sample
  instant (equations of motion with the force being applied) + Gaussian
  noise, clipped to the +/- range, converted to ADC counts with the scale
  announced in HELLO_ACK (rounded, clamped to the signed ADC range).
* **Camera**: a frame is captured at every tick ``k`` with
  ``floor(k f / R) > floor((k - 1) f / R)`` (f = camera rate, R = tick
  rate; computed in integers from mHz), measures the true tip position plus
  Gaussian noise, and is emitted ``delay_ticks`` ticks after capture.
"""

from __future__ import annotations

import math
import random
from collections import deque

__all__ = ["G0", "Encoder", "Accelerometer", "Camera", "is_capture_tick"]

G0 = 9.80665
"""Standard gravity [m/s^2], part of the definition of ``accel_ng_per_lsb``."""


class Encoder:
    """Incremental linear encoder (1 um by default).

    Parameters
    ----------
    resolution : float
        Metres per count.
    """

    __slots__ = ("resolution", "nm_per_count")

    def __init__(self, resolution: float) -> None:
        self.resolution = resolution
        self.nm_per_count = int(round(resolution * 1e9))

    def count(self, x1: float) -> int:
        """Count for a true position [m] (round to nearest)."""
        return math.floor(x1 / self.resolution + 0.5)


class Accelerometer:
    """Tip accelerometer: noise, +/- range, ADC quantisation.

    Parameters
    ----------
    noise_std : float
        Gaussian noise standard deviation [m/s^2] (default sqrt(2.41e-3),
        paper Table 2).
    range_g : float
        Full scale +/- [g].
    bits : int
        ADC resolution; the scale is ``range / 2**(bits-1)``.
    rng : random.Random
        Noise source.
    """

    __slots__ = ("noise_std", "range", "ng_per_lsb", "range_mg", "inv_lsb", "max_raw",
                 "gauss")

    def __init__(self, noise_std: float, range_g: float, bits: int,
                 rng: random.Random) -> None:
        self.noise_std = noise_std
        self.range = range_g * G0
        self.ng_per_lsb = int(round(range_g * 1e9 / 2 ** (bits - 1)))
        self.range_mg = int(round(range_g * 1000))
        self.inv_lsb = 1.0 / (self.ng_per_lsb * 1e-9 * G0)
        self.max_raw = 2 ** (bits - 1) - 1
        self.gauss = rng.gauss

    def sample(self, accel: float) -> int:
        """ADC counts for a true acceleration [m/s^2]."""
        a = accel + self.gauss(0.0, self.noise_std) if self.noise_std else accel
        rng_ = self.range
        if a > rng_:
            a = rng_
        elif a < -rng_:
            a = -rng_
        raw = math.floor(a * self.inv_lsb + 0.5)
        mx = self.max_raw
        if raw > mx:
            return mx
        if raw < -mx - 1:
            return -mx - 1
        return raw


def is_capture_tick(k: int, rate_mhz: int, tick_rate_hz: int) -> bool:
    """The camera capture rule (the host predicts capture ticks with it).

    ``floor(k * rate_mhz / (tick_rate_hz * 1000)) >
    floor((k - 1) * rate_mhz / (tick_rate_hz * 1000))`` in integer
    arithmetic, ``k`` the wire tick (for 30 Hz at 1 kHz: 0, 34, 67, 100, 134,
    167, 200, ...).
    """
    den = tick_rate_hz * 1000
    return (k * rate_mhz) // den > ((k - 1) * rate_mhz) // den


class Camera:
    """30 Hz camera with a fixed processing delay.

    Parameters
    ----------
    rate_hz : float
        Frame rate [Hz] (0 disables the camera).
    tick_rate_hz : int
        Device tick rate [Hz].
    delay_ticks : int
        Capture-to-emission delay [ticks].
    noise_std : float
        Gaussian noise of the tip measurement [m] (default 45.06 um =
        sqrt(2.03e-9 m^2), paper Table 2).
    rng : random.Random
    """

    __slots__ = ("rate_mhz", "tick_rate", "den", "delay_ticks", "noise_std", "gauss",
                 "queue", "frames")

    def __init__(self, rate_hz: float, tick_rate_hz: int, delay_ticks: int,
                 noise_std: float, rng: random.Random) -> None:
        self.rate_mhz = int(round(rate_hz * 1000))
        self.tick_rate = tick_rate_hz
        self.den = tick_rate_hz * 1000
        self.delay_ticks = delay_ticks
        self.noise_std = noise_std
        self.gauss = rng.gauss
        self.queue: deque = deque()   # (emit_n, capture_tick, tip_um, frame_index)
        self.frames = 0

    def maybe_capture(self, n: int, k: int, x2: float) -> None:
        """Capture at tick ``k`` (run index ``n``) if the rule says so.

        Parameters
        ----------
        n : int
            Ticks since the emulator started (for the emission schedule).
        k : int
            Wire tick (for the capture rule and the frame).
        x2 : float
            True tip position [m].
        """
        rm = self.rate_mhz
        if not rm:
            return
        den = self.den
        idx = (k * rm) // den
        if idx <= ((k - 1) * rm) // den:
            return
        meas = x2 + self.gauss(0.0, self.noise_std) if self.noise_std else x2
        self.queue.append((self.emission_tick(n), k, math.floor(meas * 1e6 + 0.5), idx & 0xFFFF))
        self.frames += 1

    def emission_tick(self, n: int) -> int:
        """Run index at which the frame captured at run index ``n`` is emitted:
        ``n + delay_ticks`` (:class:`~sim_device.sensor_errors.JitterCamera`
        varies it)."""
        return n + self.delay_ticks

    def due(self, n: int) -> list:
        """Frames to emit at run tick ``n``: list of ``(capture_tick, tip_um, index)``."""
        q = self.queue
        out = []
        while q and q[0][0] <= n:
            _, k, tip, idx = q.popleft()
            out.append((k, tip, idx))
        return out
