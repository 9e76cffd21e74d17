"""The drive's servo on the realistic plant: the PD law of :mod:`sim_device.pd`,
unchanged, fused with :class:`sim_device.flexplant.FlexPlant`'s update.

The PD reads the encoder of the true base position (``x1`` now also carries
the second mode's reaction and sticks with the friction), computes the
command exactly as :class:`sim_device.pd.Servo` does, and the amplifier
applies ``k_f`` times it; cogging and friction add on the base. The
arithmetic of one integration step is that of
:meth:`sim_device.flexplant.FlexPlant.step`, inlined with local variables
for speed (a test keeps the two bit-identical).
"""

from __future__ import annotations

import math

from .flexplant import FlexPlant
from .pd import Servo

__all__ = ["FlexServo"]


class FlexServo(Servo):
    """:class:`sim_device.pd.Servo` driving a :class:`~sim_device.flexplant.FlexPlant`."""

    __slots__ = ()

    def read_encoder(self, plant: FlexPlant) -> int:
        """Sample the encoder at the start of the tick (round to nearest)."""
        cnt = math.floor(plant.base()[0] * self.inv_res + 0.5)
        self.count = cnt
        self.x1q = cnt * self.res
        return cnt

    def integrate(self, plant: FlexPlant) -> None:
        """Run the tick's N PD sub-steps and the plant: the PD law of :meth:`Servo.command`
        at each sub-step, and each integration step fused in local variables while the base
        slides; a step where it may stick (friction on and the base stuck, or its velocity
        reversed) and every step of a ``small_angle`` plant are :meth:`FlexPlant.step`'s."""
        if plant.small_angle:
            self._integrate_stepwise(plant)
            return
        (s00, s01, s02, s03, s0f, s0g, s0d, s10, s11, s12, s13, s1f, s1g, s1d,
         s20, s21, s22, s23, s2f, s2g, s2d, s30, s31, s32, s33, s3f, s3g, s3d,
         s40, s41, s42, s43, s44, s45, s4f, s4g, s4a, s4d, s50, s51, s52, s53, s54, s55, s5f, s5g, s5a, s5d,
         la, kk, bb, cr, m2r, J, mu, a_th, a_om, b_F, cq, xc_v, xc_f, vc_f,
         kf, camp, ckw, cph, half_h, fric, fc, bv, m2, filt, f2, nsub) = plant.loop_constants
        Xc, Vc, gp, th, om, q, qd, y, yd, stuck, x1s, v1p = plant.kinetics()
        kp, kdT, lim, res, inv_res, powered = self.kp, self.kdT, self.limit, self.res, self.inv_res, self.powered
        r, dr, x1q_prev, f, sat = self.r, self.dr, self.x1q_prev, self.force, self.sat
        sin, cos, floor = math.sin, math.cos, math.floor
        total = 0.0
        for j in range(self.n):
            for i in range(nsub):
                s = sin(th)
                c = cos(th)
                if stuck:
                    x1, v1 = x1s, 0.0
                else:
                    x1 = Xc - cr * s - cq * q
                    v1 = Vc - cr * c * om - cq * qd
                if i == 0:
                    if j:  # encoder read + PD law at the start of sub-step j + 1
                        x1q = floor(x1 * inv_res + 0.5) * res
                        r += dr
                        if powered:
                            f = kp * (r - x1q) + kdT * (dr - x1q + x1q_prev)
                            if f > lim:
                                f, sat = lim, True
                            elif f < -lim:
                                f, sat = -lim, True
                        x1q_prev = x1q
                    total += f
                if fric and (stuck or v1 * v1p < 0.0):  # it may stick: the readable step
                    plant.set_kinetics(Xc, Vc, gp, th, om, q, qd, y, yd, stuck, x1s, v1p)
                    plant.step(f)
                    Xc, Vc, gp, th, om, q, qd, y, yd, stuck, x1s, v1p = plant.kinetics()
                    continue
                fd = kf * f
                if camp:
                    fd += camp * sin(ckw * (x1 + half_h * v1) + cph)
                ffr = 0.0
                if fric and v1 != 0.0:  # sliding
                    ffr = (-fc if v1 > 0.0 else fc) - bv * (v1 + 0.5 * (v1 - v1p))
                ft = fd + ffr
                thn = (-kk * th - bb * om - cr * c * (ft + m2r * s * om * om)) / (J - mu * c * c)
                g = thn - (a_th * th + a_om * om + b_F * ft)
                dg = 0.0 if gp is None else g - gp
                if filt:  # (one pole: y' stays 0)
                    da = la * ((c - 1.0) * thn - s * om * om)
                    y_next = (s40 * th + s41 * om + s42 * q + s43 * qd + s44 * y
                              + s45 * yd + s4f * ft + s4g * g + s4a * da + s4d * dg)
                    if f2:
                        yd = (s50 * th + s51 * om + s52 * q + s53 * qd + s54 * y
                              + s55 * yd + s5f * ft + s5g * g + s5a * da + s5d * dg)
                    y = y_next
                th_next = s00 * th + s01 * om + s02 * q + s03 * qd + s0f * ft + s0g * g + s0d * dg
                om_next = s10 * th + s11 * om + s12 * q + s13 * qd + s1f * ft + s1g * g + s1d * dg
                if m2:
                    q, qd = (s20 * th + s21 * om + s22 * q + s23 * qd + s2f * ft + s2g * g + s2d * dg,
                             s30 * th + s31 * om + s32 * q + s33 * qd + s3f * ft + s3g * g + s3d * dg)
                th, om = th_next, om_next
                gp = g
                v1p = v1
                Xc += xc_v * Vc + xc_f * ft
                Vc += vc_f * ft
        plant.set_kinetics(Xc, Vc, gp, th, om, q, qd, y, yd, stuck, x1s, v1p)
        self.r, self.x1q_prev, self.force, self.sat = r, x1q_prev, f, sat
        self.force_mean = total / self.n

    def _integrate_stepwise(self, plant: FlexPlant) -> None:
        """The same tick with every integration step :meth:`FlexPlant.step`'s."""
        r, dr, x1q_prev, f, sat = self.r, self.dr, self.x1q_prev, self.force, self.sat
        total = 0.0
        for j in range(self.n):
            if j:
                x1q = math.floor(plant.base()[0] * self.inv_res + 0.5) * self.res
                r += dr
                if self.powered:
                    f = self.kp * (r - x1q) + self.kdT * (dr - x1q + x1q_prev)
                    if f > self.limit:
                        f, sat = self.limit, True
                    elif f < -self.limit:
                        f, sat = -self.limit, True
                x1q_prev = x1q
            total += f
            for _ in range(plant.substeps):
                plant.step(f)
        self.r, self.x1q_prev, self.force, self.sat = r, x1q_prev, f, sat
        self.force_mean = total / self.n
