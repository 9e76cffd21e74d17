r"""Input shapers (ZV, ZVD, EI, MZV) and the shaped tip trajectory.

An input shaper is a sequence of impulses ``(A_i, t_i)``, ``Σ A_i = 1``,
``0 = t_1 < … < t_n``; convolved with a command it cancels (or bounds) the
residual vibration of a mode of natural frequency ``ω = 2π f`` and damping
ratio ``ζ``. With ``ω_d = ω √(1 − ζ²)``, the damped period
``T_d = 2π / ω_d`` and ``K = exp(−ζ π / √(1 − ζ²))`` (the decay over half a
damped period), the residual vibration after the last impulse, relative to
that of the unshaped command issued at the last impulse, is (Singer &
Seering 1990):

.. math::

    V(ω, ζ) = e^{−ζ ω t_n} \sqrt{C² + S²},\qquad
    C = Σ_i A_i e^{ζ ω t_i} \cos(ω_d t_i),\quad
    S = Σ_i A_i e^{ζ ω t_i} \sin(ω_d t_i).

The shapers (all amplitudes positive, so the shaped command is a convex
combination of time shifts of the original: it never exceeds its positions,
speeds or accelerations):

* **ZV** (zero vibration; Singer & Seering 1990): ``A = [1, K] / (1 + K)``,
  ``t = [0, T_d/2]``: ``V = 0`` at the design frequency;
* **ZVD** (zero vibration and derivative; Singer & Seering 1990):
  ``A = [1, 2K, K²] / (1 + K)²``, ``t = [0, T_d/2, T_d]``: ``V = 0`` and
  ``∂V/∂ω = 0`` there, so it tolerates a frequency error;
* **EI** (extra insensitive; Singhose, Seering & Singer 1997): three
  impulses whose vibration at the design frequency is the tolerance
  ``V_tol`` (5 % by default, as Klipper's ``1 / SHAPER_VIBRATION_REDUCTION``)
  with ``∂|V|/∂ω = 0`` there, and zero at two frequencies either side — a
  hump, wider than ZVD's notch. Undamped it is
  ``A = [(1 + V_tol)/4, (1 − V_tol)/2, (1 + V_tol)/4]``, ``t = [0, T/2, T]``;
  with damping the published shaper is a curve fit (the one Klipper's
  ``get_ei_shaper`` uses); here the same six conditions are solved exactly
  (:func:`ei`), which agrees with the fit to a few 10⁻³;
* **MZV** (as Klipper defines it, ``klippy/extras/shaper_defs.py``): three
  impulses three eighths of a damped period apart, ``t = [0, 3/8, 3/4] T_d``,
  ``A ∝ [1 − 1/√2, (√2 − 1) K', (1 − 1/√2) K'²]`` with
  ``K' = exp(−0.75 ζ π / √(1 − ζ²))``: the impulse vectors at
  ``0, 3π/4, 3π/2`` of phase cancel, so ``V = 0`` at the design frequency
  with a shorter duration (0.75 T_d) than ZVD and a wider notch than ZV.

The shaped tip trajectory (:func:`shape_trajectory`) is
``x_s(t) = Σ A_i x_d(t − t_i + τ)``, advanced by the amplitude-weighted
centroid of the impulse times ``τ = Σ A_i t_i`` (:attr:`Shaper.delay`):
the move is known in advance, so the shaper's delay need not be suffered.
The centroid, not the last impulse time, because for any part of ``x_d``
that is linear in time (the cruise) ``Σ A_i (x + v (τ − t_i)) = x`` — the
shaped command is then exactly on ``x_d``, and elsewhere its error is the
second moment ``ẍ_d Σ A_i (t_i − τ)² / 2``; advanced by the last impulse
time it would finish on time but lead ``x_d`` by ``v (t_n − τ)`` throughout
the cruise (3 mm for ZV at 33.7 Hz and 0.41 m/s). Each piece of ``x_d``
is a cubic, so ``x_s`` is again piecewise constant-jerk and is built
exactly as :class:`rasidctl.method.trajectory.Trajectory` segments: velocity and
acceleration are those of the position, at every tick.

References: N. C. Singer, W. P. Seering, "Preshaping command inputs to
reduce system vibration", J. Dyn. Sys. Meas. Control 112 (1990) 76–82;
W. Singhose, W. Seering, N. Singer, "Input shaping for vibration reduction
with specified insensitivity to modeling errors", Japan-USA Symp. on
Flexible Automation (1996) / "Residual vibration reduction using vector
diagrams to generate shaping inputs", J. Mech. Design 116 (1994) 654–659;
Klipper's ``shaper_defs.py`` (read as a reference for MZV and for the EI
fit; no code taken).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rasidctl.errors import DesignError
from rasidctl.method.trajectory import Segments, Trajectory, check_duration

#: The shapers by name (``--controller shaper-NAME``).
SHAPERS = ("zv", "zvd", "ei", "mzv")
#: EI's default vibration tolerance (5 %, Klipper's 1 / SHAPER_VIBRATION_REDUCTION).
EI_TOLERANCE = 0.05
#: Largest damping ratio a shaper is designed for (EI's exact solution is checked up to it).
MAX_DAMPING = 0.4


@dataclass(frozen=True)
class Shaper:
    """An impulse sequence: amplitudes (sum 1) and times [s] from the first impulse.

    Attributes
    ----------
    name : str
    amplitudes : tuple of float
    times : tuple of float
        ``t_1 = 0 < … < t_n`` [s].
    frequency, damping : float
        The mode it was designed for: natural frequency [Hz] and damping ratio.
    """

    name: str
    amplitudes: tuple
    times: tuple
    frequency: float
    damping: float

    @property
    def delay(self) -> float:
        """The amplitude-weighted centroid ``τ = Σ A_i t_i`` [s]: how far the shaped command is advanced."""
        return float(sum(a * t for a, t in zip(self.amplitudes, self.times)))

    @property
    def duration(self) -> float:
        """The last impulse time ``t_n`` [s]."""
        return float(self.times[-1])


def _check(frequency: float, damping: float) -> tuple[float, float]:
    if not (math.isfinite(frequency) and frequency > 0.0):
        raise DesignError(f"a shaper needs a frequency > 0 Hz, got {frequency!r}")
    if not (math.isfinite(damping) and 0.0 <= damping <= MAX_DAMPING):
        raise DesignError(f"a shaper needs a damping ratio from 0 to {MAX_DAMPING:g}, got {damping!r}")
    return float(frequency), float(damping)


def _damped(frequency: float, damping: float) -> tuple[float, float]:
    """``(T_d [s], K)``: the damped period and the decay over half of it."""
    root = math.sqrt(1.0 - damping * damping)
    return 1.0 / (frequency * root), math.exp(-damping * math.pi / root)


def _normalised(name: str, amplitudes, times, frequency: float, damping: float) -> Shaper:
    total = float(sum(amplitudes))
    return Shaper(name, tuple(float(a) / total for a in amplitudes), tuple(float(t) for t in times),
                  frequency, damping)


def zv(frequency: float, damping: float = 0.0) -> Shaper:
    """Zero vibration: ``A = [1, K]/(1 + K)``, ``t = [0, T_d/2]`` (Singer & Seering 1990)."""
    frequency, damping = _check(frequency, damping)
    period, K = _damped(frequency, damping)
    return _normalised("zv", (1.0, K), (0.0, period / 2.0), frequency, damping)


def zvd(frequency: float, damping: float = 0.0) -> Shaper:
    """Zero vibration and derivative: ``A = [1, 2K, K²]/(1 + K)²``, ``t = [0, T_d/2, T_d]``."""
    frequency, damping = _check(frequency, damping)
    period, K = _damped(frequency, damping)
    return _normalised("zvd", (1.0, 2.0 * K, K * K), (0.0, period / 2.0, period), frequency, damping)


def mzv(frequency: float, damping: float = 0.0) -> Shaper:
    """Klipper's MZV: ``t = [0, 3/8, 3/4] T_d``, ``A ∝ [1 − 1/√2, (√2 − 1) K', (1 − 1/√2) K'²]``,
    ``K' = exp(−0.75 ζ π / √(1 − ζ²))``."""
    frequency, damping = _check(frequency, damping)
    period, _ = _damped(frequency, damping)
    k = math.exp(-0.75 * damping * math.pi / math.sqrt(1.0 - damping * damping))
    a1 = 1.0 - 1.0 / math.sqrt(2.0)
    return _normalised("mzv", (a1, (math.sqrt(2.0) - 1.0) * k, a1 * k * k),
                       (0.0, 0.375 * period, 0.75 * period), frequency, damping)


