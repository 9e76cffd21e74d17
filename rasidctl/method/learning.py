"""Learning across the cycles of a repeated move: a feed-forward correction (issue 27, §4).

A wrong model leaves a tip error that repeats from cycle to cycle (the
quasi-static bending lag of a wrong tip mass or stiffness: with the tip
15.8 % heavier than the model, 97 % of the tip error's energy repeats,
docs/learning.md). Iterative learning control (ILC) removes what repeats:
the force of the next cycle is corrected by what the cycles so far say.
The correction is spanned by a basis function of the reference, as wafer
stages tune their feed-forward (Van der Meulen, Tousain & Bosgra 2008;
Bolder & Oomen 2015): the tip reference's acceleration, low-passed without
phase at ``q_filter_hz`` and scaled to a peak of 1 (:data:`BASES`), so that

.. math::  F_{\\mathrm{corr}}(k) = θ \\, ψ(k) \\quad [\\mathrm{N}], \\qquad \\max_k |ψ(k)| = 1 .

One number is what the measurements can tell: the error to remove is about
7 µm RMS, and the camera (30 Hz, 45 µm) is the only sensor that sees the
tip's position without the model. The accelerometer sees it only as a
fourth derivative, next to effects the model does not have (a second beam
mode whose participation scales with the base's acceleration, the
accelerometer's low-pass, the force's feedthrough): fitted with it, the
correction learned those instead and made the tip worse (docs/learning.md).

**The update.** ``R`` is the tip's response to ``ψ`` with the loop closed
(the law, the estimator, the loop delay and its prediction, the drive's
PD: the stand-in of :func:`rasidctl.sim.responses.learning_plan`, on the
configured plant). After cycle ``c``, run with ``θ_c``, the camera's errors
``e(q) = x_d(q) − x_2^{cam}(q)`` at its capture ticks ``q`` are fitted,

.. math::  δ_c = \\frac{\\sum_q R(q) e(q)}{\\sum_q R(q)^2}, \\qquad
           v_c = \\frac{s_c^2}{\\sum_q R(q)^2},

(``s_c`` the fit's residual RMS), so that ``m_c = θ_c + δ_c`` measures
``θ*``, the correction that removes the repeating error, with variance
``v_c``. A scalar Kalman filter estimates ``θ*`` from every cycle's ``m_c``:
the prior is the model (``θ* = 0``, standard deviation
``max_correction_N / 2``), and ``θ*`` may drift between cycles (a payload
changes, a beam warms) with the variance ``q_c = γ² v_c / (1 − γ)``, which
makes ``γ`` = ``gain`` the filter's gain once the cycles agree. The next
cycle runs with the estimate, clipped to ``±max_correction_N``: a cycle's
evidence counts by its precision, a first noisy cycle moves the correction
little, and with ``γ = 1`` each cycle's fit is taken as it is (plain ILC).

With the true closed-loop response ``R*`` a cycle measures
``θ_c + (R*/R)(θ* − θ_c)``: the learning converges for ``0 < R*/R < 2``
(the responses' ratio over the plants the model is not:
:func:`convergence_radius`; docs/learning.md measures it over Table 3's
ranges). The fit takes only the frames the estimator took, the first of a
capture tick, and leaves out those beyond :data:`OUTLIER_SPREADS` robust
spreads of the cycle's residuals; a cycle with fewer than
:data:`MIN_FRAMES` frames leaves the estimate as it was. A cycle whose
camera error grew to more than :data:`DIVERGED_RATIO` × the best cycle's
(twice in a row) returns to the best cycle's correction and freezes the
learning (a warning): a guard against a failing camera, since the bounded
correction itself moves the tip by at most about 26 µm.

The correction is added to the reference rows' feed-forward of the ticks
still to come (never to a tick already planned: it is written from
``k + D + 1``), between the cycles' moves: the update falls in the rest at
the end of each cycle, after the camera's frames of the cycle can have
arrived. The last cycle, which no update measures, is folded into the
estimate after the run (:meth:`CycleLearner.finish`): a standalone run learns
from the model, and the service starts each job where the last job of the
same move, law and configuration left the estimate (:class:`Learned`,
:mod:`rasidctl.service.learned`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rasidctl.errors import InputError

#: The correction's basis function: the tip reference's acceleration (zero-phase low-passed).
#: A wrong tip mass or stiffness is a wrong force per unit of acceleration (and bending lag);
#: with velocity and jerk too, a cycle's fit took more noise than error (docs/learning.md).
BASES = ("acceleration",)
#: A cycle's camera error RMS above this × the best cycle's, twice in a row, freezes the learning.
DIVERGED_RATIO = 4.0
#: Fewest camera frames a cycle's fit needs.
MIN_FRAMES = 8
#: Most camera frames a cycle keeps (a camera that floods the link cannot grow the learner).
MAX_FRAMES = 4096
#: A frame whose residual is beyond this many robust spreads (1.4826 × the median absolute
#: deviation) of its cycle's is an outlier: left out of the fit.
OUTLIER_SPREADS = 5.0
#: The low-pass: a Butterworth of this order, run forward and back (zero phase).
FILTER_ORDER = 2


def lowpass(values: np.ndarray, cutoff_hz: float, rate_hz: float, axis: int = 0) -> np.ndarray:
    """Zero-phase Butterworth low-pass (:data:`FILTER_ORDER`, forward and back) along ``axis``."""
    import scipy.signal  # (only a run that learns needs it: a run's start stays light)

    sos = scipy.signal.butter(FILTER_ORDER, cutoff_hz, fs=rate_hz, output="sos")
    n = values.shape[axis]
    padlen = min(3 * (2 * len(sos) + 1), n - 1)
    return scipy.signal.sosfiltfilt(sos, values, axis=axis, padlen=max(padlen, 0))


def basis_forces(tip_velocity: np.ndarray, rate_hz: float, cutoff_hz: float) -> np.ndarray:
    """The bases ``ψ`` (n × len(:data:`BASES`)) of a tip reference velocity [m/s] per tick: its
    acceleration, low-passed at ``cutoff_hz``, scaled to a peak of 1 (zeros for a reference at rest)."""
    acceleration = np.gradient(np.asarray(tip_velocity, dtype=float)) * rate_hz
    raw = lowpass(acceleration[:, None], cutoff_hz, rate_hz)
    peak = np.max(np.abs(raw), axis=0)
    return raw / np.where(peak > 0.0, peak, 1.0)


@dataclass(frozen=True)
class LearningPlan:
    """What a run's learning needs, made before it connects (:func:`rasidctl.sim.responses.learning_plan`).

    Attributes
    ----------
    bases : ndarray (n, p)
        ``ψ`` over the run's reference rows [N per unit of ``θ``].
    tip : ndarray (n,)
        The tip reference ``x_d`` of each row, relative to the start [m].
    response_tip : ndarray (m, p)
        The stand-in's tip position per unit ``θ`` over its two cycles [m/N].
    template_starts : tuple of int
        The stand-in's first and second cycle's first row: cycle 0 of a run is compared
        with the first, every later one with the second.
    cycle_starts : tuple of int
        The run's cycles' first rows.
    update_before : int
        Rows before the next cycle's first at which a cycle's update is made.
    camera_lag : int
        Ticks after a capture its CAMERA frame is waited for (twice the nominal delay).
    gain, cutoff_hz, max_correction : float
        ``γ``, ``q_filter_hz`` [Hz] and ``max_correction_N`` [N].
    rate_hz : float
    """

    bases: np.ndarray
    tip: np.ndarray
    response_tip: np.ndarray
    template_starts: tuple
    cycle_starts: tuple
    update_before: int
    camera_lag: int
    gain: float
    cutoff_hz: float
    max_correction: float
    rate_hz: float

    @property
    def cycles(self) -> int:
        return len(self.cycle_starts)


@dataclass(frozen=True)
class Learned:
    """The learning's estimate, carried from a run to the next of the same move (the service
    keeps one per move, law and configuration; a frame log's metadata records where a run started).

    Attributes
    ----------
    estimate : float
        The estimate of ``θ*`` [N].
    variance : float
        Its variance [N²].
    cycles : int
        The cycles measured into it.
    """

    estimate: float
    variance: float
    cycles: int

    def as_dict(self) -> dict:
        return {"estimate_N": self.estimate, "sd_N": math.sqrt(self.variance), "cycles": self.cycles}

    @classmethod
    def from_dict(cls, data, where: str) -> "Learned":
        """From :meth:`as_dict`'s form, checked (a recording's metadata is hostile until it is)."""
        if not isinstance(data, dict) or set(data) != {"estimate_N", "sd_N", "cycles"}:
            raise InputError(f"{where}: the learning's start is not an object of estimate_N, sd_N, cycles")
        estimate, sd, cycles = data["estimate_N"], data["sd_N"], data["cycles"]
        numbers = all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                      for v in (estimate, sd))
        if not numbers or not abs(estimate) <= 1e4 or not 0.0 < sd <= 1e4 or not isinstance(cycles, int) \
                or isinstance(cycles, bool) or not 0 <= cycles <= 10 ** 9:
            raise InputError(f"{where}: the learning's start is out of range (|estimate_N| <= 1e4, "
                             "0 < sd_N <= 1e4, 0 <= cycles <= 1e9)")
        return cls(float(estimate), float(sd) ** 2, int(cycles))


def check_learnable(law: str, cycle_starts, rest_ticks: int, needed_ticks: int) -> None:
    """Refuse a learning the run cannot do: a law without a force feed-forward, or a rest
    between the cycles too short for the update (``InputError``, exit 2)."""
    from rasidctl.config.schema import LEARNING_LAWS

    if law not in LEARNING_LAWS:
        raise InputError(f"control.learning.enabled: the law {law!r} has no force feed-forward to correct; "
                         f"learning works with {', '.join(LEARNING_LAWS)}")
    if len(cycle_starts) > 1 and rest_ticks <= needed_ticks:
        raise InputError(f"control.learning.enabled: the rest at the end of a cycle ({rest_ticks} ticks) must be "
                         f"longer than the {needed_ticks} ticks the update needs (the camera's delay twice, "
                         "the loop's lead); give the move a longer dwell")


def correct_rows(rows: list, reference: list, run_start: int, first: int, forces: np.ndarray) -> None:
    """``rows`` (the loop's reference rows by tick, ``run_start`` the tick of the reference's row 0)
    from the reference's row ``first`` on, with its feed-forward corrected by ``forces`` [N]; the
    reference's own rows stay as they are, and a row beyond either list is left alone."""
    last = min(len(reference), len(rows) - run_start)
    for i, force in enumerate(forces.tolist(), first):
        if i >= last:
            break
        state, f_ff = reference[i]
        rows[run_start + i] = (state, f_ff + force)


