"""Which parameters of the pendulum model the sensors determine.

The experiment measures the base ``x1`` (encoder), the tip ``x2`` (camera)
and ``ẍ2`` (accelerometer), and the force ``F`` the drive commands. Write
``q = x2 − x1 = L θ`` (the tip's deflection) and ``J = I + m2 r²`` (the
beam's inertia about the joint). Eliminating the joint force ``f`` from
Eq. 1–3 (small angles) gives two equations that hold for any motion:

.. math::

   \\ddot q + \\frac{b}{J}\\dot q + \\frac{k}{J} q = −\\frac{m_2 r L}{J}\\,\\ddot x_1
   \\qquad\\text{(the beam, driven by the base)}

   F = (m_1 + m_2)\\,\\ddot x_1 + \\frac{m_2 r}{L}\\,\\ddot q
   \\qquad\\text{(the force, Eq. 1 + 2)}

(both follow from the ``A`` and ``B`` of Eq. 4: ``c + a e / d = −1 / J``,
``e / d − 1 = −m2 r L / J``). Every output is a linear function of the
motion with these five coefficients, and nothing else of the parameters
enters; so the sensors determine exactly the five **identifiable
combinations**

========  ==================  ============================================
name      value               what shows it
========  ==================  ============================================
``M``     ``m1 + m2``         the force the whole mass needs (force, encoder)
``mu``    ``m2 r / L``        the force the beam's swing adds (force, accel)
``g``     ``m2 r L / J``      how far the base's acceleration swings the tip
``w2``    ``k / J``           the clamped frequency squared (``(2π f_c)²``)
``c``     ``b / J``           its damping (``2 ζ_c ω_c``)
========  ==================  ============================================

Given the geometry ``L`` and ``r`` (a ruler measures them), the map back is
unique (:func:`parameters_from`)::

    m2 = mu L / r,  m1 = M − m2,  J = m2 r L / g,  I = J − m2 r²,
    k = w2 J,  b = c J

so ``m1, m2, I, k, b`` are all identifiable; ``L`` and ``r`` are not
(seven parameters, five combinations: :func:`jacobian_rank` finds rank 5
of 7). And one more thing is not, whatever the experiment: a force constant
``k_f`` (the amplifier delivers ``k_f F`` for a commanded ``F``) scales
``m1, m2, I, k, b`` together, since dividing Eq. 1–3 by ``k_f`` leaves
every output unchanged; the identified values are those of the force the
drive *commands*, which is the force the controller commands too — the
right model for the design (docs/identification.md §2).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from rasidctl.config import PlantParams
from rasidctl.method.model import coefficients

#: The identifiable combinations, in order (the table above).
COMBINATIONS = ("M", "mu", "g", "w2", "c")
#: The parameters a fit determines (``L``, ``r``: geometry, given).
IDENTIFIED = ("m1", "m2", "I", "k", "b")


def combinations_of(p: PlantParams) -> dict:
    """The five identifiable combinations of ``p`` (SI units: kg, kg, 1, s⁻², s⁻¹)."""
    J = p.I + p.m2 * p.r**2
    return {"M": p.m1 + p.m2, "mu": p.m2 * p.r / p.L, "g": p.m2 * p.r * p.L / J, "w2": p.k / J, "c": p.b / J}


def parameters_from(combinations: dict, L: float, r: float) -> PlantParams:
    """The unique parameters with these combinations and this geometry (the inverse of :func:`combinations_of`)."""
    m2 = combinations["mu"] * L / r
    J = m2 * r * L / combinations["g"]
    return PlantParams(m1=combinations["M"] - m2, m2=m2, L=L, r=r, I=J - m2 * r**2,
                       k=combinations["w2"] * J, b=combinations["c"] * J)


def model_entries(p: PlantParams) -> np.ndarray:
    """What the outputs depend on: the last two rows of ``A`` and ``B`` of Eq. 4 (10 numbers)."""
    co = coefficients(p)
    return np.array([co.a * p.k, -co.a * p.k, co.a * p.b, -co.a * p.b,
                     -co.c * p.k, co.c * p.k, -co.c * p.b, co.c * p.b, co.d, co.e])


def jacobian_rank(p: PlantParams, names=IDENTIFIED, tolerance: float = 1e-8) -> tuple[int, np.ndarray]:
    """The rank of ``∂(model entries) / ∂(log parameters)`` and its singular values (largest first, scaled to 1).

    With ``names`` = :data:`IDENTIFIED` the rank is 5 (all identifiable); with
    ``L`` and ``r`` added it stays 5 (two directions the outputs never see).
    """
    base = model_entries(p)
    scale = np.maximum(np.abs(base), 1e-300)
    columns = []
    for name in names:
        value = getattr(p, name)
        step = 1e-6
        up = model_entries(dataclasses.replace(p, **{name: value * (1 + step)}))
        down = model_entries(dataclasses.replace(p, **{name: value * (1 - step)}))
        columns.append((up - down) / (2 * step) / scale)
    singular = np.linalg.svd(np.array(columns).T, compute_uv=False)
    singular = singular / singular[0]
    return int(np.sum(singular > tolerance)), singular
