"""Sensor errors of the non-ideal profiles: accelerometer bias, camera delay jitter.

(The accelerometer's low-pass is part of the plant's linear system,
:mod:`sim_device.flexplant`, so that it sees the true continuous tip
acceleration; the sensor reads its output.)

* :class:`BiasedAccelerometer` -- ``a + bias + noise``, then the range and the
  ADC of :class:`sim_device.sensors.Accelerometer`.
* :class:`JitterCamera` -- each frame leaves ``delay + j`` ticks after its
  capture, ``j`` uniform in the integers ``[-J, J]`` (its own random stream),
  never before a frame captured earlier (a camera's results come out in order).
"""

from __future__ import annotations

import random

from .sensors import Accelerometer, Camera

__all__ = ["BiasedAccelerometer", "JitterCamera"]


class BiasedAccelerometer(Accelerometer):
    """:class:`~sim_device.sensors.Accelerometer` with a constant bias.

    Parameters
    ----------
    bias : float
        Added to the true acceleration before noise and range [m/s^2].
    *args
        As :class:`~sim_device.sensors.Accelerometer`.
    """

    __slots__ = ("bias",)

    def __init__(self, noise_std: float, range_g: float, bits: int, rng: random.Random,
                 bias: float) -> None:
        super().__init__(noise_std, range_g, bits, rng)
        self.bias = bias

    def sample(self, accel: float) -> int:
        """ADC counts for a true acceleration [m/s^2], biased."""
        return super().sample(accel + self.bias)


class JitterCamera(Camera):
    """:class:`~sim_device.sensors.Camera` whose delay varies frame to frame.

    Parameters
    ----------
    jitter_ticks : int
        Half-width ``J`` of the uniform delay jitter [ticks], ``J <= delay_ticks``.
    jitter_rng : random.Random
        Its own stream (the measurement noise keeps the camera's stream).
    *args
        As :class:`~sim_device.sensors.Camera`.

    Attributes
    ----------
    delays : list of int
        Capture-to-emission delay of every frame so far [ticks] (at most the
        last 4096; tests and the exit report).
    """

    __slots__ = ("jitter", "jitter_randint", "last_emit", "delays")

    def __init__(self, rate_hz: float, tick_rate_hz: int, delay_ticks: int, noise_std: float,
                 rng: random.Random, jitter_ticks: int, jitter_rng: random.Random) -> None:
        super().__init__(rate_hz, tick_rate_hz, delay_ticks, noise_std, rng)
        self.jitter = int(jitter_ticks)
        self.jitter_randint = jitter_rng.randint
        self.last_emit = -1
        self.delays: list[int] = []

    def emission_tick(self, n: int) -> int:
        """``n + delay + j``, ``j`` uniform in ``[-J, J]`` (drawn after the frame's
        noise), never before the previous frame's: frames leave in capture order."""
        j = self.jitter
        emit = n + self.delay_ticks + (self.jitter_randint(-j, j) if j else 0)
        if emit < self.last_emit:
            emit = self.last_emit
        self.last_emit = emit
        if len(self.delays) >= 4096:
            del self.delays[:2048]
        self.delays.append(emit - n)
        return emit