def _vector(amplitudes, times, omega: float, damping: float) -> tuple[float, float]:
    """``(C, S) e^{−ζ ω t_n}``: the residual vibration vector (Singer & Seering Eq. 4)."""
    a = np.asarray(amplitudes, dtype=float)
    t = np.asarray(times, dtype=float)
    wd = omega * math.sqrt(1.0 - damping * damping)
    weight = a * np.exp(damping * omega * (t - t[-1]))
    return float(np.sum(weight * np.cos(wd * t))), float(np.sum(weight * np.sin(wd * t)))


def ei(frequency: float, damping: float = 0.0, tolerance: float = EI_TOLERANCE) -> Shaper:
    r"""Extra insensitive (Singhose): three impulses with vibration ``V_tol`` at the design
    frequency ``ω``, ``∂|V|/∂ω = 0`` there, and ``V = 0`` at ``ω_lo < ω < ω_hi``.

    Unknowns ``A_1, A_2`` (``A_3 = 1 − A_1 − A_2``), ``t_2, t_3``, ``ω_lo, ω_hi``;
    equations ``C(ω_lo) = S(ω_lo) = C(ω_hi) = S(ω_hi) = 0``, ``V(ω) = V_tol``,
    ``∂V/∂ω (ω) = 0`` (central difference, relative step 1e-6), solved by
    ``scipy.optimize.fsolve`` from the undamped closed form
    ``[(1 + V)/4, (1 − V)/2, (1 + V)/4]`` at ``[0, T_d/2, T_d]`` (which it is exactly
    at ``ζ = 0``), continued in steps of ζ of at most 0.05 (a start far from
    the solution can end on a degenerate root with ``ω_lo = ω_hi``).

    Raises
    ------
    DesignError
        If the conditions cannot be met (no solution with positive amplitudes
        and increasing times), or ``tolerance`` is outside (0, 0.2].
    """
    frequency, damping = _check(frequency, damping)
    if not (math.isfinite(tolerance) and 0.0 < tolerance <= 0.2):
        raise DesignError(f"the EI tolerance must be in (0, 0.2], got {tolerance!r}")
    omega = 2.0 * math.pi * frequency
    period, _ = _damped(frequency, damping)

    def shaper_of(p, period=period):
        a1, a2, t2, t3 = p[:4]
        return (a1, a2, 1.0 - a1 - a2), (0.0, t2 * period, t3 * period)

    def magnitude(amplitudes, times, w, zeta):
        return math.hypot(*_vector(amplitudes, times, w, zeta))

    def equations(p, zeta):
        period = 1.0 / (frequency * math.sqrt(1.0 - zeta * zeta))
        amplitudes, times = shaper_of(p, period)
        low = _vector(amplitudes, times, p[4] * omega, zeta)
        high = _vector(amplitudes, times, p[5] * omega, zeta)
        h = 1e-6
        slope = (magnitude(amplitudes, times, omega * (1 + h), zeta)
                 - magnitude(amplitudes, times, omega * (1 - h), zeta)) / (2 * h)
        return [*low, *high, magnitude(amplitudes, times, omega, zeta) - tolerance, slope]

    import scipy.optimize  # here: only EI needs it, and the import is 0.2 s of every run's start

    # continuation in ζ from the undamped closed form: each solution starts the next
    solution = [(1 + tolerance) / 4, (1 - tolerance) / 2, 0.5, 1.0, 0.85, 1.15]
    for zeta in np.linspace(0.0, damping, max(1, int(math.ceil(damping / 0.05))) + 1)[1 if damping else 0:]:
        # full output: no warning when xtol cannot be met; the residual below decides
        solution = scipy.optimize.fsolve(equations, solution, args=(float(zeta),), xtol=1e-13, full_output=True)[0]
    amplitudes, times = shaper_of(solution)
    residual = float(np.max(np.abs(equations(solution, damping))))
    if not (residual <= 1e-9 and min(amplitudes) > 0.0 and 0.0 < times[1] < times[2]
            and solution[4] < 1.0 < solution[5]):
        raise DesignError(f"no EI shaper for {frequency:g} Hz, damping {damping:g}, tolerance {tolerance:g} "
                          f"(residual {residual:.2g})")
    return _normalised("ei", amplitudes, times, frequency, damping)


