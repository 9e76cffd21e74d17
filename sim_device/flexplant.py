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
from dataclasses import dataclass

from .plant import PlantParams, expm
from .profile import Profile, RealisticParams

__all__ = ["Effects", "FlexPlant", "balanced_expm"]


@dataclass(frozen=True)
class Effects:
    """The effects of a profile as numbers (an effect turned off is neutral).

    Attributes
    ----------
    kf : float
        Force constant (1 when off).
    cog_amp, cog_wavenumber, cog_phase : float
        Cogging amplitude [N], ``2 pi / pitch`` [rad/m], phase [rad] (0 amplitude when off).
    friction : bool
        Stick-slip friction on.
    fc, fs, bv : float
        Coulomb [N], static [N], viscous [N s/m] friction.
    mode2 : bool
        Second mode on.
    w2, zeta2, p2, meff2 : float
        Its frequency [rad/s], damping ratio, tip participation, effective mass [kg].
    filt : bool
        Accelerometer low-pass on.
    wf, zf : float
        Its corner (order 1) or natural (order 2) frequency [rad/s] and damping ratio
        (order 2 only).
    forder : {1, 2}
        Its order.
    bias : float
        Accelerometer bias [m/s^2] (0 when off).
    camera_jitter_ticks : int
        Half-width of the camera delay's jitter [ticks] (0 when off).
    """

    kf: float = 1.0
    cog_amp: float = 0.0
    cog_wavenumber: float = 0.0
    cog_phase: float = 0.0
    friction: bool = False
    fc: float = 0.0
    fs: float = 0.0
    bv: float = 0.0
    mode2: bool = False
    w2: float = 2 * math.pi * 300.0
    zeta2: float = 0.01
    p2: float = -0.2
    meff2: float = 0.3
    filt: bool = False
    wf: float = 2 * math.pi * 1000.0
    zf: float = 0.7071
    forder: int = 1
    bias: float = 0.0
    camera_jitter_ticks: int = 0

    @classmethod
    def from_profile(cls, profile: Profile, r: RealisticParams | None, tick_rate: int) -> "Effects":
        """The numbers ``profile`` turns on, from the ``realistic:`` values ``r``."""
        if r is None or profile.ideal:
            return cls()
        on = profile.has
        kw: dict = {}
        if on("force-constant"):
            kw["kf"] = r.force_constant
        if on("cogging"):
            kw.update(cog_amp=r.cogging_amplitude, cog_wavenumber=2 * math.pi / r.cogging_pitch,
                      cog_phase=r.cogging_phase)
        if on("friction"):
            kw.update(friction=r.friction_static > 0 or r.friction_viscous > 0,
                      fc=r.friction_coulomb, fs=r.friction_static, bv=r.friction_viscous)
        if on("mode2"):
            kw.update(mode2=True, w2=2 * math.pi * r.mode2_frequency, zeta2=r.mode2_damping,
                      p2=r.mode2_participation, meff2=r.mode2_effective_mass)
        kw.update(wf=2 * math.pi * r.accel_bandwidth, zf=r.accel_damping,
                  forder=r.accel_filter_order)
        if on("accel-filter"):
            kw["filt"] = True
        if on("accel-bias"):
            kw["bias"] = r.accel_bias
        if on("camera-jitter"):
            kw["camera_jitter_ticks"] = int(round(r.camera_jitter * tick_rate))
        return cls(**kw)

    def moves_the_plant(self) -> bool:
        """Anything beyond the sensors (the plant needs :class:`FlexPlant`)."""
        return (self.kf != 1.0 or self.cog_amp != 0.0 or self.friction or self.mode2
                or self.filt)


def balanced_expm(a: list[list[float]]) -> list[list[float]]:
    """``expm(a)`` computed on a diagonally balanced copy (Parlett-Reinsch).

    The realistic plant's matrices mix states of very different scales (a
    milliradian angle drives a filter in m/s^2): entries span ten decades, and
    scaling-and-squaring on the raw matrix loses digits. With ``D`` a
    diagonal of powers of two (exact in floating point) chosen so that each
    state's row and column have similar norms, ``expm(a) = D expm(D^-1 a D) D^-1``.
    """
    n = len(a)
    d = [1.0] * n
    m = [row[:] for row in a]
    for _ in range(64):
        done = True
        for i in range(n):
            c = sum(abs(m[j][i]) for j in range(n) if j != i)
            r = sum(abs(m[i][j]) for j in range(n) if j != i)
            if c == 0.0 or r == 0.0:
                continue
            f = 1.0
            while c < r / 2.0:
                c *= 2.0
                r /= 2.0
                f *= 2.0
            while c >= r * 2.0:
                c /= 2.0
                r *= 2.0
                f /= 2.0
            if f != 1.0:
                done = False
                d[i] *= f
                for j in range(n):
                    m[i][j] /= f
                    m[j][i] *= f
        if done:
            break
    e = expm(m)
    return [[e[i][j] * d[i] / d[j] for j in range(n)] for i in range(n)]


