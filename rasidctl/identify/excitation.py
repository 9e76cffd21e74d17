"""The identification experiment: a multisine the drive's PD follows.

The PD target is

.. math::  r(t) = A\\, w(t) \\sum_k a_k \\sin(2π f_k t + φ_k)

with ``f_k`` on the grid ``k / T_p`` of one period ``T_p``: log-spaced lines
from ``f_low`` to ``f_high`` (the rigid body under the PD, the servo mode
at about 19 Hz and the beam mode at about 34 Hz for Table 1), plus a dense
band of ±40 % around the beam mode the nominal model predicts under the PD
(:func:`rasidctl.method.shaping.pd_beam_mode`), so a beam 30 % off its
nominal values is still well excited. Line amplitudes fall as ``1 / f``
(an even spread of speed); phases are drawn from ``seed`` (the held-out
experiment uses another seed: the same spectrum, another signal).
``w(t)`` rises from 0 to 1 over ``ramp`` seconds by the quintic smoothstep
``6s⁵ − 15s⁴ + 10s³`` (position, speed and acceleration start and end at
rest) and falls the same way after ``periods`` whole periods.

The amplitude ``A`` is the largest that keeps, on the nominal model under
the PD (:class:`rasidctl.identify.tick_model.TickModel`): the base within
``±amplitude``, the PD force within ``force_fraction`` of the force limit,
the tip's deflection and the base's and tip's following of the target
within half of ``runtime.tip_error_limit`` and ``runtime.base_error_limit``.
The predicted motion is then checked by
:func:`rasidctl.method.motion_check.check_motion` like any motion (travel with the
worst-case stops, speed, acceleration, force) before anything moves, and
the daemon checks it again against the drive's absolute travel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rasidctl.config import Config, PDGains
from rasidctl.errors import InputError
from rasidctl.identify.errors import IdentifyError
from rasidctl.identify.tick_model import DriveLoop, TickModel
from rasidctl.method.reference import Reference
from rasidctl.method.shaping import pd_beam_mode
from rasidctl.method.trajectory import Segments, Trajectory

#: Bounds of the excitation's settings (checked before anything is built).
MAX_PERIODS = 20
MAX_PERIOD = 20.0
MAX_LINES = 400


@dataclass(frozen=True)
class ExcitationSpec:
    """The experiment's settings (``rasidctl identify`` flags of the same names).

    Attributes
    ----------
    amplitude : float
        Largest base excursion from the start [m] (default 1 mm).
    f_low, f_high : float
        The band [Hz].
    period : float
        ``T_p`` [s]; the frequency grid is ``1 / T_p``.
    periods : int
        Whole periods at full amplitude.
    ramp : float
        Fade-in and fade-out [s].
    lines : int
        Log-spaced lines over the band (before the beam-mode band is added).
    force_fraction : float
        Share of the force limit the predicted PD force may use.
    seed : int
        The phases' random stream.
    """

    amplitude: float = 1.0e-3
    f_low: float = 1.0
    f_high: float = 80.0
    period: float = 2.0
    periods: int = 8
    ramp: float = 0.5
    lines: int = 40
    force_fraction: float = 0.5
    seed: int = 1

    def check(self) -> None:
        """Refuse settings outside their bounds (:class:`rasidctl.errors.InputError`, exit 2, naming the setting)."""
        def need(ok: bool, text: str) -> None:
            if not ok:
                raise InputError(f"excitation: {text}")
        need(math.isfinite(self.amplitude) and 1e-5 <= self.amplitude <= 0.02,
             f"amplitude must be 0.01 … 20 mm, got {self.amplitude * 1e3:g} mm")
        need(math.isfinite(self.period) and 0.5 <= self.period <= MAX_PERIOD,
             f"period must be 0.5 … {MAX_PERIOD:g} s, got {self.period:g}")
        need(1 <= self.periods <= MAX_PERIODS, f"periods must be 1 … {MAX_PERIODS}, got {self.periods}")
        need(math.isfinite(self.f_low) and math.isfinite(self.f_high) and 0 < self.f_low < self.f_high <= 500.0,
             f"the band must satisfy 0 < f_low < f_high <= 500 Hz, got {self.f_low:g} … {self.f_high:g}")
        need(self.f_low >= 1.0 / self.period, f"f_low {self.f_low:g} Hz is below the grid 1/period "
                                                f"{1.0 / self.period:g} Hz")
        need(2 <= self.lines <= MAX_LINES, f"lines must be 2 … {MAX_LINES}, got {self.lines}")
        need(math.isfinite(self.ramp) and 0.05 <= self.ramp <= 5.0, f"ramp must be 0.05 … 5 s, got {self.ramp:g}")
        need(math.isfinite(self.force_fraction) and 0.01 <= self.force_fraction <= 0.9,
             f"force_fraction must be 0.01 … 0.9, got {self.force_fraction:g}")

    @property
    def duration(self) -> float:
        """The whole experiment [s] (ramps included)."""
        return self.periods * self.period + 2.0 * self.ramp


@dataclass(frozen=True)
class Excitation:
    """A designed experiment.

    Attributes
    ----------
    trajectory : Trajectory
        The PD target as a trajectory (``pd-paper`` sends it straight to the drive).
    frequencies : ndarray
        The excited lines [Hz].
    scale : float
        ``A`` [m] (the multisine's unit peak times this).
    limited_by : str
        Which bound set ``A``.
    motion : Reference
        The predicted motion on the nominal model (for the motion check).
    spec : ExcitationSpec
    """

    trajectory: Trajectory
    frequencies: np.ndarray
    scale: float
    limited_by: str
    motion: Reference
    spec: ExcitationSpec


def excitation_lines(spec: ExcitationSpec, mode_hz: float | None) -> np.ndarray:
    """The excited frequencies [Hz]: log-spaced over the band plus ±40 % around ``mode_hz``, on the grid."""
    step = 1.0 / spec.period
    wanted = np.geomspace(spec.f_low, spec.f_high, spec.lines)
    if mode_hz is not None and spec.f_low < mode_hz < spec.f_high:
        wanted = np.concatenate((wanted, np.arange(0.6 * mode_hz, 1.4 * mode_hz, step)))
    grid = np.unique(np.clip(np.round(wanted / step), 1, None).astype(int))
    grid = grid[(grid * step >= spec.f_low - 1e-9) & (grid * step <= spec.f_high + 1e-9)]
    return grid * step


def _window(t: np.ndarray, ramp: float, duration: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``w, w', w''`` of the quintic-smoothstep window."""
    w = np.ones_like(t)
    dw = np.zeros_like(t)
    ddw = np.zeros_like(t)
    for part, sign in (((t < ramp), 1.0), ((t > duration - ramp), -1.0)):
        s = (t[part] if sign > 0 else duration - t[part]) / ramp
        w[part] = s**3 * (10 - 15 * s + 6 * s**2)
        dw[part] = sign * 30 * s**2 * (1 - s) ** 2 / ramp
        ddw[part] = 60 * s * (1 - s) * (1 - 2 * s) / ramp**2
    return w, dw, ddw


def _unit_multisine(spec: ExcitationSpec, frequencies: np.ndarray, t: np.ndarray):
    rng = np.random.default_rng(spec.seed)
    phases = rng.uniform(0.0, 2.0 * np.pi, frequencies.size)
    amplitudes = frequencies[0] / frequencies
    omega = 2.0 * np.pi * frequencies
    arg = np.outer(t, omega) + phases
    s = np.sin(arg) @ amplitudes
    ds = np.cos(arg) @ (amplitudes * omega)
    dds = -np.sin(arg) @ (amplitudes * omega**2)
    w, dw, ddw = _window(t, spec.ramp, spec.duration)
    x = w * s
    v = dw * s + w * ds
    a = ddw * s + 2 * dw * ds + w * dds
    peak = float(np.max(np.abs(x)))
    return x / peak, v / peak, a / peak


def drive_loop_of(config: Config) -> DriveLoop:
    """The PD loop the configuration says the drive runs (checked against HELLO_ACK at the handshake)."""
    rates = config.rates
    return DriveLoop(kp=config.pd.kp, kd=config.pd.kd, period=1.0 / rates.control_hz,
                     substeps=int(round(rates.pd_hz / rates.control_hz)))


def design_excitation(config: Config, spec: ExcitationSpec) -> Excitation:
    """Design, scale and check the experiment on the configuration's (nominal) plant.

    Raises
    ------
    IdentifyError
        Bad settings.
    rasidctl.method.motion_check.MotionError
        The scaled motion still breaks a limit (exit 2, naming it).
    """
    from rasidctl.method.motion_check import check_motion

    spec.check()
    rate = config.rates.control_hz
    try:
        mode_hz = pd_beam_mode(config.plant, PDGains(kp=config.pd.kp, kd=config.pd.kd))[0]
    except Exception:  # noqa: BLE001 - no oscillatory mode under the PD: the log-spaced lines alone
        mode_hz = None
    frequencies = excitation_lines(spec, mode_hz)
    if frequencies.size < 2:
        raise IdentifyError(f"excitation: the band {spec.f_low:g} … {spec.f_high:g} Hz holds fewer than 2 lines "
                            f"of the {1.0 / spec.period:g} Hz grid")
    count = int(round(spec.duration * rate)) + 1
    t = np.arange(count) / rate
    x, v, a = _unit_multisine(spec, frequencies, t)
    model = TickModel(config.plant, drive_loop_of(config))
    # the target of interval (i, i+1] is x(i+1) (pd-paper: the next sample, one tick late)
    unit = model.simulate(np.append(x[1:], 0.0), 0.0, np.zeros(5))
    rt = config.runtime
    bounds = {
        "amplitude": (spec.amplitude, np.max(np.abs(x))),
        "force": (spec.force_fraction * config.actuator.force_limit,
                  max(np.max(np.abs(unit.force_first)), np.max(np.abs(unit.force_mean)))),
        "tip deflection": (0.5 * rt.tip_error_limit, np.max(np.abs(unit.tip - unit.base))),
        "tip following": (0.5 * rt.tip_error_limit, np.max(np.abs(unit.tip - x))),
        "base following": (0.5 * rt.base_error_limit, np.max(np.abs(unit.base - x))),
        "speed": (0.5 * rt.speed_limit, np.max(np.abs(v))),
        "acceleration": (0.5 * rt.accel_limit, np.max(np.abs(a))),
    }
    limited_by, scale = min(((name, bound / peak) for name, (bound, peak) in bounds.items() if peak > 0),
                            key=lambda item: item[1])
    jerk = np.append(np.diff(a) * rate, 0.0) * scale
    trajectory = Trajectory(Segments(t0=t, p0=x * scale, v0=v * scale, a0=a * scale, jerk=jerk),
                            name=f"identify-multisine-{spec.seed}")
    states = unit.state[:, :4] * scale
    motion = Reference(t=t, state=states, force=unit.force_mean * scale, mode="model",
                       tip_accel=unit.accel * scale)
    check_motion(config, motion)
    return Excitation(trajectory=trajectory, frequencies=frequencies, scale=scale, limited_by=limited_by,
                      motion=motion, spec=spec)