def shaper(name: str, frequency: float, damping: float = 0.0, tolerance: float = EI_TOLERANCE) -> Shaper:
    """The shaper ``name`` (one of :data:`SHAPERS`) for the mode ``(frequency [Hz], damping)``."""
    if name == "zv":
        return zv(frequency, damping)
    if name == "zvd":
        return zvd(frequency, damping)
    if name == "mzv":
        return mzv(frequency, damping)
    if name == "ei":
        return ei(frequency, damping, tolerance)
    raise ValueError(f"unknown shaper {name!r}; expected one of {', '.join(SHAPERS)}")


def residual_vibration(s: Shaper, frequency, damping: float | None = None) -> np.ndarray:
    """``V(ω, ζ)`` of Singer & Seering (module docstring) at ``frequency`` [Hz] (array-like).

    ``damping`` is the true mode's (default: the design's). 1 means as much
    vibration as the unshaped command, 0 none.
    """
    zeta = s.damping if damping is None else float(damping)
    f = np.atleast_1d(np.asarray(frequency, dtype=float))
    out = np.empty(f.shape)
    for i, value in enumerate(f.flat):
        out.flat[i] = math.hypot(*_vector(s.amplitudes, s.times, 2.0 * math.pi * value, zeta))
    return out


def pd_closed_loop(plant, pd) -> np.ndarray:
    """``A_cl = A − B [kp, 0, kd, 0]``: Eq. 4 under the drive's PD with ``r = 0`` (continuous)."""
    from rasidctl.method.model import pendulum_state_space

    ss = pendulum_state_space(plant)
    return ss.A - ss.B @ np.array([[pd.kp, 0.0, pd.kd, 0.0]])


