"""Tick-indexed references for the control law: the paper's and a model-based one.

The paper references the whole state to the tip trajectory,
``X_d = [x_d, x_d, ẋ_d, ẋ_d]``, with no feed-forward ("the desired trajectory
is designed for a rigid system"); its tracking error is then mostly the lag
the beam needs to bend.  The *model-based* reference is the state and force
for which the pendulum model's tip follows ``x_d`` exactly (flatness):

With ``μ = a e + c d`` the transfer functions of Eq. 4 are
``x2/F = N2(s)/D(s)``, ``x1/F = N1(s)/D(s)`` with
``N2 = e s² − b μ s − k μ``, ``N1 = d s² − b μ s − k μ`` and
``D = s² (s² − (a + c)(b s + k))``.  A flat output ``y`` with
``N2(s) y = x_d`` (a stable filter: its poles are the tip zeros) gives::

    x2_d = x_d,                 ẋ2_d = ẋ_d
    x1_d = x_d + (d − e) ÿ,     ẋ1_d = ẋ_d + (d − e) y⁽³⁾
    F_d  = y⁽⁴⁾ − (a + c)(b y⁽³⁾ + k ÿ)

where ``ÿ, y⁽³⁾, y⁽⁴⁾`` follow from the filter equation and ``x_d, ẋ_d, ẍ_d``.
The filter state ``(y, ẏ)`` is propagated exactly (matrix exponential, a
first-order hold on ``x_d`` at 20 points per tick) by :class:`FlatFilter`,
which keeps its state at every tick so that the reference can be continued
along another trajectory (the controlled stop).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from rasidctl.config import PlantParams
from rasidctl.errors import DesignError
from rasidctl.method.model import coefficients
from rasidctl.method.trajectory import Trajectory

MODES = ("paper", "model")


@dataclass(frozen=True)
class Reference:
    """Per-tick reference state ``X_d`` (n×4) and feed-forward force (n,) [N].

    Index ``k`` is the tick since the start of the trajectory; beyond the
    end the last value holds. ``tip_accel`` is the trajectory's ``ẍ_d`` at
    each tick [m/s²]; ``flat`` the reference's continuation, from which it
    can be continued along another tip trajectory from any tick (the
    controlled stop, :mod:`rasidctl.runtime.controlled_stop`): the model reference's
    :class:`FlatFilter`, or for the references of the laws that act through
    the drive's PD alone :class:`rasidctl.method.pd_reference.OnTimeContinuation`
    (the same ``continued`` / ``row`` / ``advance`` interface); ``None`` for
    the paper's reference.

    ``lead`` [s]: the base reference (``x1_d``, ``ẋ1_d``) and the force of
    row ``k`` are those of ``t_k + lead`` while the tip reference
    (``x2_d``, ``ẋ2_d``, ``tip_accel``: what the tip is scored against) is
    that of ``t_k`` (:mod:`rasidctl.method.pd_reference`); 0 for the paper's and the
    model reference.
    """

    t: np.ndarray
    state: np.ndarray
    force: np.ndarray
    mode: str
    tip_accel: np.ndarray | None = None
    flat: "FlatFilter | None" = None
    lead: float = 0.0

    def __len__(self) -> int:
        return len(self.t)

    def at(self, k: int) -> tuple[tuple, float]:
        """``(X_d(k) as a 4-tuple, F_d(k))``."""
        k = min(max(int(k), 0), len(self.t) - 1)
        row = self.state[k]
        return (float(row[0]), float(row[1]), float(row[2]), float(row[3])), float(self.force[k])

    def rows(self) -> list:
        """All ``(X_d, F_d)`` pairs as plain floats (for the hot loop)."""
        return [(tuple(map(float, row)), float(f)) for row, f in zip(self.state, self.force)]


class FlatFilter:
    """The model reference's flat-output filter ``e ÿ + β ẏ + κ y = x_d``, tick by tick.

    :func:`plan_reference` runs it along the trajectory and keeps its state
    ``(y, ẏ)`` at every tick (:attr:`states`), so a copy started at tick ``k``
    (:meth:`continued`) can carry the reference along another tip trajectory
    with the same arithmetic: continuous in every state and in the force.

    Parameters
    ----------
    plant : PlantParams
    rate_hz : float
        Tick rate [Hz]; the filter is sampled with a first-order hold on
        ``x_d`` at :attr:`SUBSTEPS` points per tick.
    """

    #: Hold points per tick (``x_d`` is a cubic in each segment: the hold error is O(h²) of a 50 µs step).
    SUBSTEPS = 20

    def __init__(self, plant: PlantParams, rate_hz: float) -> None:
        co = coefficients(plant)
        mu = co.a * co.e + co.c * co.d
        self.e, self.beta, self.kappa = co.e, -plant.b * mu, -plant.k * mu
        self.d_minus_e = co.d - co.e
        self.ac, self.b, self.k = co.a + co.c, plant.b, plant.k
        self.rate_hz = float(rate_hz)
        e, beta, kappa = self.e, self.beta, self.kappa
        h = 1.0 / (rate_hz * self.SUBSTEPS)
        block = np.zeros((4, 4))
        block[:2, :2] = np.array([[0.0, 1.0], [-kappa / e, -beta / e]]) * h
        block[1, 2] = h / e
        block[2, 3] = 1.0
        expm = scipy.linalg.expm(block)
        phi, gamma1, gamma2 = expm[:2, :2], expm[:2, 2], expm[:2, 3]
        # plain floats: the same IEEE arithmetic as numpy scalars, and no numpy types downstream
        (self.p00, self.p01), (self.p10, self.p11) = phi.tolist()
        self.g00, self.g01 = (gamma1 - gamma2).tolist()
        self.g10, self.g11 = gamma2.tolist()
        self.y0 = self.y1 = 0.0
        self.states: list | None = None

    def start_at_rest(self, x_d: float) -> None:
        """The filter at rest for a tip at rest at ``x_d``."""
        self.y0, self.y1 = x_d / self.kappa, 0.0

    def continued(self, tick: int) -> "FlatFilter":
        """A copy in the state it had at tick ``tick`` of the planned trajectory."""
        copy = object.__new__(FlatFilter)
        copy.__dict__.update(self.__dict__)
        copy.states = None
        states = self.states
        copy.y0, copy.y1 = states[min(max(tick, 0), len(states) - 1)]
        return copy

    def row(self, x_d: float, v_d: float, a_d: float) -> tuple[tuple, float]:
        """``(X_d, F_d)`` of the tick whose tip reference is ``(x_d, ẋ_d, ẍ_d)``::

            x2_d = x_d,  ẋ2_d = ẋ_d,  x1_d = x_d + (d − e) ÿ,  ẋ1_d = ẋ_d + (d − e) y⁽³⁾,
            F_d = y⁽⁴⁾ − (a + c)(b y⁽³⁾ + k ÿ)
        """
        e, beta, kappa = self.e, self.beta, self.kappa
        y0, y1 = self.y0, self.y1
        y2 = (x_d - beta * y1 - kappa * y0) / e
        y3 = (v_d - beta * y2 - kappa * y1) / e
        y4 = (a_d - beta * y3 - kappa * y2) / e
        return ((x_d + self.d_minus_e * y2, x_d, v_d + self.d_minus_e * y3, v_d),
                y4 - self.ac * (self.b * y3 + self.k * y2))

    def advance(self, fine) -> None:
        """Carry ``(y, ẏ)`` over one tick; ``fine`` holds ``x_d`` at the tick's
        :attr:`SUBSTEPS` + 1 hold points (its start and end included). Fewer
        points carry it over that many hold steps (:meth:`row_ahead`)."""
        p00, p01, p10, p11 = self.p00, self.p01, self.p10, self.p11
        g00, g01, g10, g11 = self.g00, self.g01, self.g10, self.g11
        y0, y1 = self.y0, self.y1
        for j in range(len(fine) - 1):
            xa, xb = fine[j], fine[j + 1]
            y0, y1 = (
                p00 * y0 + p01 * y1 + g00 * xa + g10 * xb,
                p10 * y0 + p11 * y1 + g01 * xa + g11 * xb,
            )
        self.y0, self.y1 = y0, y1

    def row_ahead(self, fine, x_d: float, v_d: float, a_d: float) -> tuple[tuple, float]:
        """The row of the time ``len(fine) − 1`` hold steps ahead, where the tip
        reference is ``(x_d, ẋ_d, ẍ_d)``: the filter carried there on the hold
        points ``fine`` (the first at the filter's present), its state unchanged."""
        y0, y1 = self.y0, self.y1
        self.advance(fine)
        row = self.row(x_d, v_d, a_d)
        self.y0, self.y1 = y0, y1
        return row


def plan_reference(trajectory: Trajectory, rate_hz: float, plant: PlantParams, mode: str = "paper") -> Reference:
    """Sample ``trajectory`` at ``rate_hz`` as a reference of the given ``mode``."""
    t, x_d, v_d, a_d = trajectory.sampled(rate_hz)
    if mode == "paper":
        state = np.column_stack([x_d, x_d, v_d, v_d])
        return Reference(t, state, np.zeros_like(t), mode, tip_accel=a_d)
    if mode != "model":
        raise ValueError(f"unknown reference mode {mode!r}; expected one of {', '.join(MODES)}")
    co = coefficients(plant)
    mu = co.a * co.e + co.c * co.d
    e, beta, kappa = co.e, -plant.b * mu, -plant.k * mu
    if not (e > 0.0 and kappa > 0.0 and beta >= 0.0) and not (e < 0.0 and kappa < 0.0 and beta <= 0.0):
        # the y-filter's poles are the tip zeros: unstable (non-minimum phase)
        # or singular (e = 0), its response to x_d grows without bound
        raise DesignError("the model-based reference needs minimum-phase tip zeros (I > m2 r (L - r)), "
                          "which this plant has not; use control.reference: paper")
    flat = FlatFilter(plant, rate_hz)
    substeps = flat.SUBSTEPS
    h = 1.0 / (rate_hz * substeps)
    fine = trajectory.sample(np.arange(t.size * substeps + 1) * h)[0].tolist()
    flat.start_at_rest(x_d[0])
    states = flat.states = []
    state = np.empty((t.size, 4))
    force = np.empty(t.size)
    x_list, v_list, a_list = x_d.tolist(), v_d.tolist(), a_d.tolist()
    for k in range(t.size):
        states.append((flat.y0, flat.y1))
        state[k], force[k] = flat.row(x_list[k], v_list[k], a_list[k])
        base = k * substeps
        flat.advance(fine[base:base + substeps + 1])
    if not (np.all(np.isfinite(state)) and np.all(np.isfinite(force))):
        raise DesignError("the model-based reference overflows for this plant; use control.reference: paper")
    return Reference(t, state, force, mode, tip_accel=a_d, flat=flat)
