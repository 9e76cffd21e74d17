"""Table 1, the model facts and the experimental S, α, β (paper vs ours).

Everything here is computed from the configuration by the library
(:func:`rasidctl.model.analyse`, :func:`rasidctl.design.design_vsc`); the
paper's side comes from :mod:`rasidctl.paper`.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.optimize

from rasidctl import paper
from rasidctl.config import Config
from rasidctl.design import design_vsc, lqr_surface, switching_gains
from rasidctl.plain import plain


def with_design(config: Config, **changes) -> Config:
    """``config`` with design settings changed (``q`` given as its diagonal)."""
    if "q" in changes:
        changes["q"] = tuple(tuple(float(v) for v in row) for row in np.diag(changes["q"]))
    return dataclasses.replace(config, design=dataclasses.replace(config.design, **changes))


def model_facts(config: Config) -> dict:
    """Table 1 (paper vs configuration) and the derived facts of Eq. 4.

    Besides poles, tip zeros and mode frequencies it derives what the
    paper's 23 Hz clamped frequency would need: the stiffness
    ``k = (2π f)² (I + m2 r²)``, or the factor on the rotational inertia
    ``(f_ours / f_paper)²``; and the minimum-phase margin ``I`` against
    ``m2 r (L − r)`` (the tip zeros leave the left half plane below it,
    :func:`rasidctl.model.analyse`).
    """
    p = config.plant
    a = design_vsc(config).analysis
    joint_inertia = p.I + p.m2 * p.r**2
    clamped_paper = paper.CLAMPED_FREQUENCY_HZ
    table1 = [
        {"name": name, "description": desc, "unit": unit, "paper": value, "ours": float(getattr(p, name))}
        for name, (value, unit, desc) in paper.TABLE1.items()
    ]
    return plain({
        "table1": table1,
        "poles": a.poles,
        "tip_zeros": a.tip_zeros,
        "minimum_phase": a.minimum_phase,
        "mode_frequency_hz": a.mode_frequency_hz,
        "mode_damping": a.mode_damping,
        "clamped_frequency_hz": a.clamped_frequency_hz,
        "clamped_paper_hz": clamped_paper,
        "joint_inertia": joint_inertia,
        "k": p.k,
        "k_for_paper_clamped": (2 * np.pi * clamped_paper) ** 2 * joint_inertia,
        "inertia_factor_for_paper_clamped": (a.clamped_frequency_hz / clamped_paper) ** 2,
        "I": p.I,
        "m2_r_L_minus_r": p.m2 * p.r * (p.L - p.r),
        "moving_mass": p.m1 + p.m2,
    })


def _rows(design) -> list[dict]:
    rows = []
    for name, published_values, ours in (
        ("S", paper.EXPERIMENT_S, design.S),
        ("alpha", paper.EXPERIMENT_ALPHA, design.alpha),
        ("beta", paper.EXPERIMENT_BETA, design.beta),
    ):
        for i, (p_val, o_val) in enumerate(zip(published_values, ours)):
            rows.append({"quantity": name, "element": i + 1, "paper": float(p_val), "ours": float(o_val),
                         "rel": float((o_val - p_val) / abs(p_val))})
    return rows


def fit_weights(config: Config) -> dict:
    """Least-squares ``diag(Q)/r`` whose LQR surface is the published ``S``.

    Only the ratio ``Q/r`` shapes the surface, so ``r = 1`` and the three
    weights are fitted, in relative error per element of ``S``, with the
    first one kept ≥ 0 (``w1 = p²``) and the others on a log scale.
    """
    d = design_vsc(config).discrete
    target = paper.EXPERIMENT_S

    def weights(x):
        return np.array([x[0] ** 2, 10.0 ** x[1], 10.0 ** x[2]])

    def residual(x):
        return (lqr_surface(d.Ad, d.Bd, np.diag(weights(x)), 1.0).S[0] - target) / np.abs(target)

    fit = scipy.optimize.least_squares(residual, [0.1, 3.0, 0.0])
    return {"weights": plain(weights(fit.x)), "max_rel": float(np.abs(fit.fun).max())}


def design_comparison(config: Config) -> dict:
    """The experimental surface and Eq. 12 gains: paper vs ours, and why.

    Also: the design from the weights the paper *prints*
    (``r = 0.001``, ``Q = diag[0 100 0.001]``); the zero-order hold; the
    weight fit; and ``γ = −S Ad / (S Bd)`` (Eq. 12) from the paper's own
    ``S`` with our ``Ad``, to show where the residual on α, β comes from.
    """
    design = design_vsc(config)
    rows = _rows(design)
    stated = design_vsc(with_design(config, q=paper.EXPERIMENT_Q_STATED, r=paper.EXPERIMENT_R_STATED))
    zoh = design_vsc(with_design(config, method="zoh"))
    d = design.discrete
    gamma_paper_s = switching_gains(paper.EXPERIMENT_S, d.Ad, d.Bd, config.design.eps).gamma[0]
    gamma_rel = max(
        float(np.max(np.abs(gamma_paper_s - ref) / np.abs(ref)))
        for ref in (paper.EXPERIMENT_ALPHA, paper.EXPERIMENT_BETA)
    )
    gains_rel = [abs(row["rel"]) for row in rows if row["quantity"] != "S"]
    return plain({
        "q": np.diag(config.design.q_matrix),
        "r": config.design.r,
        "eps": config.design.eps,
        "method": config.design.method,
        "dt": d.dt,
        "rows": rows,
        "max_rel": max(abs(row["rel"]) for row in rows),
        "gains_rel_range": [min(gains_rel), max(gains_rel)],
        "stated": {"q": paper.EXPERIMENT_Q_STATED, "r": paper.EXPERIMENT_R_STATED, "S": stated.S},
        "zoh_S": zoh.S,
        "fit": fit_weights(config),
        "paper_S_gamma_rel": gamma_rel,
        "SB": design.SB,
        "sliding_eigenvalues": design.surface.sliding_eigenvalues,
    })
