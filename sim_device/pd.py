"""The drive's servo: setpoint interpolation, the 10 kHz PD law, the force clamp.

Law (binding; the inverse of the paper's Eq. 13 at the PD rate)
---------------------------------------------------------------
The drive keeps ``r_prev`` (the target reached at the end of the previous
tick) and ``r_new`` (the latest accepted setpoint). At PD sub-step
``j = 1 ... N`` of a tick::

    r_j  = r_prev + (r_new - r_prev) * j / N
    F_j  = kp (r_j - x1q_j) + (kd / T_pd) (r_j - r_{j-1} - x1q_j + x1q_{j-1})
    F_j  = clamp(F_j, -force_limit, +force_limit)      held over the sub-step

``x1q_j`` is the quantised encoder reading (1 um) at the start of sub-step
``j`` and ``T_pd = 1 / (N tick_rate)`` (100 us). ``r_0`` and ``x1q_0`` are the
last target and reading of the previous tick, so the law is continuous
across ticks. Without a new setpoint ``r_new = r_prev`` (the target is
held). With the power stage off the force is 0, but the encoder is still
read every sub-step, so re-enabling does not kick the derivative term.

For speed (the whole device tick has a budget of ~20 us in CPython) the PD
sub-steps and the plant integration are fused in :meth:`Servo.integrate`
with everything in local variables; it performs exactly the update of
:meth:`sim_device.plant.Plant.step` (a test checks it bit for bit).
"""

from __future__ import annotations

import math

from .plant import Plant

__all__ = ["Servo", "pd_force"]


def pd_force(kp: float, kd: float, t_pd: float, r_j: float, r_jm1: float,
             x1q_j: float, x1q_jm1: float, limit: float) -> tuple[float, bool]:
    """One evaluation of the PD law (reference form, for tests and docs).

    Returns
    -------
    (force [N], saturated)
    """
    f = kp * (r_j - x1q_j) + (kd / t_pd) * (r_j - r_jm1 - x1q_j + x1q_jm1)
    if f > limit:
        return limit, True
    if f < -limit:
        return -limit, True
    return f, False