def pd_beam_mode(plant, pd) -> tuple[float, float]:
    """The beam mode under the drive's PD: ``(natural frequency [Hz], damping ratio)``.

    The closed loop of Eq. 4 with ``F = kp (r − x1) − kd ẋ1`` (``r = 0``):
    ``A_cl = A − B [kp, 0, kd, 0]``. Its oscillatory pairs are the servo
    mode (base and tip together) and the beam mode (the tip swinging about a
    base the PD holds); the beam mode is the pair whose eigenvector has the
    smallest base-to-tip amplitude ratio ``|x1| / |x2|``. With the defaults:
    33.7 Hz, ζ = 0.078 (the servo mode: 19.1 Hz, ζ = 0.45).

    Raises
    ------
    DesignError
        If the closed loop has no oscillatory mode (nothing to shape).
    """
    values, vectors = np.linalg.eig(pd_closed_loop(plant, pd))
    best = None
    for i, value in enumerate(values):
        if value.imag <= 0.0:
            continue
        ratio = abs(vectors[0, i]) / max(abs(vectors[1, i]), 1e-300)
        if best is None or ratio < best[0]:
            best = (ratio, value)
    if best is None:
        raise DesignError("the drive's PD loop has no oscillatory beam mode to shape; set control.shaper_hz")
    value = best[1]
    omega = abs(value)
    return float(omega / (2.0 * math.pi)), float(-value.real / omega)


# ---------------------------------------------------------------- the shaped trajectory


