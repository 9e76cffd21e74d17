r"""The whole planned motion, checked against every limit before anything moves.

``rasidctl run --trajectory 100mm`` used to pass every check, enable the
drive and trip at +80.4 mm with 75 mm of tip error; a CSV asking for 10⁶ m
failed inside the tick. Now ``run`` (and ``check-config`` with the same
flags) refuses such a motion with exit 2, naming the first tick and the
limit, before ENABLE.

What is checked, at every tick ``j`` of the move (``T`` the tick period,
``D`` the setpoint lead):

* the **base motion the law will ask for**: the model-based reference of
  :func:`rasidctl.method.reference.plan_reference` (the base position ``x1_d``,
  velocity ``v1_d`` and force ``F_d`` for which the pendulum model's tip
  follows the trajectory exactly, Eq. 4), whatever law runs — any law that
  makes the tip follow asks the base for about this — and the tip reference
  ``x_d`` itself (what the ``pd-paper`` law sends);
* **travel**, relative to the start (``runtime.travel``) and, once the start
  position is known, absolute against the drive's announced limits (which
  also keeps every setpoint inside the wire's int32): the base reference
  itself, and the excursion of the worst-case controlled stop from that tick
  — the stop is planned on the tip reference (:mod:`rasidctl.runtime.controlled_stop`),
  so from ``(ẋ_d, ẍ_d)``:

  .. math::  [\,x_d(j) + \min(0,\ ẋ_d (D+1) T) + s_{lo} - δ - e_b,\;
              x_d(j) + \max(0,\ ẋ_d (D+1) T) + s_{hi} + δ + e_b\,]

  with ``[s_lo, s_hi]`` the excursion of the time-optimal jerk-limited stop
  (:func:`rasidctl.method.stopping.stop_extent`, limits ``runtime.stop_deceleration``,
  ``runtime.stop_jerk``), the ``D + 1`` ticks at speed before a stop acts,
  ``δ`` the largest base-to-tip offset of the model reference
  ``max |x1_d − x_d|`` scaled by ``max(1, stop_deceleration / max |ẍ_d|)``
  (the base leads the tip in proportion to the acceleration) and
  ``e_b = runtime.base_error_limit`` (the base may be that far off before a
  monitor trips, and a controlled stop is abandoned at it); and, joined to
  that, the drive's own stop (``runtime.drive_stop_deceleration``,
  ``runtime.drive_stop_jerk``: the drive's documented limits) from the base
  reference's ``(v1_d, a1_d)``, after the scheduled setpoints, the drive's
  watchdog (once HELLO_ACK announced it) and one tick at speed — the stop a
  DISABLE, a dead host or an abandoned controlled stop gets;
* **speed** ``|v1_d|, |ẋ_d| ≤ runtime.speed_limit``;
* **acceleration** ``|a1_d| ≤ runtime.accel_limit`` (``a1_d`` by central
  differences of ``v1_d``);
* **force** ``|F_d + F_c sign(v1_d) + c_v v1_d| ≤ actuator.force_limit``:
  the feed-forward, with the base friction ``drive.friction_coulomb`` and
  ``drive.friction_viscous`` identified (0 unless ``rasidctl identify``
  measured them), must leave the amplifier room.

The trajectory's length and duration are bounded before it is sampled
(:mod:`rasidctl.method.trajectory`), so this check's work is bounded too.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from rasidctl.config import Config
from rasidctl.errors import InputError
from rasidctl.method.reference import Reference, plan_reference
from rasidctl.method.stopping import StopPlanError, stop_extent
from rasidctl.method.trajectory import Trajectory

#: Largest setpoint magnitude the wire carries [counts] (SETPOINT.position_counts is int32).
INT32_MAX = 2 ** 31 - 1


class MotionError(InputError):
    """The planned motion breaks a limit (exit 2); nothing was enabled."""


@dataclass(frozen=True)
class MotionReport:
    """What the planned motion needs (for ``check-config`` and the log).

    Attributes
    ----------
    low, high : float
        Lowest and highest base position it may reach, worst-case stops
        included, relative to the start [m].
    peak_speed, peak_acceleration, peak_force : float
        Largest ``|v1_d|`` [m/s], ``|a1_d|`` [m/s²], ``|F_d|`` [N].
    worst_stop : float
        Longest stop distance from any tick [m].
    """

    low: float
    high: float
    peak_speed: float
    peak_acceleration: float
    peak_force: float
    worst_stop: float

    def describe(self) -> str:
        return (f"base {1e3 * self.low:+.1f} … {1e3 * self.high:+.1f} mm with worst-case stops, "
                f"peak {self.peak_speed:.3g} m/s, {self.peak_acceleration:.3g} m/s², {self.peak_force:.3g} N")


def model_reference(config: Config, trajectory: Trajectory, law_reference: Reference | None = None) -> Reference:
    """The model-based reference of ``trajectory`` (reusing the law's if it is one)."""
    if law_reference is not None and law_reference.mode == "model":
        return law_reference
    return plan_reference(trajectory, config.rates.control_hz, config.plant, "model")


def _stop_extent(v, a, deceleration: float, jerk: float, keys: str) -> tuple:
    """:func:`rasidctl.method.stopping.stop_extent`, its failure a :class:`MotionError` naming the limits
    (limits so small that a stop's duration or distance leaves the float range)."""
    try:
        return stop_extent(v, a, deceleration, jerk)
    except StopPlanError as exc:
        raise MotionError(f"the planned motion cannot be done: {exc} (limits {keys}: "
                          f"{deceleration:g} m/s^2, {jerk:g} m/s^3); nothing was enabled") from None


def _motion_arrays(reference: Reference, rate: float) -> tuple:
    """The reference as arrays, refused unless every value is finite.

    Returns
    -------
    x1, x2, v1, v2, force, a1, tip_accel : np.ndarray
        Base and tip position [m] and velocity [m/s], force [N], base
        acceleration [m/s²] (central differences of ``v1`` at ``rate`` [Hz]) and
        tip acceleration [m/s²] (the reference's, else differences of ``v2``).

    Raises
    ------
    MotionError
        A position, velocity, force or acceleration is NaN or infinite.
    """
    x1, x2, v1, v2 = (np.asarray(column, dtype=float) for column in reference.state.T)
    force = np.asarray(reference.force, dtype=float)
    a1 = np.gradient(v1, 1.0 / rate) if v1.size > 1 else np.zeros_like(v1)
    if not all(np.all(np.isfinite(q)) for q in (x1, x2, v1, v2, force, a1)):
        raise MotionError("the planned motion is not finite (a reference value is NaN or infinite)")
    tip_accel = (np.asarray(reference.tip_accel, dtype=float) if reference.tip_accel is not None
                 else np.gradient(v2, 1.0 / rate) if v2.size > 1 else np.zeros_like(v2))
    if not np.all(np.isfinite(tip_accel)):
        raise MotionError("the planned motion is not finite (a reference acceleration is NaN or infinite)")
    return x1, x2, v1, v2, force, a1, tip_accel


def _envelope(rt, rate: float, x1, x2, v1, v2, a1, tip_accel, watchdog_ticks: int) -> tuple:
    """The base's worst-case extent at every tick, relative to the start [m].

    Joins the controlled stop planned on the tip reference (with the setpoint
    lead and the base-to-tip offset) and the drive's own stop from the base
    reference (after the scheduled setpoints, the bridge and the watchdog),
    widened by ``runtime.base_error_limit`` (module docstring).

    Returns
    -------
    low, high : np.ndarray
        Lowest and highest base position per tick [m].
    stop_lo, stop_hi : np.ndarray
        Excursion of the controlled stop from each tick [m].

    Raises
    ------
    MotionError
        A stop beyond the float range for these limits.
    """
    lead = v2 * (rt.setpoint_lead + 1) / rate
    stop_lo, stop_hi = _stop_extent(v2, tip_accel, rt.stop_deceleration, rt.stop_jerk, "runtime.stop_deceleration, "
                                    "runtime.stop_jerk")
    peak_tip_accel = float(np.max(np.abs(tip_accel))) if tip_accel.size else 0.0
    scale = max(1.0, rt.stop_deceleration / peak_tip_accel) if peak_tip_accel > 0.0 else 1.0
    offset = float(np.max(np.abs(x1 - x2))) * scale
    low = np.minimum(x2 + np.minimum(lead, 0.0) + stop_lo - offset, x1)
    high = np.maximum(x2 + np.maximum(lead, 0.0) + stop_hi + offset, x1)
    # the drive's own stop (DISABLE, a watchdog after the host fell silent, a
    # stop the host abandoned): from the base's state, after the scheduled
    # setpoints and the watchdog have run out
    ahead = v1 * (rt.setpoint_lead + rt.bridge_ticks + watchdog_ticks + 1) / rate
    drive_lo, drive_hi = _stop_extent(v1, a1, rt.drive_stop_deceleration, rt.drive_stop_jerk,
                                      "runtime.drive_stop_deceleration, runtime.drive_stop_jerk")
    low = np.minimum(low, x1 + np.minimum(ahead, 0.0) + drive_lo) - rt.base_error_limit
    high = np.maximum(high, x1 + np.maximum(ahead, 0.0) + drive_hi) + rt.base_error_limit
    return low, high, stop_lo, stop_hi


def _refuse_first(bad: np.ndarray, rate: float, what: Callable[[int], str]) -> None:
    """Refuse the motion at the first tick where ``bad`` holds (``rate`` [Hz]; ``what(j)`` says why).

    Raises
    ------
    MotionError
        Naming the tick, its time [s] and ``what(j)``.
    """
    if np.any(bad):
        j = int(np.argmax(bad))
        raise MotionError(f"the planned motion cannot be done: at tick {j} ({j / rate:.3f} s into the move) "
                          f"{what(j)}; nothing was enabled")


def _check_travel(travel: tuple[float, float], low, high, rate: float) -> None:
    """Check the worst-case extent ``low``, ``high`` [m] against ``runtime.travel`` [m],
    both relative to the start: the upper limit first."""
    lo, hi = travel
    _refuse_first(high > hi, rate, lambda j: f"the base with its worst-case stop reaches {1e3 * high[j]:+.2f} mm, "
                                             f"beyond the travel limit {1e3 * hi:+g} mm (runtime.travel, relative "
                                             f"to the start)")
    _refuse_first(low < lo, rate, lambda j: f"the base with its worst-case stop reaches {1e3 * low[j]:+.2f} mm, "
                                            f"beyond the travel limit {1e3 * lo:+g} mm (runtime.travel, relative "
                                            f"to the start)")


def _check_kinematics(rt, v1, v2, a1, rate: float) -> np.ndarray:
    """Check the larger of the base and tip speed [m/s] against ``runtime.speed_limit``, then
    the base acceleration [m/s²] against ``runtime.accel_limit``; return the speed per tick [m/s]."""
    speed = np.maximum(np.abs(v1), np.abs(v2))
    _refuse_first(speed > rt.speed_limit, rate, lambda j: f"the base speed {speed[j]:.3f} m/s exceeds "
                                                          f"runtime.speed_limit {rt.speed_limit:g} m/s")
    _refuse_first(np.abs(a1) > rt.accel_limit, rate, lambda j: f"the base acceleration {a1[j]:+.3f} m/s^2 exceeds "
                                                               f"runtime.accel_limit {rt.accel_limit:g} m/s^2")
    return speed


def _check_force(limit: float, force, rate: float) -> None:
    """Check the model's force [N] (with the identified friction) against ``actuator.force_limit`` [N]."""
    _refuse_first(np.abs(force) > limit, rate, lambda j: f"the model needs {force[j]:+.1f} N, beyond the "
                                                         f"amplifier's {limit:g} N (actuator.force_limit)")


def _check_wire(resolution: float, low, high, rate: float) -> None:
    """Check that the extent ``low``, ``high`` [m] in setpoint counts (``resolution`` [m]
    per count) fits the wire's int32."""
    _refuse_first(np.maximum(np.abs(low), np.abs(high)) / resolution > INT32_MAX, rate,
                  lambda j: "a setpoint beyond the wire's int32 range of encoder counts")


def _check_drive_travel(start: float, drive_travel: tuple[float, float], low, high, rate: float) -> None:
    """Check the absolute extent ``start + low``, ``start + high`` [m] against the drive's
    announced travel limits [m]: the upper limit first."""
    d_lo, d_hi = drive_travel
    _refuse_first(start + high > d_hi, rate,
                  lambda j: f"the base with its worst-case stop reaches {1e3 * (start + high[j]):.2f} mm, "
                            f"beyond the drive's travel limit {1e3 * d_hi:.2f} mm (from the start at "
                            f"{1e3 * start:.2f} mm)")
    _refuse_first(start + low < d_lo, rate,
                  lambda j: f"the base with its worst-case stop reaches {1e3 * (start + low[j]):.2f} mm, "
                            f"beyond the drive's travel limit {1e3 * d_lo:.2f} mm (from the start at "
                            f"{1e3 * start:.2f} mm)")


def check_motion(config: Config, reference: Reference, start: float | None = None,
                 drive_travel: tuple[float, float] | None = None, watchdog_ticks: int = 0) -> MotionReport:
    """Refuse a motion that cannot be done; report what it needs otherwise.

    Parameters
    ----------
    config : Config
    reference : Reference
        The model-based reference of the move (:func:`model_reference`).
    start : float, optional
        The base position the move starts from [m] (the drive's encoder,
        before ENABLE); with ``drive_travel`` the absolute check is made too.
    drive_travel : (float, float), optional
        The drive's announced travel limits [m] (HELLO_ACK).
    watchdog_ticks : int
        The drive's watchdog (HELLO_ACK): how long it may follow the last
        scheduled setpoints after the host falls silent, before its own stop.
        A 1.1 drive with a plan follows the plan instead, for up to its
        host-silence limit: the plan is this reference's own Eq. 13 setpoints,
        so that motion and the drive's stop from any tick of it are the ones
        checked here (docs/reliability.md §12).

    Raises
    ------
    MotionError
        Naming the first tick, the quantity, its value and the limit.
    """
    rt = config.runtime
    rate = config.rates.control_hz
    x1, x2, v1, v2, force, a1, tip_accel = _motion_arrays(reference, rate)
    low, high, stop_lo, stop_hi = _envelope(rt, rate, x1, x2, v1, v2, a1, tip_accel, watchdog_ticks)
    _check_travel(rt.travel, low, high, rate)
    speed = _check_kinematics(rt, v1, v2, a1, rate)
    drive = config.drive
    if drive.friction_coulomb or drive.friction_viscous:  # the identified friction the move must overcome too
        force = force + np.sign(v1) * drive.friction_coulomb + drive.friction_viscous * v1
    learning = config.control.learning
    if learning.enabled:  # a learned correction may add up to its bound, either way
        force = np.abs(force) + learning.max_correction_N
    _check_force(config.actuator.force_limit, force, rate)
    _check_wire(config.control.setpoint_resolution or 1e-6, low, high, rate)
    if start is not None and drive_travel is not None:
        _check_drive_travel(start, drive_travel, low, high, rate)
    stops = np.maximum(np.abs(stop_lo), np.abs(stop_hi))
    return MotionReport(float(low.min()), float(high.max()), float(speed.max()), float(np.abs(a1).max()),
                        float(np.abs(force).max()), float(stops.max()))
