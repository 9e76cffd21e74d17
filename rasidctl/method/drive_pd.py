"""One tick of the drive's PD loop as an exact linear map (the "lift").

The RASID drive interpolates its target linearly over the ``N`` sub-steps of
a tick and runs its PD law at the fine period ``T_f = T / N``::

    r_j = r(i−1) + (r(i) − r(i−1)) j / N
    F_j = kp (r_j − x1_j) + (kd / T_f)(r_j − r_{j−1} − x1_j + x1_{j−1})
    x ← Φ x + Γ F_j                                  (ZOH of Eq. 4 at T_f)

Without the force clamp and the encoder's quantisation this is linear in
``w = [x1, x2, ẋ1, ẋ2, x1_prev, r(i−1), r(i)]``: the state after the tick,
``z = [x, x1_prev] = M w``, and each sub-step's force, ``F = G w``. Both are
computed once here by feeding the unit vectors through the sub-steps. With
``disturbance=True`` the map takes an eighth input, a force ``d`` [N] on the
base over the whole tick that the PD does not command (friction, a load):
the plant then integrates ``F_j + d`` while ``F = G w`` stays the PD's force,
what the drive reports (``rasidctl identify`` fits friction through it). The
level-2/3 simulation of the drive (:class:`rasidctl.sim.plants.SetpointInterpolatingPD`)
and the daemon's prediction over the loop delay
(:class:`rasidctl.estimator.pd_predictor.PDPredictor`) both use this one lift.
"""

from __future__ import annotations

import numpy as np


def lifted_tick(phi: np.ndarray, gamma: np.ndarray, kp: float, kd_fine: float, substeps: int,
                disturbance: bool = False) -> tuple:
    """The exact map of one tick of the drive's PD loop (no clamp, no quantisation).

    Parameters
    ----------
    phi, gamma : ndarray, shapes (4, 4) and (4,)
        ZOH discretisation of the plant at the fine period ``T / N``.
    kp : float
        Proportional gain [N/m].
    kd_fine : float
        Derivative gain over one fine period, ``kd / T_f`` [N/m].
    substeps : int
        ``N``, PD sub-steps per tick.
    disturbance : bool
        Add the input ``d`` (an unreported force on the base, held over the tick).

    Returns
    -------
    M : ndarray, shape (5, 7), or (5, 8) with ``disturbance``
        ``[x(i+1), x1_prev(i+1)] = M [x(i), x1_prev(i), r(i−1), r(i)(, d(i))]``.
    G : ndarray, shape (N, 7), or (N, 8)
        The PD's force of each sub-step [N], ``F = G w``.
    """
    width = 8 if disturbance else 7
    columns_state, columns_force = [], []
    for i in range(width):
        w = np.zeros(width)
        w[i] = 1.0
        x, x1_prev, r_prev, r = w[:4].copy(), w[4], w[5], w[6]
        d = w[7] if disturbance else 0.0
        r_last = r_prev
        forces = np.empty(substeps)
        for j in range(1, substeps + 1):
            r_j = r_prev + (r - r_prev) * j / substeps
            force = kp * (r_j - x[0]) + kd_fine * (r_j - r_last - x[0] + x1_prev)
            forces[j - 1] = force
            r_last, x1_prev = r_j, x[0]
            x = phi @ x + gamma * (force + d) if disturbance else phi @ x + gamma * force
        columns_state.append(np.append(x, x1_prev))
        columns_force.append(forces)
    return np.array(columns_state).T, np.array(columns_force).T
