"""Jerk-limited reference trajectories for the tip (the paper's Figure 3).

A rest-to-rest move of distance ``D`` under limits ``vmax``, ``amax``,
``jmax`` is the time-optimal symmetric 7-segment S-curve: jerk ``+j``,
constant acceleration, jerk ``−j``, cruise, then the mirror image.  With
``Tj`` the jerk-phase duration, ``Ta`` the whole acceleration phase and
``vp`` the peak velocity:

* acceleration phase for a peak velocity ``v``:
  ``Ta(v) = v / amax + amax / jmax`` if ``v ≥ amax² / jmax`` (``amax`` is
  reached, ``Tj = amax / jmax``), else ``Ta(v) = 2 √(v / jmax)``
  (``Tj = √(v / jmax)``, peak acceleration ``√(v jmax)``);
* the two ramps cover ``vp Ta(vp)``; if that is ≤ ``D`` then ``vp = vmax``
  and the cruise lasts ``Tv = D / vmax − Ta``;
* otherwise ``vmax`` is never reached and ``vp`` solves ``vp Ta(vp) = D``:
  ``vp = (amax/2)(√((amax/jmax)² + 4 D / amax) − amax/jmax)`` when that is
  ≥ ``amax² / jmax``, else ``vp = (D² jmax / 4)^{1/3}``;
* duration ``T = 2 Ta + Tv = Ta + D / vp``.

Positions are the exact cubic polynomials of each constant-jerk segment, so
velocity is the derivative of position, acceleration of velocity.  SI units.
"""

from __future__ import annotations

import csv
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rasidctl.config import Config
from rasidctl.errors import InputError


class TrajectoryError(InputError):
    """Invalid trajectory limits, an unknown preset or a malformed CSV file."""