def _filter_rows(e: "Effects", a2_row: list[float]) -> tuple[tuple, tuple]:
    """Rows of the accelerometer's low-pass in ``(theta, theta', q, q', y, y')`` for an
    input ``x2'' = a2_row . (theta, theta', q, q') + u``: ``((row_y, gain_y), (row_yd,
    gain_yd))``, the gains multiplying ``u``.

    Order 1: ``y' = wf (x2'' - y)`` (``y'`` stays 0); order 2:
    ``y'' = wf^2 (x2'' - y) - 2 zf wf y'``.
    """
    wf = e.wf
    if e.forder == 1:
        return ([wf * v for v in a2_row] + [-wf, 0.0], wf), ([0.0] * 6, 0.0)
    wf2 = wf * wf
    return (([0.0, 0.0, 0.0, 0.0, 0.0, 1.0], 0.0),
            ([wf2 * v for v in a2_row] + [-wf2, -2.0 * e.zf * wf], wf2))


def _aug_exp(a: list[list[float]], cols: list[list[float]], ramp: int | None,
             h: float) -> list[list[float]]:
    """Exact step of ``z' = A z + sum_i col_i u_i(t)`` over ``h``.

    Every input is held over the step, except ``cols[ramp]``, which varies
    linearly (``u(t0 + tau h) = u0 + tau u1``). Returns the rows
    ``[Phi | col_0 ... col_m-1 | ramp slope]`` (n x (n + m + 1); without a
    ramp, n x (n + m)).
    """
    n, m = len(a), len(cols)
    size = n + m + (ramp is not None)
    aug = [[0.0] * size for _ in range(size)]
    for i in range(n):
        for j in range(n):
            aug[i][j] = a[i][j] * h
        for c, col in enumerate(cols):
            aug[i][n + c] = col[i] * h
    if ramp is not None:
        aug[n + ramp][n + m] = 1.0
    e = balanced_expm(aug)
    return [row[:size] for row in e[:n]]


@dataclass(frozen=True, slots=True)
class FlexCoefficients:
    """The realistic plant's constants, from its parameters, its effects and its step.

    Attributes
    ----------
    M, m2r, cr, J, mu, D0 : float
        ``m1 + m2`` [kg], ``m2 r`` [kg m], ``m2 r / M`` [m], ``I + m2 r^2`` [kg m^2],
        ``m2 r cr`` [kg m^2] and ``J - mu`` (the pendulum's, :mod:`sim_device.plant`).
    a_th, a_om, b_F : float
        The linearised pendulum's ``theta''`` per ``theta``, ``theta'`` and base force.
    L, k, b : float
        Beam length [m], stiffness [N m/rad], damping [N m s/rad].
    m_q, c2, cq, w2sq, zw : float
        The second mode's tip mass [kg], base coupling ``c2`` [kg], ``c2 / M``, ``w^2``
        [1/s^2] and ``2 zeta w`` [1/s] (1, 0, 0 and the defaults' when it is off).
    la : float
        ``L - cr`` [m]: the tip acceleration's share of ``theta''``.
    slip, held : tuple of tuple
        The exact step's rows while the base slides ``[Phi | F | g | a | g slope]`` and while
        it is held ``[Phi | a]`` (module docstring).
    xc_v, xc_f, vc_f : float
        ``Xc`` and ``Vc``'s exact update under a held force: ``h``, ``h^2 / 2M``, ``h / M``.
    """

    M: float
    m2r: float
    cr: float
    J: float
    mu: float
    D0: float
    a_th: float
    a_om: float
    b_F: float
    L: float
    k: float
    b: float
    m_q: float
    c2: float
    cq: float
    w2sq: float
    zw: float
    la: float
    slip: tuple
    held: tuple
    xc_v: float
    xc_f: float
    vc_f: float