def convergence_radius(response: np.ndarray, true_response: np.ndarray, gain: float) -> float:
    """``|1 − γ R⁺ R*|`` of the fit-and-take step: below 1, the learning with the gain ``γ``
    converges on the plant whose response to ``ψ`` is ``true_response`` though it fits with
    ``response`` (both over the same rows)."""
    r = np.ravel(response)
    ratio = float(np.dot(r, np.ravel(true_response)) / np.dot(r, r))
    return abs(1.0 - gain * ratio)


class CycleLearner:
    """The learning of one run: the camera's frames of each cycle in, the corrected feed-forward out.

    The loop hands it every camera frame (by the loop's tick), compares each tick with
    :attr:`due`, and at that tick calls :meth:`update`, which returns the rows to rewrite.

    Parameters
    ----------
    plan : LearningPlan
    run_start : int
        The loop tick of the reference's first row.
    lead : int
        The loop's lead ``D`` [ticks]: the rows of ticks up to ``k + D`` are planned at tick ``k``.
    learned : Learned, optional
        Where an earlier run of the same move left the estimate (the service's); by default
        the prior: the model (``θ* = 0``, standard deviation ``max_correction / 2``).
    """

    __slots__ = ("plan", "run_start", "lead", "theta", "estimate", "variance", "due", "cycle", "cameras", "x0",
                 "history", "frozen", "applied_peak", "started_from", "measured_cycles", "finished", "_best",
                 "_worse")

    def __init__(self, plan: LearningPlan, run_start: int, lead: int, learned: Learned | None = None) -> None:
        self.plan = plan
        self.run_start = int(run_start)
        self.lead = int(lead)
        self.started_from = learned
        if learned is None:
            self.estimate = 0.0  # the filter's estimate of θ* [N]
            self.variance = (plan.max_correction / 2.0) ** 2  # its variance [N²]: the prior
            self.measured_cycles = 0
        else:
            self.estimate, self.variance, self.measured_cycles = learned.estimate, learned.variance, learned.cycles
        self.theta = min(max(self.estimate, -plan.max_correction), plan.max_correction)  # what the loop runs [N]
        self.finished = False
        self.cameras: dict = {}  # row → tip [m] of the current cycle's frames
        self.cycle = 0
        self.x0 = 0.0
        self.history: list = []  # one dict per update
        self.frozen: str | None = None
        self.applied_peak = 0.0
        self._best: tuple | None = None  # (camera rms, θ)
        self._worse = 0
        self.due = self._due_tick(0)

    def _due_tick(self, cycle: int) -> int:
        """The loop tick of cycle ``cycle``'s update (-1: none, for the last cycle)."""
        starts = self.plan.cycle_starts
        if cycle + 1 >= len(starts):
            return -1
        return self.run_start + starts[cycle + 1] - self.plan.update_before

    def start(self, x0: float) -> None:
        """The run starts at base position ``x0`` [m] (the camera reports machine coordinates)."""
        self.x0 = float(x0)

    def camera(self, capture_tick: int, tip: float) -> None:
        """A camera frame's tip [m, machine coordinates] captured at loop tick ``capture_tick`` (the
        first of a capture tick counts; at most :data:`MAX_FRAMES` a cycle)."""
        row = capture_tick - self.run_start
        cameras = self.cameras
        if 0 <= row < self.plan.tip.size and row not in cameras and len(cameras) < MAX_FRAMES:
            cameras[row] = tip

    # ---------------------------------------------------------------- update

    def _window(self, cycle: int) -> tuple[int, int]:
        """The rows cycle ``cycle`` is fitted over: from its first to what the update can have seen."""
        plan = self.plan
        starts = plan.cycle_starts
        end = starts[cycle + 1] if cycle + 1 < len(starts) else plan.tip.size
        return starts[cycle], end - plan.update_before - plan.camera_lag

    def _template(self, cycle: int, rows: np.ndarray) -> np.ndarray:
        plan = self.plan
        first = plan.template_starts[min(cycle, 1)]
        return np.clip(rows - plan.cycle_starts[cycle] + first, 0, plan.response_tip.shape[0] - 1)

    def measure(self, cycle: int) -> dict | None:
        """Cycle ``cycle``'s fit: ``m = θ + δ`` [N], its variance ``v`` [N²], the camera's error RMS
        and residual RMS [m] and its frames (``None`` with fewer than :data:`MIN_FRAMES`)."""
        plan = self.plan
        lo, hi = self._window(cycle)
        frames = sorted((row, tip) for row, tip in self.cameras.items() if lo <= row < hi)
        if len(frames) < MIN_FRAMES:
            return None
        rows = np.array([row for row, _ in frames], dtype=int)
        error = np.array([plan.tip[row] + self.x0 - tip for row, tip in frames])
        response = plan.response_tip[self._template(cycle, rows), 0]
        kept = np.ones(rows.size, dtype=bool)
        for _ in range(2):  # the fit, then again without the frames beyond the gate (a camera's outliers)
            energy = float(np.dot(response[kept], response[kept]))
            if kept.sum() < MIN_FRAMES or not energy > 0.0:
                return None
            delta = float(np.dot(response[kept], error[kept])) / energy
            residual = error - response * delta
            spread = 1.4826 * float(np.median(np.abs(residual[kept] - np.median(residual[kept]))))
            kept = np.abs(residual) <= OUTLIER_SPREADS * max(spread, 1e-9)
        residual_rms = float(np.sqrt(np.mean(residual[kept] ** 2)))
        return {"measured": self.theta + delta, "variance": residual_rms ** 2 / energy, "frames": int(kept.sum()),
                "outliers": int(rows.size - kept.sum()), "error_rms": float(np.sqrt(np.mean(error[kept] ** 2))),
                "residual_rms": residual_rms}

    def initial(self) -> tuple[int, np.ndarray]:
        """The correction of the rows up to the first update's reach (from an earlier run's
        estimate; zeros from the prior): ``(0, forces)``."""
        plan = self.plan
        n = plan.bases.shape[0]
        hi = min(self.due + self.lead + 1 - self.run_start, n) if self.due >= 0 else n
        forces = plan.bases[:max(hi, 0), 0] * self.theta
        self.applied_peak = float(np.max(np.abs(forces))) if forces.size else 0.0
        return 0, forces

    def _fold(self, fit: dict, entry: dict) -> None:
        """One cycle's measurement into the Kalman estimate (the prior's drift first)."""
        gain = self.plan.gain
        drift = math.inf if gain >= 1.0 else gain * gain * fit["variance"] / (1.0 - gain)
        prior = self.variance + drift
        k = 1.0 if math.isinf(prior) else prior / (prior + fit["variance"])
        self.estimate += k * (fit["measured"] - self.estimate)
        self.variance = fit["variance"] if math.isinf(prior) else (1.0 - k) * prior
        self.measured_cycles += 1
        entry.update(camera_frames=fit["frames"], camera_outliers=fit["outliers"],
                     camera_error_rms_um=1e6 * fit["error_rms"],
                     camera_residual_rms_um=1e6 * fit["residual_rms"], measured_N=fit["measured"],
                     measured_sd_N=math.sqrt(fit["variance"]), filter_gain=k)

    def finish(self, completed: bool) -> Learned:
        """At the run's end (out of the tick): the last cycle, which no update measured, folded into
        the estimate when the run ``completed`` it (and the learning is not frozen); the state a
        next run of the same move starts from. Once only."""
        if not self.finished and completed and self.frozen is None and self.cycle < self.plan.cycles:
            fit = self.measure(self.cycle)
            if fit is not None:
                entry = {"cycle": self.cycle + 1, "after_the_run": True}
                self._fold(fit, entry)
                entry.update(theta_N=self.theta, estimate_N=self.estimate, estimate_sd_N=math.sqrt(self.variance),
                             correction_peak_N=self.applied_peak, state="learning")
                self.history.append(entry)
        self.finished = True
        return Learned(self.estimate, self.variance, self.measured_cycles)

    def update(self, tick: int) -> tuple[int, np.ndarray]:
        """Fold the ending cycle's fit into the estimate; returns ``(first_row, forces)``: the
        feed-forward's correction [N] of the reference rows from ``first_row`` (tick ``k + D + 1``'s,
        the first not planned yet) up to the next update's reach (the loop writes them into its rows)."""
        plan = self.plan
        entry: dict = {"cycle": self.cycle + 1}
        fit = self.measure(self.cycle)
        if fit is None:
            entry["skipped"] = f"fewer than {MIN_FRAMES} camera frames in the cycle"
        elif self.frozen is None:
            self._fold(fit, entry)
            self._watch(fit["error_rms"])
            if self.frozen is None:
                self.theta = min(max(self.estimate, -plan.max_correction), plan.max_correction)
                if self.theta != self.estimate:
                    entry["bounded"] = True
        lo = max(tick + self.lead + 1 - self.run_start, 0)
        self.cycle += 1
        self.due = self._due_tick(self.cycle)
        n = plan.bases.shape[0]
        hi = min(self.due + self.lead + 1 - self.run_start, n) if self.due >= 0 else n
        forces = plan.bases[lo:hi, 0] * self.theta
        self.applied_peak = float(np.max(np.abs(forces))) if forces.size else 0.0
        entry.update(theta_N=self.theta, estimate_sd_N=math.sqrt(self.variance),
                     correction_peak_N=self.applied_peak, state=self.frozen or "learning")
        self.history.append(entry)
        self.cameras = {}  # (a frame of this cycle still to come falls before the next one's window)
        return lo, forces

    def _watch(self, camera_rms: float) -> None:
        """Freeze (at the best cycle's correction) a learning whose camera error keeps growing."""
        if self._best is None or camera_rms < self._best[0]:
            self._best = (camera_rms, self.theta)
            self._worse = 0
            return
        if camera_rms > DIVERGED_RATIO * self._best[0]:
            self._worse += 1
            if self._worse >= 2:
                self.theta = self._best[1]
                self.frozen = (f"frozen: the camera's tip error grew to {camera_rms / self._best[0]:.1f}x "
                               "the best cycle's twice in a row; the best cycle's correction is kept")
        else:
            self._worse = 0

    def report(self) -> dict:
        """The summary's ``learning`` object (after :meth:`finish`: ``learned`` is where it ends)."""
        plan = self.plan
        return {"enabled": True, "bases": list(BASES), "gain": plan.gain, "q_filter_hz": plan.cutoff_hz,
                "max_correction_N": plan.max_correction, "theta_N": self.theta,
                "estimate_sd_N": math.sqrt(self.variance), "correction_peak_N": self.applied_peak,
                "state": self.frozen or "learning", "updates": self.history,
                "started_from": self.started_from.as_dict() if self.started_from is not None else None,
                "learned": Learned(self.estimate, self.variance, self.measured_cycles).as_dict()}
