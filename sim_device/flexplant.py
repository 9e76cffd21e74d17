"""The realistic plant: the pendulum plus a second beam mode, the accelerometer's
low-pass, stick-slip friction, cogging and the amplifier's force constant.

Model
-----
Generalised coordinates: the base ``x1``, the beam angle ``theta`` (the
paper's pendulum, :mod:`sim_device.plant`) and ``q``, the tip displacement of
a second flexible mode. With the base held the mode obeys
``q'' + 2 zeta w q' + w^2 q = -p x1''`` (``p`` its tip participation); its
modal mass at the tip coordinate is ``m_q = m_eff / p^2`` (``m_eff`` its
effective mass), its coupling to the base ``c2 = m_q p = m_eff / p``. Added to
the Lagrangian of :mod:`sim_device.plant` (``T += c2 x1' q' + 1/2 m_q q'^2``,
``V += 1/2 m_q w^2 q^2``, damping ``2 zeta w m_q q'``; the mode is orthogonal
to the first, so no ``theta``-``q`` term)::

    M x1''      + m2 r c theta'' + c2 q'' = F_base + m2 r s theta'^2
    m2 r c x1'' + J theta''               = -k theta - b theta'
    c2 x1''                   + m_q q''   = -m_q (w^2 q + 2 zeta w q')

    tip x2 = x1 + L sin(theta) + q,   accelerometer: x2'' (then its low-pass)

``F_base = k_f F_cmd + F_cog(x1) + F_fric``: the amplifier's force (``k_f``
times the PD's clamped command), the cogging ripple
``A sin(2 pi x1 / pitch + phase)`` and the friction.

Integration
-----------
As in :mod:`sim_device.plant`, ``P = M x1' + m2 r c theta' + c2 q'`` obeys
``P' = F_base`` exactly, so the centre-of-mass coordinate
``Xc = x1 + (m2 r / M) s + (c2 / M) q`` is advanced exactly under a force held
over the step. Eliminating ``x1''`` leaves ``(theta, q)`` with a 2 x 2 mass
matrix; its linearisation (``c = 1``, ``s = theta``) and the accelerometer's
second-order low-pass ``y'' = wf^2 (x2'' - y) - 2 zf wf y'`` form one linear
system in ``z = (theta, theta', q, q', y, y')`` driven by ``F_base`` and the
pendulum's nonlinear residual ``g`` (the same residual as
:mod:`sim_device.plant`, entering as a generalised force ``D0 g`` on theta,
AB2-extrapolated): it is advanced with its exact matrix exponential. What
the linear system leaves out is ``O(theta^2)`` times the (small) coupling of
the two modes and the centripetal part of ``x2''`` in the filter's input
(below 1e-4 m/s^2 at the beam's deflections, a tenth of an ADC count).

Forces the drive does not command are physical functions of the state; they
are held over each step at their value for the step's midpoint, extrapolated
(``x1 + v1 h/2`` for the cogging, ``v1 + (v1 - v1_prev)/2`` for the viscous
term): second order, like the rest.

Friction (``friction`` effect) is Coulomb + viscous with stiction
(Karnopp-style stick-slip). Sliding, it is ``-F_c sgn(v1) - b_v v1``. At
every step start where the base velocity has changed sign since the last
step (or while stuck) the force that holding the base would need,
``F_ext = F_drive + m2 r s theta'^2 - m2 r c theta''_s - c2 q''_s`` (the
beam's and the mode's accelerations with the base held), decides: if
``|F_ext| <= F_s`` the base sticks -- its velocity is set to zero (an error
below one step's velocity change, < 0.1 mm/s) and the beam and the mode
swing on the held base, which is exactly linear (``J theta'' = -k theta -
b theta'``) and advanced with its own exact exponential; else it slides, and
a stuck base breaks away with ``-F_c sgn(F_ext)``. Transitions are thus
located to within one step (100 us).

Units are SI throughout: m, kg, s, rad, N.
"""

from __future__ import annotations

import math

from .flexmodel import Effects, flex_coefficients, loop_constants
from .plant import PlantParams

__all__ = ["FlexPlant"]