def flex_coefficients(p: PlantParams, e: Effects, hs: float) -> FlexCoefficients:
    """The constants of :class:`FlexPlant` for parameters ``p``, effects ``e`` and an
    integration step ``hs`` [s]."""
    M = p.m1 + p.m2
    m2r = p.m2 * p.r
    cr = m2r / M
    J = p.I + p.m2 * p.r ** 2
    mu = m2r * cr
    D0 = J - mu
    L, k, b = p.L, p.k, p.b
    # the second mode (decoupled and at rest when off)
    m_q, c2 = (e.meff2 / e.p2 ** 2, e.meff2 / e.p2) if e.mode2 else (1.0, 0.0)
    cq = c2 / M
    w2sq = e.w2 * e.w2
    zw = 2.0 * e.zeta2 * e.w2
    kq, cqd = m_q * w2sq, m_q * zw
    kappa = m2r * c2 / M
    m_qq = m_q - c2 * c2 / M
    det = D0 * m_qq - kappa * kappa
    i00, i01, i11 = m_qq / det, kappa / det, D0 / det
    # theta'' and q'' rows in (th, om, q, qd | F, g)
    th_row = [-k * i00, -b * i00, -kq * i01, -cqd * i01]
    q_row = [-k * i01, -b * i01, -kq * i11, -cqd * i11]
    th_f, q_f = -cr * i00 - cq * i01, -cr * i01 - cq * i11
    th_g, q_g = D0 * i00, D0 * i01
    # accelerometer input: x2'' = F/M + (L - cr) theta'' + (1 - cq) q''
    la, lq = L - cr, 1.0 - cq
    a2_row = [la * th_row[i] + lq * q_row[i] for i in range(4)]
    a2_f = 1.0 / M + la * th_f + lq * q_f
    a2_g = la * th_g + lq * q_g
    fy, fyd = _filter_rows(e, a2_row)
    a = [[0.0, 1.0, 0.0, 0.0, 0.0, 0.0],
         th_row + [0.0, 0.0],
         [0.0, 0.0, 0.0, 1.0, 0.0, 0.0],
         q_row + [0.0, 0.0],
         fy[0], fyd[0]]
    bf = [0.0, th_f, 0.0, q_f, fy[1] * a2_f, fyd[1] * a2_f]
    bg = [0.0, th_g, 0.0, q_g, fy[1] * a2_g, fyd[1] * a2_g]
    # what the linear system leaves out of x2'': (L - cr)((c - 1) theta'' - s theta'^2)
    ba = [0.0, 0.0, 0.0, 0.0, fy[1], fyd[1]]
    # rows [Phi (6) | F | g | a | g slope]
    slip = tuple(tuple(r) for r in _aug_exp(a, [bf, bg, ba], 1, hs))
    # base held: the pendulum and the mode swing on a fixed pivot (exactly linear)
    fy, fyd = _filter_rows(e, [L * -k / J, L * -b / J, -w2sq, -zw])
    a_s = [[0.0, 1.0, 0.0, 0.0, 0.0, 0.0],
           [-k / J, -b / J, 0.0, 0.0, 0.0, 0.0],
           [0.0, 0.0, 0.0, 1.0, 0.0, 0.0],
           [0.0, 0.0, -w2sq, -zw, 0.0, 0.0],
           fy[0], fyd[0]]
    # rows [Phi (6) | a]; a = L((c - 1) theta'' - s theta'^2), the nonlinear part of x2''
    held = tuple(tuple(r) for r in _aug_exp(a_s, [ba], None, hs))
    return FlexCoefficients(M=M, m2r=m2r, cr=cr, J=J, mu=mu, D0=D0, a_th=-k / D0, a_om=-b / D0, b_F=-cr / D0,
                            L=L, k=k, b=b, m_q=m_q, c2=c2, cq=cq, w2sq=w2sq, zw=zw, la=la, slip=slip, held=held,
                            xc_v=hs, xc_f=hs * hs / (2.0 * M), vc_f=hs / M)


def loop_constants(cf: FlexCoefficients, e: Effects, hs: float, substeps: int) -> tuple:
    """Every constant of the fused servo loop (:meth:`sim_device.flexservo.FlexServo.integrate`),
    in the order it unpacks them: the sliding step's rows (the theta and mode rows without the
    filter's and ``a``'s columns), the coefficients, the effects, the steps per PD sub-step."""
    rows = [tuple(row[i] for i in (0, 1, 2, 3, 6, 7, 9)) for row in cf.slip[:4]] + list(cf.slip[4:])
    return (sum(rows, ()) + (cf.la, cf.k, cf.b, cf.cr, cf.m2r, cf.J, cf.mu, cf.a_th, cf.a_om, cf.b_F, cf.cq,
                             cf.xc_v, cf.xc_f, cf.vc_f)
            + (e.kf, e.cog_amp, e.cog_wavenumber, e.cog_phase, 0.5 * hs, e.friction, e.fc, e.bv, e.mode2,
               e.filt, e.forder == 2, substeps))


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
