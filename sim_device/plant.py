"""The emulator's own plant: base mass + pendulum beam (paper Eq. 1-3).

Model
-----
A base of mass ``m1`` slides on the track at ``x1`` under the motor force
``F``. A beam pivots on the base (angle ``theta``); its mass ``m2`` sits at
``r`` from the pivot with moment of inertia ``I`` about its own centre of
mass; the tip is at ``L``. A torsional spring ``k`` and damper ``b`` act at
the joint. The beam bends in the horizontal plane, so there is no gravity
term. Along the track::

    x_cg = x1 + r sin(theta)          x2 (tip) = x1 + L sin(theta)

Lagrange equations (T = 1/2 m1 x1'^2 + 1/2 m2 |v_cg|^2 + 1/2 I theta'^2,
V = 1/2 k theta^2, generalised forces F on x1 and -b theta' on theta), with
M = m1 + m2, J = I + m2 r^2, s = sin(theta), c = cos(theta)::

    M x1''       + m2 r c theta'' = F + m2 r s theta'^2
    m2 r c x1''  + J theta''      = -k theta - b theta'

Integration
-----------
The equations separate exactly in the centre-of-mass coordinate
``Xc = x1 + (m2 r / M) sin(theta)``: ``M Xc'' = F`` (the only external
along-track force is F), and eliminating ``x1''`` leaves one pendulum
equation::

    theta'' = [-k theta - b theta' - (m2 r c / M)(F + m2 r s theta'^2)]
              / (J - mu c^2),                      mu = (m2 r)^2 / M

The drive's force is piecewise constant (held over each PD sub-step), so

* ``Xc`` is advanced exactly (double integrator under constant force);
* ``theta`` is split into its linearisation (``theta'' = a_th theta +
  a_om theta' + b_F F``) plus a small nonlinear residual ``g`` (of order
  theta^2 relative); the linear part is advanced with its exact matrix
  exponential (zero-order hold in F), the residual with the second-order
  exponential Adams-Bashforth rule (``g`` extrapolated linearly from the
  previous step).

With ``small_angle=True`` the residual is zero, ``sin`` becomes ``theta``,
``cos`` becomes 1 and the plant is exactly the paper's Eq. 4 under ZOH.
Measured integration error against a fine RK4 reference: see
docs/emulator.md (picometres at realistic amplitudes).

Units are SI throughout: m, kg, s, rad, N.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

__all__ = ["PlantParams", "Plant", "TABLE1", "expm", "zoh_coefficients"]


@dataclass(frozen=True)
class PlantParams:
    """True physical parameters of the emulated machine (default: Table 1).

    Attributes
    ----------
    m1 : float
        Base mass [kg].
    m2 : float
        Beam + tip mass [kg].
    L : float
        Pivot to tip (the point the camera and accelerometer see) [m].
    r : float
        Pivot to the beam's centre of mass [m].
    I : float
        Moment of inertia of the beam about its centre of mass [kg m^2].
    k : float
        Torsional stiffness of the joint [N m/rad].
    b : float
        Torsional damping of the joint [N m s/rad].
    """

    m1: float = 8.0
    m2: float = 2.55
    L: float = 0.526
    r: float = 0.377
    I: float = 0.4367  # noqa: E741 - the paper's name
    k: float = 32199.0
    b: float = 9.8863

    @classmethod
    def names(cls) -> tuple[str, ...]:
        """Parameter names, in declaration order."""
        return tuple(f.name for f in fields(cls))


TABLE1 = PlantParams()
"""Paper Table 1 (the emulator's default true plant)."""


# ---------------------------------------------------------------------------
# small dense linear algebra in plain floats (4x4 at most; no numpy needed)
# ---------------------------------------------------------------------------

def _matmul(a: list[list[float]], b: list[list[float]]) -> list[list[float]]:
    n, m, p = len(a), len(b), len(b[0])
    return [[sum(a[i][t] * b[t][j] for t in range(m)) for j in range(p)] for i in range(n)]


def expm(a: list[list[float]], terms: int = 24) -> list[list[float]]:
    """Matrix exponential by scaling and squaring with a Taylor series.

    Parameters
    ----------
    a : list of list of float
        Square matrix (small; the emulator uses 4 x 4).
    terms : int, optional
        Taylor terms after scaling to norm <= 0.5 (24 is far below 1e-16).

    Returns
    -------
    list of list of float
    """
    n = len(a)
    norm = max(sum(abs(x) for x in row) for row in a)
    squarings = max(0, math.ceil(math.log2(norm / 0.5))) if norm > 0.5 else 0
    scale = 2.0 ** -squarings
    s = [[x * scale for x in row] for row in a]
    result = [[float(i == j) for j in range(n)] for i in range(n)]
    term = [row[:] for row in result]
    for t in range(1, terms + 1):
        term = _matmul(term, s)
        term = [[x / t for x in row] for row in term]
        result = [[result[i][j] + term[i][j] for j in range(n)] for i in range(n)]
    for _ in range(squarings):
        result = _matmul(result, result)
    return result


def zoh_coefficients(a_th: float, a_om: float, h: float) -> tuple[float, ...]:
    """Exact step of ``theta'' = a_th theta + a_om theta' + w(t)`` over ``h``.

    ``w`` is an acceleration input that varies linearly over the step,
    ``w(t0 + tau h) = w0 + tau w1`` (tau in [0, 1]).

    Returns
    -------
    tuple of float
        ``(p11, p12, p21, p22, q1, q2, e1, e2)`` with::

            theta' = p11 theta + p12 omega + q1 w0 + e1 w1
            omega' = p21 theta + p22 omega + q2 w0 + e2 w1
    """
    aug = [[0.0, h, 0.0, 0.0],
           [a_th * h, a_om * h, h, 0.0],
           [0.0, 0.0, 0.0, 1.0],
           [0.0, 0.0, 0.0, 0.0]]
    e = expm(aug)
    return (e[0][0], e[0][1], e[1][0], e[1][1], e[0][2], e[1][2], e[0][3], e[1][3])


class Plant:
    """The true plant, integrated at the drive's PD rate (or finer).

    Parameters
    ----------
    params : PlantParams
        True parameters.
    h : float
        Length of one :meth:`step` [s] (the PD sub-step, 100 us by default).
    substeps : int, optional
        Integration steps per :meth:`step` (default 1; the linear part is
        exact at any step, only the nonlinear residual sees the step size).
    small_angle : bool, optional
        Use the linearised pendulum (exactly Eq. 4 under ZOH) instead of the
        nonlinear one.
    x1, theta, v1, omega : float, optional
        Initial state [m, rad, m/s, rad/s].

    Attributes
    ----------
    Xc, Vc : float
        Centre-of-mass position along the track [m] and its velocity [m/s].
    th, om : float
        Beam angle [rad] and angular rate [rad/s].
    g_prev : float
        Nonlinear residual at the previous integration step [rad/s^2]
        (history of the Adams-Bashforth rule).
    """

    __slots__ = ("params", "h", "substeps", "small_angle", "M", "cr", "m2r", "J", "mu",
                 "D0", "a_th", "a_om", "b_F", "L", "k", "b", "coef", "hs",
                 "xc_v", "xc_f", "vc_f", "Xc", "Vc", "th", "om", "g_prev")

    def __init__(self, params: PlantParams, h: float, substeps: int = 1,
                 small_angle: bool = False, x1: float = 0.0, theta: float = 0.0,
                 v1: float = 0.0, omega: float = 0.0) -> None:
        p = params
        self.params = p
        self.h = h
        self.substeps = int(substeps)
        self.small_angle = bool(small_angle)
        self.M = p.m1 + p.m2
        self.m2r = p.m2 * p.r
        self.cr = self.m2r / self.M
        self.J = p.I + p.m2 * p.r ** 2
        self.mu = self.m2r * self.cr
        self.D0 = self.J - self.mu
        self.a_th = -p.k / self.D0
        self.a_om = -p.b / self.D0
        self.b_F = -self.cr / self.D0
        self.L = p.L
        self.k = p.k
        self.b = p.b
        hs = h / self.substeps
        self.hs = hs
        self.coef = zoh_coefficients(self.a_th, self.a_om, hs)
        self.xc_v = hs
        self.xc_f = hs * hs / (2.0 * self.M)
        self.vc_f = hs / self.M
        self.set_state(x1, theta, v1, omega)

    # -- state -------------------------------------------------------------

    def _sc(self, th: float) -> tuple[float, float]:
        if self.small_angle:
            return th, 1.0
        return math.sin(th), math.cos(th)

    def set_state(self, x1: float, theta: float, v1: float, omega: float) -> None:
        """Set the physical state [m, rad, m/s, rad/s]; clears the history."""
        s, c = self._sc(theta)
        self.Xc = x1 + self.cr * s
        self.Vc = v1 + self.cr * c * omega
        self.th = theta
        self.om = omega
        self.g_prev = None

    def state(self) -> tuple[float, float, float, float, float]:
        """True ``(x1, x2, v1, v2, theta)`` [m, m, m/s, m/s, rad] now."""
        s, c = self._sc(self.th)
        x1 = self.Xc - self.cr * s
        v1 = self.Vc - self.cr * c * self.om
        return x1, x1 + self.L * s, v1, v1 + self.L * c * self.om, self.th

    @property
    def x1(self) -> float:
        """True base position [m]."""
        return self.Xc - self.cr * self._sc(self.th)[0]

    @property
    def x2(self) -> float:
        """True tip position along the track [m]."""
        s = self._sc(self.th)[0]
        return self.Xc - self.cr * s + self.L * s

    def momentum(self) -> float:
        """Total along-track momentum ``M x1' + m2 r cos(theta) theta'`` [kg m/s]."""
        x1, x2, v1, v2, th = self.state()
        c = self._sc(th)[1]
        return self.M * v1 + self.m2r * c * self.om

    def energy(self) -> float:
        """Kinetic + spring energy [J] (F and b do work on it)."""
        s, c = self._sc(self.th)
        d = self.J - self.mu * c * c if not self.small_angle else self.D0
        return (0.5 * self.M * self.Vc ** 2 + 0.5 * d * self.om ** 2
                + 0.5 * self.k * self.th ** 2)

    # -- dynamics ----------------------------------------------------------

    def residual(self, th: float, om: float, force: float, s: float, c: float) -> float:
        """Nonlinear part ``g`` of theta'' (0 with ``small_angle``) [rad/s^2]."""
        if self.small_angle:
            return 0.0
        n = -self.k * th - self.b * om - self.cr * c * (force + self.m2r * s * om * om)
        lin = self.a_th * th + self.a_om * om + self.b_F * force
        return n / (self.J - self.mu * c * c) - lin

    def accelerations(self, force: float) -> tuple[float, float, float]:
        """``(x1'', theta'', x2'')`` now under ``force`` [m/s^2, rad/s^2, m/s^2].

        ``x2''`` is the tip's along-track acceleration (what the accelerometer
        measures, before noise and range).
        """
        th, om = self.th, self.om
        s, c = self._sc(th)
        if self.small_angle:
            thdd = self.a_th * th + self.a_om * om + self.b_F * force
            a1 = (force - self.m2r * thdd) / self.M
            return a1, thdd, a1 + self.L * thdd
        thdd = ((-self.k * th - self.b * om - self.cr * c * (force + self.m2r * s * om * om))
                / (self.J - self.mu * c * c))
        a1 = (force + self.m2r * s * om * om - self.m2r * c * thdd) / self.M
        return a1, thdd, a1 + self.L * (c * thdd - s * om * om)

    def sample(self, force: float) -> tuple[float, float, float, float, float]:
        """Tip acceleration and true state in one pass (the drive's per-tick call).

        Returns
        -------
        (x2'', x1, x2, v1, v2) : [m/s^2, m, m, m/s, m/s]
            ``x2''`` as in :meth:`accelerations`, the rest as in :meth:`state`.
        """
        th, om = self.th, self.om
        cr, m2r = self.cr, self.m2r
        if self.small_angle:
            thdd = self.a_th * th + self.a_om * om + self.b_F * force
            a1 = (force - m2r * thdd) / self.M
            x1 = self.Xc - cr * th
            v1 = self.Vc - cr * om
            L = self.L
            return a1 + L * thdd, x1, x1 + L * th, v1, v1 + L * om
        s = math.sin(th)
        c = math.cos(th)
        om2 = om * om
        thdd = ((-self.k * th - self.b * om - cr * c * (force + m2r * s * om2))
                / (self.J - self.mu * c * c))
        a1 = (force + m2r * s * om2 - m2r * c * thdd) / self.M
        L = self.L
        x1 = self.Xc - cr * s
        v1 = self.Vc - cr * c * om
        return a1 + L * (c * thdd - s * om2), x1, x1 + L * s, v1, v1 + L * c * om

    def step(self, force: float) -> None:
        """Advance by ``h`` with ``force`` held constant [N].

        The readable form of the update the drive's fused servo loop
        (:meth:`sim_device.pd.Servo.integrate`) performs inline; a test keeps
        the two identical.
        """
        p11, p12, p21, p22, q1, q2, e1, e2 = self.coef
        bf = self.b_F * force
        for _ in range(self.substeps):
            th, om = self.th, self.om
            s, c = self._sc(th)
            g = self.residual(th, om, force, s, c)
            gp = self.g_prev
            dg = 0.0 if gp is None else g - gp
            w = bf + g
            self.th = p11 * th + p12 * om + q1 * w + e1 * dg
            self.om = p21 * th + p22 * om + q2 * w + e2 * dg
            self.g_prev = g
            self.Xc += self.xc_v * self.Vc + self.xc_f * force
            self.Vc += self.vc_f * force

    # -- analysis ----------------------------------------------------------

    def linearised(self) -> tuple[list[list[float]], list[float]]:
        """Linearisation at rest in the paper's states ``[x1, x2, x1', x2']``.

        Obtained from this class's own equations of motion by central
        differences of :meth:`accelerations` (the small-angle relation
        ``x2 = x1 + L theta`` maps the coordinates), so it checks the
        derivation rather than restating Eq. 4.

        Returns
        -------
        A : 4 x 4 list, B : list of 4
        """
        eps = 1e-7
        L = self.L

        def acc(x1, x2, v1, v2, force):
            th = (x2 - x1) / L
            om = (v2 - v1) / L
            saved = (self.th, self.om)
            self.th, self.om = th, om
            a1, _, a2 = self.accelerations(force)
            self.th, self.om = saved
            return a1, a2

        base = [0.0, 0.0, 0.0, 0.0]
        a = [[0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0], [0.0] * 4, [0.0] * 4]
        for j in range(4):
            up = base[:]
            dn = base[:]
            up[j] += eps
            dn[j] -= eps
            ap = acc(*up, 0.0)
            am = acc(*dn, 0.0)
            a[2][j] = (ap[0] - am[0]) / (2 * eps)
            a[3][j] = (ap[1] - am[1]) / (2 * eps)
        f = 1.0
        bp = acc(0.0, 0.0, 0.0, 0.0, f)
        return a, [0.0, 0.0, bp[0] / f, bp[1] / f]
