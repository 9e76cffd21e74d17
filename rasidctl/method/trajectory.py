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

Bounds (:mod:`rasidctl.config`): a move covers at most
``MAX_MOVE_DISTANCE`` (1 m); a whole trajectory lasts at most
``MAX_TRAJECTORY_DURATION`` (600 s) and, sampled at ``rates.control_hz``, at
most ``MAX_TRAJECTORY_TICKS`` (600 000) ticks; at most ``MAX_CYCLES``
(10 000) cycles.  The duration of a repetitive move is computed from the
S-curve phases, ``dwell + cycles (2 T + 2 dwell)``, *before* any segment is
built or sample allocated; a CSV reference is read only if it is a regular
file of at most ``MAX_CSV_BYTES`` (64 MiB) and ``MAX_CSV_ROWS`` rows.  Each
refusal is a :class:`TrajectoryError` naming the bound (exit code 2).
"""

from __future__ import annotations

import csv
import math
import re
from array import array
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rasidctl.config import (
    MAX_CYCLES,
    MAX_MOVE_DISTANCE,
    MAX_TRAJECTORY_DURATION,
    MAX_TRAJECTORY_TICKS,
    Config,
)
from yamlconf import brief, lines, shorten

from rasidctl.errors import FileRefused
from rasidctl.files.reading import read_text
from rasidctl.errors import InputError

#: Largest CSV reference file read [bytes] and most data rows in it.
MAX_CSV_BYTES = 64 * 1024 * 1024
MAX_CSV_ROWS = MAX_TRAJECTORY_TICKS + 1
#: Smallest time step between CSV rows [s] (a finite jerk between them).
MIN_CSV_STEP = 1e-6
#: Largest |v_d| [m/s] and |a_d| [m/s²] in a CSV reference (the bounds of
#: ``trajectory.vmax`` and ``trajectory.amax``).
MAX_CSV_SPEED = 10.0
MAX_CSV_ACCELERATION = 1e3
#: Longest ``--trajectory`` value [characters] (a path is at most 4095 bytes).
MAX_SPEC_CHARS = 4096


class TrajectoryError(InputError):
    """Invalid trajectory limits, an unknown preset or a malformed CSV file."""


def check_duration(duration: float, name: str, rate_hz: float | None = None) -> float:
    """Refuse a trajectory beyond the bounds, before anything is sampled.

    Parameters
    ----------
    duration : float
        Its length [s].
    name : str
        What it is, for the message (a preset, ``<N>mm``, a file name).
    rate_hz : float, optional
        The control rate [Hz]: also refuse more than ``MAX_TRAJECTORY_TICKS``
        ticks, ``duration * rate_hz``.

    Raises
    ------
    TrajectoryError
        Naming the bound that is exceeded.
    """
    if not math.isfinite(duration) or duration > MAX_TRAJECTORY_DURATION:
        raise TrajectoryError(
            f"trajectory {shorten(name, 80)} would last {duration:.4g} s; at most "
            f"{MAX_TRAJECTORY_DURATION:g} s are allowed"
        )
    if rate_hz is not None and duration * rate_hz > MAX_TRAJECTORY_TICKS:
        raise TrajectoryError(
            f"trajectory {shorten(name, 80)} would last {duration * rate_hz:.0f} ticks at {rate_hz:g} Hz; "
            f"at most {MAX_TRAJECTORY_TICKS} ticks are allowed"
        )
    return duration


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
        """Durations [s] and jerks [m/s³] of the 7 segments (zero-length ones kept).

        Raises
        ------
        TrajectoryError
            If the limits are so far apart that a phase overflows (is not a
            finite number of seconds).
        """
        d = abs(self.distance)
        if d == 0.0:
            return [0.0] * 7, [0.0] * 7
        try:
            vp = peak_velocity(d, self.vmax, self.amax, self.jmax)
            tj = min(self.amax / self.jmax, math.sqrt(vp / self.jmax))
            ta = accel_phase_duration(vp, self.amax, self.jmax)
            t_const = max(ta - 2.0 * tj, 0.0)
            t_cruise = max(d / vp - ta, 0.0)
        except ArithmeticError:  # OverflowError of amax**2, a zero vp
            tj = t_const = t_cruise = math.inf
        durations = [tj, t_const, tj, t_cruise, tj, t_const, tj]
        if not all(math.isfinite(x) for x in durations):
            raise TrajectoryError(
                f"a move of {d:g} m with vmax {self.vmax:g}, amax {self.amax:g}, jmax {self.jmax:g} "
                "does not have a finite duration"
            )
        j = math.copysign(self.jmax, self.distance)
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
    ``cycle_starts`` [s]: where each cycle of a repeated move begins (the first
    at 0, with the initial dwell; one cycle for any other trajectory), which
    the run's per-cycle scores split by.
    """

    segments: Segments
    name: str = ""
    cycle_starts: tuple = (0.0,)

    @property
    def duration(self) -> float:
        return self.segments.duration

    def cycle_ticks(self, rate_hz: float) -> list:
        """Each cycle's first tick at ``rate_hz`` (:attr:`cycle_starts` sampled; the first 0)."""
        return [round(t * rate_hz) for t in self.cycle_starts]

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
    distance: float, vmax: float, amax: float, jmax: float, dwell: float, cycles: int, name: str = "",
    rate_hz: float | None = None,
) -> Trajectory:
    """``cycles`` × (0 → D, dwell, D → 0, dwell), after an initial dwell.

    Total duration ``dwell + cycles (2 T + 2 dwell)`` with ``T`` one move;
    it is computed from the phases and checked against the bounds (at most
    ``MAX_MOVE_DISTANCE``, ``MAX_CYCLES``, ``MAX_TRAJECTORY_DURATION``)
    before any segment is built.
    """
    _check_limit("distance", abs(distance))
    if abs(distance) > MAX_MOVE_DISTANCE:
        raise TrajectoryError(f"distance must be at most {MAX_MOVE_DISTANCE:g} m, got {distance:.4g} m")
    dwell = _check_limit("dwell", dwell, allow_zero=True)
    if not isinstance(cycles, (int, np.integer)) or isinstance(cycles, bool) or cycles < 1:
        raise TrajectoryError(f"cycles must be a whole number >= 1, got {brief(cycles)}")
    if cycles > MAX_CYCLES:
        raise TrajectoryError(f"cycles must be at most {MAX_CYCLES}, got {brief(cycles)}")
    move = SCurve(0.0, distance, vmax, amax, jmax)
    check_duration(dwell + int(cycles) * (2.0 * move.duration + 2.0 * dwell), name or "repetitive move", rate_hz)
    up = move.segments()
    down = SCurve(distance, -distance, vmax, amax, jmax).segments()
    parts, now = [], 0.0
    for seg in [_rest(0.0, dwell)] + [s for _ in range(cycles) for s in (up, _rest(distance, dwell), down, _rest(0.0, dwell))]:
        if seg.duration > 0.0:
            parts.append((seg, now))
            now += seg.duration
    period = 2.0 * move.duration + 2.0 * dwell
    return Trajectory(_concatenate(parts), name=name,
                      cycle_starts=(0.0, *(dwell + c * period for c in range(1, int(cycles)))))