@dataclass(frozen=True)
class ShapedMove:
    """A tip trajectory and its shaped command on one time axis.

    Attributes
    ----------
    tip : Trajectory
        The user's ``x_d``, delayed by :attr:`pre_ticks` when the shaped
        command must start before it (a move that starts without a rest).
    command : Trajectory
        ``x_s(t) = Σ A_i tip(t − t_i + τ)``, same duration as ``tip``.
    shaper : Shaper
    pre_ticks, post_ticks : int
        Ticks of rest added before and after ``x_d`` (0 when its own rests
        cover the shaper's advance ``τ`` and its tail ``t_n − τ``).
    """

    tip: Trajectory
    command: Trajectory
    shaper: Shaper
    pre_ticks: int
    post_ticks: int


def _rests(trajectory: Trajectory) -> tuple[float, float]:
    """How long ``trajectory`` rests at its start and at its end [s]."""
    seg = trajectory.segments
    moving = np.nonzero((seg.jerk[:-1] != 0.0) | (seg.v0[:-1] != 0.0) | (seg.a0[:-1] != 0.0))[0]
    if moving.size == 0:
        return seg.duration, seg.duration
    return float(seg.t0[moving[0]]), float(seg.t0[-1] - seg.t0[moving[-1] + 1])


def _superposed(trajectory: Trajectory, amplitudes, shifts, duration: float, name: str) -> Trajectory:
    """``Σ A_i trajectory(t − d_i)`` on ``[0, duration]`` as exact constant-jerk segments."""
    seg = trajectory.segments
    shifts = np.asarray(shifts, dtype=float)
    amplitudes = np.asarray(amplitudes, dtype=float)
    breaks = (seg.t0[None, :] + shifts[:, None]).ravel()
    breaks = np.unique(np.concatenate([[0.0, duration], breaks[(breaks > 0.0) & (breaks < duration)]]))
    # merge breaks closer than a nanosecond (round-off of the shifts): no zero-length segments
    breaks = breaks[np.concatenate([[True], np.diff(breaks) > 1e-9])]
    breaks[-1] = duration

    end = seg.duration

    def total(t):
        p = v = a = j = 0.0
        for amplitude, shift in zip(amplitudes, shifts):
            local = t - shift
            pi, vi, ai, ji = trajectory.sample(local)
            moving = (local >= 0.0) & (local < end)  # outside its span the trajectory rests
            p = p + amplitude * pi
            v = v + amplitude * np.where(moving, vi, 0.0)
            a = a + amplitude * np.where(moving, ai, 0.0)
            j = j + amplitude * np.where(moving, ji, 0.0)
        return p, v, a, j

    p0, v0, a0, _ = total(breaks)
    _, _, _, jerk = total((breaks[:-1] + breaks[1:]) / 2.0)
    return Trajectory(Segments(breaks, np.asarray(p0), np.asarray(v0), np.asarray(a0), np.append(jerk, 0.0)),
                      name=name)


def shape_trajectory(trajectory: Trajectory, s: Shaper, rate_hz: float) -> ShapedMove:
    """The shaped command of ``trajectory`` (module docstring), on whole ticks of ``rate_hz``.

    Where the trajectory's own rest at the start is shorter than the advance
    ``τ`` (or its rest at the end shorter than ``t_n − τ``), whole ticks of
    rest are added to both the tip trajectory and the command, so the shaped
    command starts and ends at rest inside the reference; the total duration
    is checked against the trajectory bounds (:func:`rasidctl.method.trajectory.check_duration`).
    """
    rest_start, rest_end = _rests(trajectory)
    tau, tail = s.delay, s.duration - s.delay
    pre = int(math.ceil(max(0.0, tau - rest_start) * rate_hz - 1e-9))
    post = int(math.ceil(max(0.0, tail - rest_end) * rate_hz - 1e-9))
    lead_in = pre / rate_hz
    duration = trajectory.duration + (pre + post) / rate_hz
    name = trajectory.name or "trajectory"
    check_duration(duration, f"{name} shaped by {s.name}", rate_hz)
    tip = trajectory if pre == 0 and post == 0 else _superposed(trajectory, [1.0], [lead_in], duration, name)
    shifts = [lead_in + t - tau for t in s.times]
    command = _superposed(trajectory, s.amplitudes, shifts, duration, f"{name} shaped by {s.name}")
    return ShapedMove(tip, command, s, pre, post)
