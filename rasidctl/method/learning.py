"""Learning across the cycles of a repeated move: a feed-forward correction (issue 27, §4).

A wrong model leaves a tip error that repeats from cycle to cycle (the
quasi-static bending lag of a wrong tip mass or stiffness: with the tip
+15.8 % heavier than the model, 97 % of the tip error's energy repeats,
docs/learning.md). Iterative learning control (ILC) removes what repeats:
the force of the next cycle is corrected by what the last cycle's error
says. The correction here is spanned by a few **basis functions** of the
reference, as wafer stages tune their feed-forward (Van der Meulen, Tousain
& Bosgra 2008; Bolder & Oomen 2015): the tip reference's velocity,
acceleration and jerk, each low-passed without phase at ``q_filter_hz``
(:data:`BASES`), so that the correction is

.. math::  F_{\\mathrm{corr}}(k) = \\sum_j θ_j \\, ψ_j(k) \\quad [\\mathrm{N}],
           \\qquad \\max_k |ψ_j(k)| = 1 .

Few parameters are what the sensors can tell apart: the camera (30 Hz,
45 µm) sees a 7 µm error only when hundreds of its frames are pooled, and
a fit of three numbers pools a whole cycle's frames and the accelerometer's
samples.

**The update.** ``R_j`` is the tip's response to ``ψ_j`` with the loop
closed (the law, the estimator, the loop delay and its prediction, the
drive's PD: the stand-in of :func:`rasidctl.sim.responses.learning_plan`,
on the configured plant), in position and in acceleration. After cycle
``c`` the measured errors (the camera's ``x_d − x̂_2^{cam}`` at its capture
ticks; the accelerometer's ``ẍ_d − a`` low-passed at ``q_filter_hz`` and
taken every ``⌈f_s / (4 q)⌉`` ticks, with a bias of its own) are fitted,
weighted by each channel's residual RMS (two passes, as ``identify`` does):

.. math::  δ_c = \\arg\\min_δ \\sum_i \\left(\\frac{e_c(i) − R(i) δ}{σ}\\right)^2, \\qquad
           θ_{c+1} = θ_c + γ δ_c ,

with ``γ`` = ``gain``, and ``θ_{c+1}`` scaled down if its force would exceed
``max_correction_N`` anywhere in the next cycle. With the true closed-loop
responses ``R*`` the parameter error follows
``θ_{c+1} − θ* = (I − γ R⁺ R*)(θ_c − θ*)`` plus the fit's noise, so the
learning converges when the spectral radius ``ρ(I − γ R⁺ R*) < 1``:
:func:`convergence_radius` computes it for plants the model is not
(docs/learning.md measures it over Table 3's ranges). A cycle whose fit has
too few samples leaves ``θ`` as it was; a cycle whose camera error grew to
more than :data:`DIVERGED_RATIO` × the best cycle's (twice in a row)
returns to the best cycle's ``θ`` and freezes the learning (a warning).

The correction is added to the reference rows' feed-forward of the ticks
still to come (never to a tick already planned: it is written ``D + 1``
ticks ahead), between the cycles' moves: the update falls in the rest at
the end of each cycle, after the camera's frames of the cycle can have
arrived. Each run learns from zero; the correction is the run's own.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rasidctl.errors import InputError

#: The correction's basis functions: derivatives of the tip reference (zero-phase low-passed).
#: One, the acceleration: a wrong tip mass or stiffness is a wrong force per unit of acceleration
#: (and bending lag), and one number is what a cycle's noisy measurements can fit; with velocity
#: and jerk too the fit took more noise than error (measured, docs/learning.md).
BASES = ("acceleration",)
#: The accelerometer's nuisance columns of a cycle's fit: its bias [m/s²]. (Its lag cannot be
#: one: at the correction's frequencies ``a(t − τ) ≈ a(t) − τ ȧ`` is collinear with the responses,
#: and 0.16 ms of it outweighs the whole signal; ``drive.accel_lag``, identified, is used instead.)
ACCEL_NUISANCE = ("bias",)
#: A cycle's camera error RMS above this × the best cycle's, twice in a row, freezes the learning.
DIVERGED_RATIO = 4.0
#: Fewest samples (camera frames + accelerometer samples) a cycle's fit needs.
MIN_SAMPLES = 12
#: Ridge of the fit, relative to each column's own diagonal of the normal matrix (keeps a
#: basis the cycle does not excite from taking noise; scale-free).
RIDGE = 1e-6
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
    """The bases ``ψ_j`` (n × :data:`BASES`) of a tip reference velocity [m/s] per tick:
    velocity, acceleration and jerk, low-passed at ``cutoff_hz``, each scaled to a peak of 1
    (a column of zeros for a reference that does not move)."""
    v = np.asarray(tip_velocity, dtype=float)
    a = np.gradient(v) * rate_hz
    j = np.gradient(a) * rate_hz
    columns = {"velocity": v, "acceleration": a, "jerk": j}
    raw = lowpass(np.column_stack([columns[name] for name in BASES]), cutoff_hz, rate_hz)
    peak = np.max(np.abs(raw), axis=0)
    return raw / np.where(peak > 0.0, peak, 1.0)


def decimation(rate_hz: float, cutoff_hz: float) -> int:
    """Ticks between the accelerometer samples a fit takes: about four per period of the cutoff."""
    return max(1, math.ceil(rate_hz / (4.0 * cutoff_hz)))


@dataclass(frozen=True)
class LearningPlan:
    """What a run's learning needs, made before it connects (:func:`rasidctl.sim.responses.learning_plan`).

    Attributes
    ----------
    bases : ndarray (n, p)
        ``ψ_j`` over the run's reference rows [N per unit of ``θ_j``].
    tip : ndarray (n,)
        The tip reference ``x_d`` of each row, relative to the start [m].
    tip_accel : ndarray (n,)
        Its acceleration as the accelerometer would read it, ``ẍ_d(t − τ)`` with ``τ`` =
        ``drive.accel_lag`` [m/s²].
    response_tip, response_accel : ndarray (m, p)
        The stand-in's tip position [m] and low-passed acceleration [m/s²] per unit ``θ_j``,
        over its two cycles.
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
    camera_sigma : float
        The camera's standard deviation the first pass weighs by [m].
    accel_sigma : float
        The accelerometer's [m/s²].
    """

    bases: np.ndarray
    tip: np.ndarray
    tip_accel: np.ndarray
    response_tip: np.ndarray
    response_accel: np.ndarray
    template_starts: tuple
    cycle_starts: tuple
    update_before: int
    camera_lag: int
    gain: float
    cutoff_hz: float
    max_correction: float
    rate_hz: float
    camera_sigma: float
    accel_sigma: float

    @property
    def cycles(self) -> int:
        return len(self.cycle_starts)


def check_learnable(law: str, cycle_starts, dwell_ticks: int, update_before: int) -> None:
    """Refuse a learning the run cannot do: a law without a force feed-forward, or a rest
    between the cycles too short for the update (``InputError``, exit 2)."""
    from rasidctl.config.schema import LEARNING_LAWS

    if law not in LEARNING_LAWS:
        raise InputError(f"control.learning.enabled: the law {law!r} has no force feed-forward to correct; "
                         f"learning works with {', '.join(LEARNING_LAWS)}")
    if len(cycle_starts) > 1 and dwell_ticks <= update_before:
        raise InputError(f"control.learning.enabled: the rest at the end of a cycle ({dwell_ticks} ticks) must be "
                         f"longer than the {update_before} ticks the update needs (the camera's delay twice, "
                         "the loop's lead); give the move a longer dwell")


def convergence_radius(responses: np.ndarray, true_responses: np.ndarray, gain: float) -> float:
    """``ρ(I − γ R⁺ R*)``: below 1, the learning converges on the plant whose responses are
    ``true_responses`` though it fits with ``responses`` (the same rows, stacked channels
    weighed alike)."""
    pinv = np.linalg.pinv(responses)
    step = np.eye(responses.shape[1]) - gain * pinv @ true_responses
    return float(np.max(np.abs(np.linalg.eigvals(step))))


class CycleLearner:
    """The learning of one run: the measured errors of each cycle in, the corrected feed-forward out.

    The loop hands it every fused sample's acceleration and every camera frame (by
    the loop's tick), asks :attr:`due` each tick, and at that tick calls
    :meth:`update`, which returns the rows to rewrite.

    Parameters
    ----------
    plan : LearningPlan
    run_start : int
        The loop tick of the reference's first row.
    lead : int
        The loop's lead ``D`` [ticks]: the rows of ticks up to ``k + D`` are planned at tick ``k``.
    """

    __slots__ = ("plan", "run_start", "lead", "theta", "due", "cycle", "accel", "cameras", "x0", "history", "frozen",
                 "_best", "_worse", "applied_peak")

    def __init__(self, plan: LearningPlan, run_start: int, lead: int) -> None:
        self.plan = plan
        self.run_start = int(run_start)
        self.lead = int(lead)
        p = plan.bases.shape[1]
        self.theta = np.zeros(p)
        n = plan.bases.shape[0]
        self.accel = np.full(n, np.nan)  # the fused acceleration of each row's tick [m/s²]
        self.cameras: list = []  # (row, tip [m]) of the current cycle's frames
        self.cycle = 0
        self.x0 = 0.0
        self.history: list = []  # one dict per cycle fitted
        self.frozen: str | None = None
        self._best: tuple | None = None  # (camera rms, theta)
        self._worse = 0
        self.applied_peak = 0.0
        self.due = self._due_tick(0)

    def _due_tick(self, cycle: int) -> int:
        """The loop tick of cycle ``cycle``'s update (never, for the last cycle)."""
        starts = self.plan.cycle_starts
        if cycle + 1 >= len(starts):
            return -1
        return self.run_start + starts[cycle + 1] - self.plan.update_before

    def start(self, x0: float) -> None:
        """The run starts at base position ``x0`` [m] (the camera reports machine coordinates)."""
        self.x0 = float(x0)

    # ---------------------------------------------------------------- inputs

    def fused(self, tick: int, accel: float) -> None:
        """A fused sample's acceleration [m/s²] (NaN: rejected) at loop tick ``tick``."""
        row = tick - self.run_start
        if 0 <= row < self.accel.size:
            self.accel[row] = accel

    def camera(self, capture_tick: int, tip: float) -> None:
        """A camera frame's tip [m, machine coordinates] captured at loop tick ``capture_tick``."""
        row = capture_tick - self.run_start
        if 0 <= row < self.accel.size:
            self.cameras.append((row, tip))

    # ---------------------------------------------------------------- update

    def _window(self, cycle: int) -> tuple[int, int]:
        """The rows cycle ``cycle`` is fitted over: from its first to what the update can have seen."""
        starts = self.plan.cycle_starts
        end = starts[cycle + 1] if cycle + 1 < len(starts) else self.accel.size
        return starts[cycle], end - self.plan.update_before - self.plan.camera_lag

    def _template(self, cycle: int, rows: np.ndarray) -> np.ndarray:
        plan = self.plan
        first = plan.template_starts[min(cycle, 1)]
        return np.clip(rows - plan.cycle_starts[cycle] + first, 0, plan.response_tip.shape[0] - 1)

    def _regression(self, cycle: int) -> tuple | None:
        """The cycle's errors and responses, per channel: ``(y_cam, X_cam, y_acc, X_acc)``."""
        plan = self.plan
        lo, hi = self._window(cycle)
        cams = [(row, tip) for row, tip in self.cameras if lo <= row < hi]
        rows = np.array([row for row, _ in cams], dtype=int)
        y_cam = np.array([plan.tip[row] + self.x0 - tip for row, tip in cams])
        x_cam = plan.response_tip[self._template(cycle, rows)] if rows.size else np.zeros((0, self.theta.size))
        accel = self.accel[lo:hi]
        good = np.isfinite(accel)
        y_acc = np.zeros(0)
        x_acc = np.zeros((0, self.theta.size + len(ACCEL_NUISANCE)))
        step = decimation(plan.rate_hz, plan.cutoff_hz)
        if good.sum() > 4 * step:
            idx = np.arange(lo, hi)
            filled = np.interp(idx, idx[good], accel[good])  # a rejected sample: its neighbours'
            error = lowpass(plan.tip_accel[lo:hi] - filled, plan.cutoff_hz, plan.rate_hz)
            take = np.arange(0, hi - lo, step)
            y_acc = error[take]
            # with the accelerometer's own bias (its lag is drive.accel_lag's, in the plan)
            x_acc = np.column_stack((plan.response_accel[self._template(cycle, idx[take])], np.ones(take.size)))
        if y_cam.size + y_acc.size < MIN_SAMPLES:
            return None
        return y_cam, x_cam, y_acc, x_acc

    @staticmethod
    def _solve(y_cam, x_cam, y_acc, x_acc, s_cam: float, s_acc: float) -> np.ndarray:
        """The weighted least squares of one cycle; ``x_acc`` carries the accelerometer's
        nuisance columns last (:data:`ACCEL_NUISANCE`), which the camera's rows do not have."""
        p = x_cam.shape[1]
        extra = x_acc.shape[1] - p
        top = np.hstack((x_cam, np.zeros((x_cam.shape[0], extra)))) / s_cam
        a = np.vstack((top, x_acc / s_acc))
        y = np.concatenate((y_cam / s_cam, y_acc / s_acc))
        if not y_acc.size:
            a = a[:, :p]
        normal = a.T @ a
        ridge = RIDGE * np.maximum(np.diag(normal), 1e-300)  # each column's own scale
        solution = np.linalg.solve(normal + np.diag(ridge), a.T @ y)
        return np.concatenate((solution, np.zeros(p + extra - solution.size)))

    def update(self, tick: int) -> tuple[int, np.ndarray]:
        """Fit the cycle that is ending and take ``γ δ``; returns ``(first_row, forces)``: the
        feed-forward's correction [N] of the reference rows from ``first_row`` (tick ``k + D + 1``'s,
        the first not yet planned) up to the next update's reach (the loop writes them into its
        reference rows)."""
        plan = self.plan
        cycle = self.cycle
        fitted = self._regression(cycle)
        entry = {"cycle": cycle + 1, "camera_frames": 0, "accel_samples": 0}
        if fitted is not None and self.frozen is None:
            y_cam, x_cam, y_acc, x_acc = fitted
            s_cam, s_acc = plan.camera_sigma, plan.accel_sigma
            p = self.theta.size
            delta = self._solve(y_cam, x_cam, y_acc, x_acc, s_cam, s_acc)
            # second pass: each channel weighed by its own residual RMS
            if y_cam.size > 2:
                s_cam = max(float(np.sqrt(np.mean((y_cam - x_cam @ delta[:p]) ** 2))), 1e-9)
            if y_acc.size > 2:
                s_acc = max(float(np.sqrt(np.mean((y_acc - x_acc @ delta) ** 2))), 1e-9)
            delta = self._solve(y_cam, x_cam, y_acc, x_acc, s_cam, s_acc)
            camera_rms = float(np.sqrt(np.mean(y_cam ** 2))) if y_cam.size else math.nan
            entry.update(camera_frames=int(y_cam.size), accel_samples=int(y_acc.size),
                         camera_error_rms_um=1e6 * camera_rms, camera_sigma_um=1e6 * s_cam,
                         accel_sigma_m_s2=s_acc)
            self._watch(camera_rms)
            if self.frozen is None:
                self.theta = self.theta + plan.gain * delta[:p]
                entry.update(theta_step_N=[float(v) for v in plan.gain * delta[:p]])
            entry.update(accel_bias_m_s2=float(delta[p]))
        elif fitted is None:
            entry["skipped"] = "too few samples in the cycle"
        lo = max(tick + self.lead + 1 - self.run_start, 0)
        self.cycle += 1
        self.due = self._due_tick(self.cycle)
        hi = min(self.due + self.lead + 1 - self.run_start, plan.bases.shape[0]) if self.due >= 0 \
            else plan.bases.shape[0]
        forces = plan.bases[lo:hi] @ self.theta
        peak = float(np.max(np.abs(forces))) if forces.size else 0.0
        if peak > plan.max_correction:  # the bound: the whole correction scaled down, its shape kept
            scale = plan.max_correction / peak
            self.theta = self.theta * scale
            forces = forces * scale
            peak = plan.max_correction
            entry["bounded"] = True
        self.applied_peak = peak
        entry.update(theta_N=[float(v) for v in self.theta], correction_peak_N=peak,
                     state=self.frozen or "learning")
        self.history.append(entry)
        self.cameras = []  # (a frame of this cycle still to come falls before the next one's window)
        return lo, forces

    def _watch(self, camera_rms: float) -> None:
        """Freeze (at the best cycle's ``θ``) a learning whose camera error keeps growing."""
        if not math.isfinite(camera_rms):
            return
        if self._best is None or camera_rms < self._best[0]:
            self._best = (camera_rms, self.theta.copy())
            self._worse = 0
            return
        if camera_rms > DIVERGED_RATIO * self._best[0]:
            self._worse += 1
            if self._worse >= 2:
                self.theta = self._best[1].copy()
                self.frozen = (f"frozen: the camera's tip error grew to {camera_rms / self._best[0]:.1f}x "
                               "the best cycle's twice in a row; the best cycle's correction is kept")
        else:
            self._worse = 0

    def report(self) -> dict:
        """The summary's ``learning`` object."""
        return {"enabled": True, "bases": list(BASES), "gain": self.plan.gain,
                "q_filter_hz": self.plan.cutoff_hz, "max_correction_N": self.plan.max_correction,
                "theta_N": [float(v) for v in self.theta], "correction_peak_N": self.applied_peak,
                "state": self.frozen or "learning", "updates": self.history}