def from_csv(path: str | Path, rate_hz: float | None = None) -> Trajectory:
    """A reference from a CSV file with columns ``t, x_d, v_d, a_d`` (SI units).

    The header row is required; times must start at 0 and increase strictly
    (by at least ``MIN_CSV_STEP``).  Between rows the acceleration is
    interpolated linearly (constant jerk); position and velocity are taken
    from the file at each row.

    Bounds: a regular file of at most ``MAX_CSV_BYTES`` and ``MAX_CSV_ROWS``
    data rows; ``|x_d| <= MAX_MOVE_DISTANCE``, ``|v_d| <= MAX_CSV_SPEED``,
    ``|a_d| <= MAX_CSV_ACCELERATION``; the last time at most
    ``MAX_TRAJECTORY_DURATION`` (and, given ``rate_hz``, at most
    ``MAX_TRAJECTORY_TICKS`` ticks).  Each is checked row by row, so a bad
    file is refused at its first bad line, naming it.
    """
    name = shorten(str(path))
    try:
        text = read_text(path, MAX_CSV_BYTES, "a CSV file")
    except FileRefused as exc:
        raise TrajectoryError(f"trajectory file {exc}") from None
    reader = csv.reader(lines(text))
    data = array("d")
    rows = 0
    previous = -math.inf
    try:
        header = next(reader, None)
        if header is None or [c.strip() for c in header] != ["t", "x_d", "v_d", "a_d"]:
            raise TrajectoryError(f"{name}: expected the header row 't,x_d,v_d,a_d'")
        for row in reader:
            if not row:
                continue
            line = reader.line_num
            rows += 1
            if rows > MAX_CSV_ROWS:
                raise TrajectoryError(f"{name}: more than {MAX_CSV_ROWS} data rows")
            try:
                values = [float(c) for c in row]
            except ValueError:
                raise TrajectoryError(f"{name}: line {line}: expected 4 numbers, got {brief(row)}") from None
            if len(values) != 4 or not all(math.isfinite(v) for v in values):
                raise TrajectoryError(f"{name}: line {line}: expected 4 finite numbers, got {brief(row)}")
            t, x, v, a = values
            if (rows == 1 and t != 0.0) or (rows > 1 and not t >= previous + MIN_CSV_STEP):
                raise TrajectoryError(f"{name}: line {line}: times must start at 0 and increase strictly "
                                      f"(by at least {MIN_CSV_STEP:g} s)")
            if t > MAX_TRAJECTORY_DURATION:
                raise TrajectoryError(f"{name}: line {line}: t = {t:.4g} s, beyond the "
                                      f"{MAX_TRAJECTORY_DURATION:g} s a trajectory may last")
            for column, value, bound, unit in (("x_d", x, MAX_MOVE_DISTANCE, "m"), ("v_d", v, MAX_CSV_SPEED, "m/s"),
                                               ("a_d", a, MAX_CSV_ACCELERATION, "m/s^2")):
                if abs(value) > bound:
                    raise TrajectoryError(f"{name}: line {line}: {column} = {value:.4g} {unit}, beyond +-{bound:g}")
            previous = t
            data.extend(values)
    except csv.Error as exc:
        raise TrajectoryError(f"{name}: line {reader.line_num}: {shorten(str(exc), 80)}") from None
    if rows < 2:
        raise TrajectoryError(f"{name}: need at least 2 data rows")
    table = np.array(data, dtype=float).reshape(-1, 4)
    t = table[:, 0]
    check_duration(float(t[-1]), name, rate_hz)
    dt = np.diff(t)
    jerk = np.append(np.diff(table[:, 3]) / dt, 0.0)
    seg = Segments(t0=t, p0=table[:, 1], v0=table[:, 2], a0=table[:, 3], jerk=jerk)
    return Trajectory(seg, name=Path(path).name)