def _check_limit(name: str, value: float, allow_zero: bool = False) -> float:
    value = float(value)
    if not math.isfinite(value) or value < 0.0 or (value == 0.0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise TrajectoryError(f"{name} must be a finite number {bound}, got {value!r}")
    return value


@dataclass(frozen=True)
class Segments:
    """Piecewise-constant-jerk description: segment start times and states.

    ``t0[i]`` is the start of segment ``i``; ``p0, v0, a0`` the state there and
    ``jerk[i]`` its constant jerk.  The last entry of ``t0`` is the end time.
    """

    t0: np.ndarray
    p0: np.ndarray
    v0: np.ndarray
    a0: np.ndarray
    jerk: np.ndarray

    @property
    def duration(self) -> float:
        return float(self.t0[-1])


def _segments_from_phases(durations, jerks, start: float = 0.0) -> Segments:
    t0, p0, v0, a0 = [0.0], [start], [0.0], [0.0]
    for dt, j in zip(durations, jerks):
        p, v, a = p0[-1], v0[-1], a0[-1]
        p0.append(p + v * dt + a * dt**2 / 2 + j * dt**3 / 6)
        v0.append(v + a * dt + j * dt**2 / 2)
        a0.append(a + j * dt)
        t0.append(t0[-1] + dt)
    return Segments(
        t0=np.array(t0), p0=np.array(p0), v0=np.array(v0), a0=np.array(a0),
        jerk=np.append(np.array(jerks, dtype=float), 0.0),
    )


def accel_phase_duration(v: float, amax: float, jmax: float) -> float:
    """``Ta(v)``: duration of a jerk-limited ramp from rest to velocity ``v`` [s]."""
    if v >= amax**2 / jmax:
        return v / amax + amax / jmax
    return 2.0 * math.sqrt(v / jmax)


def peak_velocity(distance: float, vmax: float, amax: float, jmax: float) -> float:
    """The peak velocity ``vp`` of the time-optimal symmetric S-curve [m/s]."""
    if vmax * accel_phase_duration(vmax, amax, jmax) <= distance:
        return vmax
    tj = amax / jmax
    vp = 0.5 * amax * (math.sqrt(tj**2 + 4.0 * distance / amax) - tj)
    if vp >= amax**2 / jmax:
        return vp
    return (distance**2 * jmax / 4.0) ** (1.0 / 3.0)


@dataclass(frozen=True)
class SCurve:
    """A rest-to-rest 7-segment S-curve from ``start`` by ``distance`` (signed)."""

    start: float
    distance: float
    vmax: float
    amax: float
    jmax: float

    def __post_init__(self) -> None:
        if not math.isfinite(self.start) or not math.isfinite(self.distance):
            raise TrajectoryError("start and distance must be finite numbers")
        _check_limit("vmax", self.vmax)
        _check_limit("amax", self.amax)
        _check_limit("jmax", self.jmax)

    def phases(self) -> tuple[list[float], list[float]]:
        """Durations [s] and jerks [m/s³] of the 7 segments (zero-length ones kept)."""
        d = abs(self.distance)
        if d == 0.0:
            return [0.0] * 7, [0.0] * 7
        vp = peak_velocity(d, self.vmax, self.amax, self.jmax)
        tj = min(self.amax / self.jmax, math.sqrt(vp / self.jmax))
        ta = accel_phase_duration(vp, self.amax, self.jmax)
        t_const = max(ta - 2.0 * tj, 0.0)
        t_cruise = max(d / vp - ta, 0.0)
        j = math.copysign(self.jmax, self.distance)
        durations = [tj, t_const, tj, t_cruise, tj, t_const, tj]
        jerks = [j, 0.0, -j, 0.0, -j, 0.0, j]
        return durations, jerks

    @property
    def duration(self) -> float:
        """Total move time ``T = Ta + D / vp`` [s]."""
        return float(sum(self.phases()[0]))

    def segments(self) -> Segments:
        durations, jerks = self.phases()
        seg = _segments_from_phases(durations, jerks, self.start)
        # Remove the round-off of the cubic chain so the end is exact.
        p0 = seg.p0.copy()
        p0[-1] = self.start + self.distance
        return Segments(seg.t0, p0, np.where(np.abs(seg.v0) < 1e-15, 0.0, seg.v0), seg.a0, seg.jerk)


@dataclass(frozen=True)
class Trajectory:
    """A sampled-anywhere reference: position, velocity, acceleration, jerk.

    Built from piecewise-constant-jerk segments; ``sample(t)`` evaluates the
    exact polynomials.  Before ``t = 0`` and after the end the reference rests.
    """

    segments: Segments
    name: str = ""

    @property
    def duration(self) -> float:
        return self.segments.duration

    def sample(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Evaluate at times ``t`` [s]: ``(x_d [m], v_d [m/s], a_d [m/s²], j_d [m/s³])``."""
        seg = self.segments
        t = np.clip(np.asarray(t, dtype=float), 0.0, seg.t0[-1])
        index = np.clip(np.searchsorted(seg.t0, t, side="right") - 1, 0, len(seg.t0) - 1)
        tau = t - seg.t0[index]
        j = seg.jerk[index]
        a = seg.a0[index] + j * tau
        v = seg.v0[index] + seg.a0[index] * tau + j * tau**2 / 2
        p = seg.p0[index] + seg.v0[index] * tau + seg.a0[index] * tau**2 / 2 + j * tau**3 / 6
        return p, v, a, j

    def sampled(self, rate_hz: float, extra_time: float = 0.0):
        """Sample from 0 to the end (plus ``extra_time``) at ``rate_hz``.

        Returns
        -------
        t, x_d, v_d, a_d : ndarray
        """
        count = int(math.floor((self.duration + extra_time) * rate_hz + 1e-9)) + 1
        t = np.arange(count) / rate_hz
        p, v, a, _ = self.sample(t)
        return t, p, v, a


def _concatenate(parts: list[tuple[Segments, float]]) -> Segments:
    """Join segment lists, each shifted to start at the given time."""
    t0, p0, v0, a0, jerk = [], [], [], [], []
    end = None
    for seg, offset in parts:
        n = len(seg.t0) - 1
        t0.extend(seg.t0[:n] + offset)
        p0.extend(seg.p0[:n])
        v0.extend(seg.v0[:n])
        a0.extend(seg.a0[:n])
        jerk.extend(seg.jerk[:n])
        end = (seg.t0[n] + offset, seg.p0[n], seg.v0[n], seg.a0[n])
    assert end is not None
    t0.append(end[0])
    p0.append(end[1])
    v0.append(end[2])
    a0.append(end[3])
    jerk.append(0.0)
    return Segments(np.array(t0), np.array(p0), np.array(v0), np.array(a0), np.array(jerk))


def _rest(position: float, duration: float) -> Segments:
    return Segments(
        t0=np.array([0.0, duration]), p0=np.array([position, position]),
        v0=np.zeros(2), a0=np.zeros(2), jerk=np.zeros(2),
    )


def repetitive(
    distance: float, vmax: float, amax: float, jmax: float, dwell: float, cycles: int, name: str = ""
) -> Trajectory:
    """``cycles`` × (0 → D, dwell, D → 0, dwell), after an initial dwell.

    Total duration ``dwell + cycles (2 T + 2 dwell)`` with ``T`` one move.
    """
    _check_limit("distance", abs(distance))
    dwell = _check_limit("dwell", dwell, allow_zero=True)
    if not isinstance(cycles, (int, np.integer)) or isinstance(cycles, bool) or cycles < 1:
        raise TrajectoryError(f"cycles must be a whole number >= 1, got {cycles!r}")
    up = SCurve(0.0, distance, vmax, amax, jmax).segments()
    down = SCurve(distance, -distance, vmax, amax, jmax).segments()
    parts, now = [], 0.0
    for seg in [_rest(0.0, dwell)] + [s for _ in range(cycles) for s in (up, _rest(distance, dwell), down, _rest(0.0, dwell))]:
        if seg.duration > 0.0:
            parts.append((seg, now))
            now += seg.duration
    return Trajectory(_concatenate(parts), name=name)


def from_csv(path: str | Path) -> Trajectory:
    """A reference from a CSV file with columns ``t, x_d, v_d, a_d`` (SI units).

    The header row is required; times must start at 0 and increase strictly.
    Between rows the acceleration is interpolated linearly (constant jerk);
    position and velocity are taken from the file at each row.
    """
    path = Path(path)
    try:
        with path.open(newline="", encoding="utf-8") as handle:
            rows = list(csv.reader(handle))
    except OSError as exc:
        raise TrajectoryError(f"{path}: cannot read trajectory file: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise TrajectoryError(f"{path}: not UTF-8 text") from None
    if not rows or [c.strip() for c in rows[0]] != ["t", "x_d", "v_d", "a_d"]:
        raise TrajectoryError(f"{path}: expected the header row 't,x_d,v_d,a_d'")
    data = []
    for number, row in enumerate(rows[1:], start=2):
        if not row:
            continue
        try:
            values = [float(c) for c in row]
        except ValueError:
            raise TrajectoryError(f"{path}: line {number}: expected 4 numbers, got {row!r}") from None
        if len(values) != 4 or not all(math.isfinite(v) for v in values):
            raise TrajectoryError(f"{path}: line {number}: expected 4 finite numbers, got {row!r}")
        data.append(values)
    if len(data) < 2:
        raise TrajectoryError(f"{path}: need at least 2 data rows")
    table = np.array(data)
    t = table[:, 0]
    if t[0] != 0.0 or np.any(np.diff(t) <= 0):
        raise TrajectoryError(f"{path}: times must start at 0 and increase strictly")
    dt = np.diff(t)
    jerk = np.append(np.diff(table[:, 3]) / dt, 0.0)
    seg = Segments(t0=t, p0=table[:, 1], v0=table[:, 2], a0=table[:, 3], jerk=jerk)
    return Trajectory(seg, name=path.name)


_DISTANCE_NAME = re.compile(r"^(\d+(?:\.\d+)?)mm$")


def resolve(spec: str, config: Config, cycles: int | None = None) -> Trajectory:
    """Turn a ``--trajectory`` value into a trajectory.

    ``spec`` is a preset name from the configuration (``55mm``), a distance
    ``<N>mm`` using the default limits, or the path of a CSV file.
    """
    traj = config.trajectory
    preset = traj.presets.get(spec)
    if preset is not None:
        distance = preset.distance
        vmax = preset.vmax if preset.vmax is not None else traj.vmax
        amax = preset.amax if preset.amax is not None else traj.amax
        jmax = preset.jmax if preset.jmax is not None else traj.jmax
        dwell = preset.dwell if preset.dwell is not None else traj.dwell
        n = preset.cycles if preset.cycles is not None else traj.cycles
    else:
        match = _DISTANCE_NAME.match(spec)
        if match is None:
            if spec.lower().endswith(".csv") or Path(spec).is_file():
                return from_csv(spec)
            known = ", ".join(sorted(traj.presets))
            raise TrajectoryError(
                f"unknown trajectory {spec!r}: expected a preset ({known}), '<N>mm' or a CSV file"
            )
        distance = float(match.group(1)) / 1000.0
        if distance <= 0.0:
            raise TrajectoryError(f"trajectory distance must be > 0 mm, got {spec!r}")
        vmax, amax, jmax, dwell, n = traj.vmax, traj.amax, traj.jmax, traj.dwell, traj.cycles
    if cycles is not None:
        n = cycles
    return repetitive(distance, vmax, amax, jmax, dwell, n, name=spec)
