"""The realistic plant's model as numbers: the profile's effects, the exact steps' matrices,
the coefficients and the fused loop's constants.

:class:`Effects` turns a profile into numbers (an effect turned off is
neutral); :func:`flex_coefficients` computes from them and the pendulum's
parameters every constant :class:`sim_device.flexplant.FlexPlant` needs —
the matrix exponentials of its sliding and held steps among them
(:func:`balanced_expm`: the states span ten decades) — once, when the plant
is built; :func:`loop_constants` lays them out for the fused servo loop
(:meth:`sim_device.flexservo.FlexServo.integrate`). The model and its
integration are described in :mod:`sim_device.flexplant`.

Units are SI throughout: m, kg, s, rad, N.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .plant import PlantParams, expm
from .profile import Profile, RealisticParams

__all__ = ["Effects", "FlexCoefficients", "balanced_expm", "flex_coefficients", "loop_constants"]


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