_DISTANCE_NAME = re.compile(r"^(\d+(?:\.\d+)?)mm$")


def resolve(spec: str, config: Config, cycles: int | None = None) -> Trajectory:
    """Turn a ``--trajectory`` value into a trajectory.

    ``spec`` is a preset name from the configuration (``55mm``), a distance
    ``<N>mm`` using the default limits, or the path of a CSV file.  Every
    bound of the module (distance, cycles, duration, ticks at
    ``rates.control_hz``) is checked before anything is sampled.
    """
    if not isinstance(spec, str) or not spec or len(spec) > MAX_SPEC_CHARS or "\0" in spec:
        raise TrajectoryError(f"--trajectory: expected a preset, '<N>mm' or a CSV file of at most "
                              f"{MAX_SPEC_CHARS} characters without NUL, got {brief(spec)}")
    rate = config.rates.control_hz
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
                return from_csv(spec, rate_hz=rate)
            known = shorten(", ".join(sorted(traj.presets)), 120)
            raise TrajectoryError(
                f"unknown trajectory {brief(spec)}: expected a preset ({known}), '<N>mm' or a CSV file"
            )
        distance = float(match.group(1)) / 1000.0
        if distance <= 0.0:
            raise TrajectoryError(f"trajectory distance must be > 0 mm, got {brief(spec)}")
        if not distance <= MAX_MOVE_DISTANCE:
            raise TrajectoryError(f"trajectory distance must be at most {1e3 * MAX_MOVE_DISTANCE:g} mm, "
                                  f"got {brief(spec)}")
        vmax, amax, jmax, dwell, n = traj.vmax, traj.amax, traj.jmax, traj.dwell, traj.cycles
    if cycles is not None:
        n = cycles
    return repetitive(distance, vmax, amax, jmax, dwell, n, name=spec, rate_hz=rate)