class FlexPlant:
    """The true plant of a non-ideal profile (see the module docstring).

    Parameters
    ----------
    params : PlantParams
        The pendulum's true parameters.
    effects : Effects
        The profile's effects as numbers.
    h : float
        Length of one PD sub-step [s].
    substeps : int, optional
        Integration steps per sub-step.
    small_angle : bool, optional
        Linearised pendulum (no residual).
    x1, theta : float, optional
        Initial base position [m] and beam angle [rad] (at rest).

    Attributes
    ----------
    coef : FlexCoefficients
        Its constants.
    Xc, Vc : float
        Generalised centre-of-mass coordinate [m] and ``P / M`` [m/s].
    th, om, q, qd, y, yd : float
        Beam angle [rad] and rate [rad/s], mode-2 tip displacement [m] and
        velocity [m/s], accelerometer filter output [m/s^2] and its rate.
    stuck : bool
        The base is held by stiction (then its position is :attr:`x1s`).
    v1p : float
        Base velocity at the previous step start [m/s] (crossing detection,
        midpoint extrapolation).
    g_prev : float or None
        Pendulum residual of the previous step (AB2 history).
    """

    def __init__(self, params: PlantParams, effects: Effects, h: float, substeps: int = 1,
                 small_angle: bool = False, x1: float = 0.0, theta: float = 0.0) -> None:
        self.params = params
        self.effects = effects
        self.h = h
        self.substeps = int(substeps)
        self.hs = h / self.substeps
        self.small_angle = bool(small_angle)
        self.coef = flex_coefficients(params, effects, self.hs)
        self.loop_constants = loop_constants(self.coef, effects, self.hs, self.substeps)
        self.set_state(x1, theta)

    # -- state ---------------------------------------------------------------

    def kinetics(self) -> tuple:
        """What a step changes: ``(Xc, Vc, g_prev, th, om, q, qd, y, yd, stuck, x1s, v1p)``
        (the fused loop's locals; :meth:`set_kinetics` takes them back)."""
        return (self.Xc, self.Vc, self.g_prev, self.th, self.om, self.q, self.qd, self.y, self.yd,
                self.stuck, self.x1s, self.v1p)

    def set_kinetics(self, Xc, Vc, g_prev, th, om, q, qd, y, yd, stuck, x1s, v1p) -> None:
        """The state :meth:`kinetics` gave, advanced."""
        self.Xc, self.Vc, self.g_prev = Xc, Vc, g_prev
        self.th, self.om, self.q, self.qd, self.y, self.yd = th, om, q, qd, y, yd
        self.stuck, self.x1s, self.v1p = stuck, x1s, v1p

    def set_state(self, x1: float, theta: float, v1: float = 0.0, omega: float = 0.0,
                  q: float = 0.0, qd: float = 0.0) -> None:
        """Set the physical state [m, rad, m/s, rad/s, m, m/s]; the filter starts at
        the true tip acceleration of an unforced instant (0 at rest); clears the
        history. A base at rest with friction on starts stuck."""
        cf = self.coef
        s, c = self._sc(theta)
        self.th, self.om, self.q, self.qd = theta, omega, q, qd
        self.Xc = x1 + cf.cr * s + cf.cq * q
        self.Vc = v1 + cf.cr * c * omega + cf.cq * qd
        self.y = self.yd = 0.0
        self.g_prev = None
        self.v1p = v1
        self.stuck = self.effects.friction and v1 == 0.0
        self.x1s = x1

    def _sc(self, th: float) -> tuple[float, float]:
        if self.small_angle:
            return th, 1.0
        return math.sin(th), math.cos(th)

    def base(self) -> tuple[float, float]:
        """True base position and velocity ``(x1, v1)`` [m, m/s]."""
        cf = self.coef
        if self.stuck:
            return self.x1s, 0.0
        s, c = self._sc(self.th)
        return (self.Xc - cf.cr * s - cf.cq * self.q,
                self.Vc - cf.cr * c * self.om - cf.cq * self.qd)

    def state(self) -> tuple[float, float, float, float, float]:
        """True ``(x1, x2, v1, v2, theta)`` [m, m, m/s, m/s, rad]; ``x2`` includes the mode."""
        cf = self.coef
        x1, v1 = self.base()
        s, c = self._sc(self.th)
        L = cf.L
        return x1, x1 + L * s + self.q, v1, v1 + L * c * self.om + self.qd, self.th

    def momentum(self) -> float:
        """Generalised momentum ``M x1' + m2 r c theta' + c2 q'`` [kg m/s]."""
        cf = self.coef
        x1, v1 = self.base()
        c = self._sc(self.th)[1]
        return cf.M * v1 + cf.m2r * c * self.om + cf.c2 * self.qd

    # -- forces ----------------------------------------------------------------

    def drive_force(self, f_cmd: float, x1: float, v1: float) -> float:
        """Amplifier force plus cogging over a step starting at ``(x1, v1)`` [N]."""
        e = self.effects
        f = e.kf * f_cmd
        if e.cog_amp:
            f += e.cog_amp * math.sin(e.cog_wavenumber * (x1 + 0.5 * self.hs * v1) + e.cog_phase)
        return f

    def holding_force(self, f_drive: float, th: float, om: float, q: float, qd: float,
                      s: float, c: float) -> float:
        """``F_ext``: the force the track must supply to hold the base still [N]
        (the friction force of a stuck base is ``-F_ext``), at the state given."""
        cf = self.coef
        thdd = (-cf.k * th - cf.b * om) / cf.J
        qdd = -cf.w2sq * q - cf.zw * qd
        return f_drive + cf.m2r * (s * om * om - c * thdd) - cf.c2 * qdd

    def friction(self, f_drive: float, th: float, om: float, q: float, qd: float,
                 s: float, c: float, v1: float, v1p: float, stuck: bool) -> tuple[float, bool]:
        """Friction over the step starting at the state given and whether the base
        is held over it (the stick-slip law of the module docstring).

        Returns
        -------
        (friction force [N], stuck)
        """
        e = self.effects
        if stuck or v1 * v1p < 0.0:
            fext = self.holding_force(f_drive, th, om, q, qd, s, c)
            if abs(fext) <= e.fs:
                return -fext, True
            if stuck:
                return (-e.fc if fext > 0.0 else e.fc), False
        v1m = v1 + 0.5 * (v1 - v1p)
        if v1 > 0.0:
            return -e.fc - e.bv * v1m, False
        if v1 < 0.0:
            return e.fc - e.bv * v1m, False
        return 0.0, False

    def residual(self, th: float, om: float, force: float, s: float, c: float) -> tuple[float, float]:
        """The pendulum's nonlinear residual ``g`` (as :meth:`sim_device.plant.Plant.residual`)
        and the part of the tip acceleration the linear system leaves out,
        ``(L - cr)((c - 1) theta'' - s theta'^2)`` (both 0 with ``small_angle``)."""
        cf = self.coef
        if self.small_angle:
            return 0.0, 0.0
        thn = ((-cf.k * th - cf.b * om - cf.cr * c * (force + cf.m2r * s * om * om))
               / (cf.J - cf.mu * c * c))
        g = thn - (cf.a_th * th + cf.a_om * om + cf.b_F * force)
        return g, cf.la * ((c - 1.0) * thn - s * om * om)

    def step(self, f_cmd: float) -> None:
        """Advance one integration step (``h / substeps``) under the command ``f_cmd`` [N].

        The readable form of the update the fused servo loop
        (:meth:`sim_device.flexservo.FlexServo.integrate`) performs inline; a
        test keeps the two bit-identical.
        """
        cf = self.coef
        e = self.effects
        th, om, q, qd, y, yd = self.th, self.om, self.q, self.qd, self.y, self.yd
        s, c = self._sc(th)
        x1, v1 = self.base()
        fd = self.drive_force(f_cmd, x1, v1)
        ffr, held = (self.friction(fd, th, om, q, qd, s, c, v1, self.v1p, self.stuck)
                     if e.friction else (0.0, False))
        if held:
            if not self.stuck:
                self.stuck = True
                self.x1s = x1
            P = cf.held
            if self.small_angle:
                da = 0.0
            else:
                da = cf.L * ((c - 1.0) * ((-cf.k * th - cf.b * om) / cf.J) - s * om * om)
            self.th = P[0][0] * th + P[0][1] * om
            self.om = P[1][0] * th + P[1][1] * om
            self.q = P[2][2] * q + P[2][3] * qd
            self.qd = P[3][2] * q + P[3][3] * qd
            self.y = (P[4][0] * th + P[4][1] * om + P[4][2] * q + P[4][3] * qd
                      + P[4][4] * y + P[4][5] * yd + P[4][6] * da)
            self.yd = (P[5][0] * th + P[5][1] * om + P[5][2] * q + P[5][3] * qd
                       + P[5][4] * y + P[5][5] * yd + P[5][6] * da)
            self.g_prev = None
            self.v1p = 0.0
            s2, c2_ = self._sc(self.th)
            self.Xc = self.x1s + cf.cr * s2 + cf.cq * self.q
            self.Vc = cf.cr * c2_ * self.om + cf.cq * self.qd
            return
        if self.stuck:   # breakaway: the base starts from rest at x1s
            self.stuck = False
            self.Xc = self.x1s + cf.cr * s + cf.cq * q
            self.Vc = cf.cr * c * om + cf.cq * qd
        ft = fd + ffr
        g, da = self.residual(th, om, ft, s, c)
        gp = self.g_prev
        dg = 0.0 if gp is None else g - gp
        P = cf.slip      # columns: Phi 0-5, F 6, g 7, a 8, g slope 9
        self.th = P[0][0] * th + P[0][1] * om + P[0][2] * q + P[0][3] * qd + P[0][6] * ft + P[0][7] * g + P[0][9] * dg
        self.om = P[1][0] * th + P[1][1] * om + P[1][2] * q + P[1][3] * qd + P[1][6] * ft + P[1][7] * g + P[1][9] * dg
        self.q = P[2][0] * th + P[2][1] * om + P[2][2] * q + P[2][3] * qd + P[2][6] * ft + P[2][7] * g + P[2][9] * dg
        self.qd = P[3][0] * th + P[3][1] * om + P[3][2] * q + P[3][3] * qd + P[3][6] * ft + P[3][7] * g + P[3][9] * dg
        self.y = (P[4][0] * th + P[4][1] * om + P[4][2] * q + P[4][3] * qd + P[4][4] * y
                  + P[4][5] * yd + P[4][6] * ft + P[4][7] * g + P[4][8] * da + P[4][9] * dg)
        self.yd = (P[5][0] * th + P[5][1] * om + P[5][2] * q + P[5][3] * qd + P[5][4] * y
                   + P[5][5] * yd + P[5][6] * ft + P[5][7] * g + P[5][8] * da + P[5][9] * dg)
        self.g_prev = g
        self.v1p = v1
        self.Xc += cf.xc_v * self.Vc + cf.xc_f * ft
        self.Vc += cf.vc_f * ft

    def sample(self, f_cmd: float) -> tuple[float, float, float, float, float]:
        """Tip acceleration (the accelerometer's input -- or its filter's output)
        and the true state, at a step start under the command ``f_cmd`` [N].

        Returns
        -------
        (a, x1, x2, v1, v2) : [m/s^2, m, m, m/s, m/s]
            ``a`` is the filter output ``y`` with ``accel-filter``, else the
            true ``x2''`` over the coming step (nonlinear, exact).
        """
        cf = self.coef
        th, om = self.th, self.om
        s, c = self._sc(th)
        L = cf.L
        x1, v1 = self.base()
        x2 = x1 + L * s + self.q
        v2 = v1 + L * c * om + self.qd
        if self.effects.filt:
            return self.y, x1, x2, v1, v2
        fd = self.drive_force(f_cmd, x1, v1)
        ffr, held = (self.friction(fd, th, om, self.q, self.qd, s, c, v1, self.v1p, self.stuck)
                     if self.effects.friction else (0.0, False))
        om2 = om * om
        if held:
            thdd = (-cf.k * th - cf.b * om) / cf.J
            qdd = -cf.w2sq * self.q - cf.zw * self.qd
            return L * (c * thdd - s * om2) + qdd, x1, x2, v1, v2
        fb = fd + ffr + cf.m2r * s * om2
        M, m2r, c2 = cf.M, cf.m2r, cf.c2
        # the 2 x 2 system in (theta'', q'') after eliminating x1''
        a11 = cf.J - cf.mu * c * c
        a12 = -m2r * c * c2 / M
        a22 = cf.m_q - c2 * c2 / M
        r1 = -cf.k * th - cf.b * om - m2r * c * fb / M
        r2 = -cf.m_q * (cf.w2sq * self.q + cf.zw * self.qd) - c2 * fb / M
        det = a11 * a22 - a12 * a12
        thdd = (a22 * r1 - a12 * r2) / det
        qdd = (a11 * r2 - a12 * r1) / det
        a1 = (fb - m2r * c * thdd - c2 * qdd) / M
        return a1 + L * (c * thdd - s * om2) + qdd, x1, x2, v1, v2
