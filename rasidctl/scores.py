"""Scores of a simulated or recorded run (all from 1 kHz samples).

Definitions (SI inside, reported in mm / N / %):

* tip error ``e2(k) = x2(k) − x_d(k)``: ``max_tip_error_mm = max |e2|``,
  ``rms_tip_error_mm``, ``tip_mse_mm2 = mean(e2²)``;
* ``peak_force_N``: the largest |force| actually applied to the plant
  (including PD sub-steps);
* ``saturated_ticks``: ticks where the law asked for more than the limit;
* ``overshoot_pct``: for each move of the reference (distance ``D`` to a
  target ``p``), ``max(sign(D) (x2 − p)) / |D| · 100`` from the start of the
  move to the start of the next one; the largest over the moves, ≥ 0;
* ``base_oscillation_mm``: vibration of the base, the largest |value| of the
  base error ``x1 − x_d`` after a zero-phase 2nd-order Butterworth high-pass
  at 10 Hz (removes the quasi-static lag, keeps the ≈ 34 Hz beam mode);
* ``switches``: ticks where the VSC gain pattern changed.
"""

from __future__ import annotations

import numpy as np

BASE_HIGHPASS_HZ = 10.0


def move_windows(v_d: np.ndarray, x_d: np.ndarray):
    """Yield ``(start, stop, target, distance)`` index windows of each move."""
    moving = np.abs(v_d) > 0.0
    edges = np.flatnonzero(np.diff(moving.astype(int)))
    starts = [i + 1 for i in edges if not moving[i]]
    if moving[0]:
        starts.insert(0, 0)
    for n, start in enumerate(starts):
        stop_move = start + int(np.argmax(~moving[start:])) if np.any(~moving[start:]) else len(v_d) - 1
        window_end = starts[n + 1] if n + 1 < len(starts) else len(v_d)
        origin = x_d[start - 1] if start > 0 else x_d[0]
        target = x_d[stop_move]
        distance = target - origin
        if distance != 0.0:
            yield start, window_end, target, distance


def overshoot_pct(x2: np.ndarray, x_d: np.ndarray, v_d: np.ndarray) -> float:
    worst = 0.0
    for start, stop, target, distance in move_windows(v_d, x_d):
        excess = np.max(np.sign(distance) * (x2[start:stop] - target))
        worst = max(worst, 100.0 * excess / abs(distance))
    return float(worst)


def base_oscillation(x1: np.ndarray, x_d: np.ndarray, rate_hz: float) -> float:
    error = x1 - x_d
    if error.size < 20:
        return float(np.max(np.abs(error - error.mean()))) if error.size else 0.0
    import scipy.signal  # here, not at the top: the import takes 0.6 s, and the daemon's summary
    # (tip_scores) never needs it (rasidctl.method.design.discretise)

    sos = scipy.signal.butter(2, BASE_HIGHPASS_HZ, btype="highpass", fs=rate_hz, output="sos")
    return float(np.max(np.abs(scipy.signal.sosfiltfilt(sos, error))))


def cycle_scores(error: np.ndarray, index: np.ndarray, cycle_starts: np.ndarray) -> list:
    """The tip scores of each cycle of a repeated move (the definitions of :func:`tip_scores`).

    Parameters
    ----------
    error : ndarray
        Tip error ``x2 − x_d`` [m] of the scored ticks.
    index : ndarray of int
        The trajectory's tick of each (0: the trajectory's first).
    cycle_starts : sequence of int
        The first tick of each cycle (the first 0; :meth:`rasidctl.method.trajectory.Trajectory.cycle_ticks`).

    Returns
    -------
    list of dict
        ``[{"cycle", "tip_mse_mm2", "max_tip_error_mm"}]``, cycles numbered from 1; a cycle with no
        scored tick (the run left before it) is not listed.
    """
    error, index = np.asarray(error, dtype=float), np.asarray(index)
    cycle = np.searchsorted(np.asarray(cycle_starts), index, side="right") - 1
    out = []
    for c in range(len(cycle_starts)):
        mine = error[cycle == c]
        if mine.size:
            scores = tip_scores(mine)  # (the run's definitions: its MSE is the cycles' tick-weighted mean)
            out.append({"cycle": c + 1, "tip_mse_mm2": scores["tip_mse_mm2"],
                        "max_tip_error_mm": scores["max_tip_error_mm"]})
    return out


def tip_scores(error: np.ndarray) -> dict:
    """``max_tip_error_mm``, ``rms_tip_error_mm``, ``tip_mse_mm2`` of a tip error ``x2 − x_d`` [m].

    The one definition of the tip scores: simulations, the daemon's summary
    (on the emulator's ground truth) and ``rasidctl plot`` all call it.
    """
    return {
        "max_tip_error_mm": 1e3 * float(np.max(np.abs(error))),
        "rms_tip_error_mm": 1e3 * float(np.sqrt(np.mean(error**2))),
        "tip_mse_mm2": 1e6 * float(np.mean(error**2)),
    }


def tracking_metrics(
    x1: np.ndarray, x2: np.ndarray, x_d: np.ndarray, v_d: np.ndarray, rate_hz: float
) -> dict:
    """Tip tracking and base vibration scores from 1 kHz sample arrays."""
    error = x2 - x_d
    finite = bool(np.all(np.isfinite(error)) and np.all(np.isfinite(x1)))
    if not finite:
        inf = float("inf")
        return {"max_tip_error_mm": inf, "rms_tip_error_mm": inf, "tip_mse_mm2": inf,
                "overshoot_pct": inf, "base_oscillation_mm": inf}
    return {
        **tip_scores(error),
        "overshoot_pct": overshoot_pct(x2, x_d, v_d),
        "base_oscillation_mm": 1e3 * base_oscillation(x1, x_d, rate_hz),
    }
