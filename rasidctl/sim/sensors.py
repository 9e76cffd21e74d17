"""Simulated sensors for level 3 (the truth side; the filter has its own belief).

* encoder: ``x1`` rounded to the resolution (1 µm) [m];
* accelerometer: the true tip acceleration ``ẍ2 = A[3] X + e F`` of the
  *true* plant, plus Gaussian noise, clipped to ±range [m/s²];
* camera: at every tick where ``floor(k f_c / f) > floor((k − 1) f_c / f)``
  (the drive's rule, 30 Hz → ticks 0, 34, 67, 100, …) the true ``x2`` plus
  Gaussian noise, delivered ``delay`` ticks later;
* transport delay of encoder/accelerometer samples: ``sensor_delay`` ticks.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from rasidctl.config import PlantParams, SensorParams
from rasidctl.method.model import coefficients, pendulum_state_space


class SensorModel:
    """Produces what the host receives each tick from the true state."""

    def __init__(self, params: SensorParams, true_plant: PlantParams, rate_hz: float) -> None:
        self.params = params
        self.rate_hz = float(rate_hz)
        ss = pendulum_state_space(true_plant)
        self._h = tuple(float(v) for v in ss.A[3])
        self._e = coefficients(true_plant).e
        self.camera_delay = int(round(params.camera_delay * rate_hz))
        self.sensor_delay = int(round(params.sensor_delay * rate_hz))
        self.reset()

    def reset(self) -> None:
        self.rng = np.random.default_rng(self.params.seed)
        self._camera: deque = deque()
        self._samples: deque = deque()

    def is_capture(self, tick: int) -> bool:
        f = self.params.camera_hz / self.rate_hz
        return math.floor(tick * f) > math.floor((tick - 1) * f)

    def observe(self, tick: int, state, force: float, force_mean: float | None = None):
        """Record tick ``tick``; return what arrives now.

        Returns
        -------
        sample : tuple or None
            ``(sample_tick, encoder [m], accel [m/s²], force [N], mean
            force [N])`` of the sample that arrives at ``tick``
            (``sensor_delay`` ticks old).
        frames : list of (capture_tick, tip [m])
            Camera frames arriving at ``tick``.
        """
        p = self.params
        res = p.encoder_resolution
        encoder = round(state[0] / res) * res
        h = self._h
        accel = h[0] * state[0] + h[1] * state[1] + h[2] * state[2] + h[3] * state[3] + self._e * force
        accel += p.accel_noise * self.rng.standard_normal()
        accel = min(max(accel, -p.accel_range), p.accel_range)
        self._samples.append((tick, encoder, accel, force, force_mean))
        if self.is_capture(tick):
            tip = state[1] + p.camera_noise * self.rng.standard_normal()
            self._camera.append((tick + self.camera_delay, tick, tip))
        sample = None
        if self._samples and self._samples[0][0] <= tick - self.sensor_delay:
            sample = self._samples.popleft()
        frames = []
        while self._camera and self._camera[0][0] <= tick:
            _, capture, tip = self._camera.popleft()
            frames.append((capture, tip))
        return sample, frames