class Servo:
    """Interpolating PD position loop + current-mode amplifier clamp.

    Parameters
    ----------
    kp : float
        Proportional gain [N/m].
    kd : float
        Derivative gain [N s/m] (continuous time; divided by ``T_pd``).
    force_limit : float
        Amplifier clamp [N].
    substeps : int
        PD sub-steps per device tick (N, default 10).
    tick_period : float
        Device tick [s].
    resolution : float
        Encoder resolution [m/count]; readings are
        ``count = floor(x1 / resolution + 0.5)`` (round to nearest).

    Attributes
    ----------
    r : float
        PD target of the current sub-step [m] (``r_1`` right after
        :meth:`command`).
    r_end : float
        Target at the end of the current tick (``r_new``) [m].
    dr : float
        Target increment per sub-step [m].
    x1q_prev : float
        Encoder reading of the previous sub-step [m].
    force : float
        Force applied over the current sub-step [N].
    count : int
        Encoder count read at the start of the tick.
    sat : bool
        The clamp acted since the flag was last taken (the drive reads and clears ``sat`` each tick).
    """

    __slots__ = ("kp", "kd", "kdT", "limit", "n", "t_pd", "res", "inv_res", "r", "r_end",
                 "dr", "x1q_prev", "x1q", "force", "force_mean", "count", "sat", "powered")

    def __init__(self, kp: float, kd: float, force_limit: float, substeps: int,
                 tick_period: float, resolution: float) -> None:
        self.kp = kp
        self.kd = kd
        self.n = int(substeps)
        self.t_pd = tick_period / self.n
        self.kdT = kd / self.t_pd
        self.limit = force_limit
        self.res = resolution
        self.inv_res = 1.0 / resolution
        self.r = self.r_end = 0.0
        self.dr = 0.0
        self.x1q_prev = self.x1q = 0.0
        self.force = 0.0
        self.force_mean = 0.0  # mean sub-step force of the last integrated tick [N]
        self.count = 0
        self.sat = False
        self.powered = False

    def reset_reading(self, plant: Plant) -> None:
        """Initialise the previous-reading memory from the plant (start-up)."""
        self.read_encoder(plant)
        self.x1q_prev = self.x1q
        self.r = self.r_end = self.x1q

    def read_encoder(self, plant: Plant) -> int:
        """Sample the encoder at the start of the tick.

        Returns
        -------
        int
            Encoder count (also kept in :attr:`count`, reading in :attr:`x1q`).
        """
        th = plant.th
        s = th if plant.small_angle else math.sin(th)
        cnt = math.floor((plant.Xc - plant.cr * s) * self.inv_res + 0.5)
        self.count = cnt
        self.x1q = cnt * self.res
        return cnt

    def command(self, r_new: float | None, powered: bool) -> float:
        """Start a tick: set the interpolation and compute the first sub-step force.

        Parameters
        ----------
        r_new : float or None
            Target to reach at the end of this tick [m]; ``None`` holds.
        powered : bool
            Power stage on (ENABLED or STOPPING).

        Returns
        -------
        float
            ``F_1`` [N], the force applied from the tick start (after clamping).
        """
        r_prev = self.r_end
        if r_new is None:
            r_new = r_prev
        dr = (r_new - r_prev) / self.n
        self.dr = dr
        self.r_end = r_new
        r1 = r_prev + dr
        self.r = r1
        x1q = self.x1q
        self.powered = powered
        if powered:
            f = self.kp * (r1 - x1q) + self.kdT * (dr - x1q + self.x1q_prev)
            lim = self.limit
            if f > lim:
                f = lim
                self.sat = True
            elif f < -lim:
                f = -lim
                self.sat = True
        else:
            f = 0.0
        self.x1q_prev = x1q
        self.force = f
        return f

    def hold_at(self, position: float) -> None:
        """Make ``position`` the current target (ENABLE: no jump) [m]."""
        self.r = self.r_end = position

    def integrate(self, plant: Plant) -> None:
        """Run the tick's N PD sub-steps and the plant (fused fast path).

        Sub-step 1 uses the force from :meth:`command`; sub-steps 2 ... N read
        the encoder, advance the interpolated target and apply the PD law.
        """
        p11, p12, p21, p22, q1, q2, e1, e2 = plant.coef
        xc_v, xc_f, vc_f = plant.xc_v, plant.xc_f, plant.vc_f
        b_F, a_th, a_om = plant.b_F, plant.a_th, plant.a_om
        kk, bb, cr, m2r, J, mu = plant.k, plant.b, plant.cr, plant.m2r, plant.J, plant.mu
        small = plant.small_angle
        nsub = plant.substeps
        Xc, Vc, th, om, gp = plant.Xc, plant.Vc, plant.th, plant.om, plant.g_prev
        kp, kdT, lim = self.kp, self.kdT, self.limit
        res, inv_res = self.res, self.inv_res
        r, dr, x1q_prev, f = self.r, self.dr, self.x1q_prev, self.force
        powered = self.powered
        sat = self.sat
        sin, cos, floor = math.sin, math.cos, math.floor
        total = 0.0
        for j in range(self.n):
            for i in range(nsub):
                if small:
                    s = th
                    c = 1.0
                else:
                    s = sin(th)
                    c = cos(th)
                if i == 0 and j:
                    # encoder read + PD law at the start of sub-step j + 1
                    x1q = floor((Xc - cr * s) * inv_res + 0.5) * res
                    r += dr
                    if powered:
                        f = kp * (r - x1q) + kdT * (dr - x1q + x1q_prev)
                        if f > lim:
                            f = lim
                            sat = True
                        elif f < -lim:
                            f = -lim
                            sat = True
                    x1q_prev = x1q
                if i == 0:
                    total += f
                bf = b_F * f
                if small:
                    g = 0.0
                else:
                    g = ((-kk * th - bb * om - cr * c * (f + m2r * s * om * om))
                         / (J - mu * c * c) - (a_th * th + a_om * om + bf))
                dg = 0.0 if gp is None else g - gp
                w = bf + g
                th, om = (p11 * th + p12 * om + q1 * w + e1 * dg,
                          p21 * th + p22 * om + q2 * w + e2 * dg)
                gp = g
                Xc += xc_v * Vc + xc_f * f
                Vc += vc_f * f
        plant.Xc, plant.Vc, plant.th, plant.om, plant.g_prev = Xc, Vc, th, om, gp
        self.r, self.x1q_prev, self.force, self.sat = r, x1q_prev, f, sat
        self.force_mean = total / self.n
