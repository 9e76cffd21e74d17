"""Table 1, the model facts and the experimental S, α, β (paper vs ours).

Everything here is computed from the configuration by the library
(:func:`rasidctl.method.model.analyse`, :func:`rasidctl.method.design.design_vsc`); the
paper's side comes from :mod:`rasidctl.method.paper`.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.optimize

from rasidctl.method import paper
from rasidctl.config import Config
from rasidctl.method.design import design_vsc, lqr_surface, switching_gains
from rasidctl.output.plain import plain
from rasidctl.reproduce.fmt import MISSING, fixed, g, roots, signed_pct, table, vector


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
    :func:`rasidctl.method.model.analyse`).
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


# ------------------------------------------------------------------ render

def _poles(model: dict) -> str:
    zeros = sum(1 for re_, im in model["poles"] if re_ == 0.0 and im == 0.0)
    rest = [p for p in model["poles"] if not (p[0] == 0.0 and p[1] == 0.0)]
    head = ", ".join(["0"] * zeros) + (" (rigid body)" if zeros == 2 else "")
    return ", ".join(part for part in (head, roots(rest, 5)) if part)


def render_model(data: dict) -> str:
    m = data["model"]
    rows = [[f"{row['name']} ({row['description']})", g(row["paper"], 6), g(row["ours"], 6), row["unit"]]
            for row in m["table1"]]
    params = table(["parameter", "paper (Table 1)", "rasidctl (`plant:` in defaults.yaml)", "unit"], rows,
                   ["l", "r", "r", "l"])
    claims = paper.MODEL_CLAIMS
    facts = table(["quantity", "paper", "rasidctl"], [
        ["plant poles [rad/s]", claims["poles"], _poles(m)],
        ["beam mode, base free", MISSING,
         f"{fixed(m['mode_frequency_hz'], 2)} Hz, damping ratio {g(m['mode_damping'])}"],
        ["natural frequency clamped at the joint", f"{g(m['clamped_paper_hz'])} Hz (measured)",
         f"{fixed(m['clamped_frequency_hz'], 2)} Hz = √(k / (I + m2 r²)) / 2π"],
        ["zeros of x2/F [rad/s]", claims["zeros"], roots(m["tip_zeros"], 5)],
        ["minimum phase", claims["minimum_phase"], "yes" if m["minimum_phase"] else "**no**"],
    ])
    f_ours, f_paper = m["clamped_frequency_hz"], m["clamped_paper_hz"]
    text = []
    if abs(f_ours - f_paper) > 0.05 * f_paper:
        text.append(
            f"The paper's {g(f_paper)} Hz clamped frequency disagrees with its own Table 1: with "
            f"`k = {m['k']:,.0f} N m/rad` and `I + m2 r² = {fixed(m['joint_inertia'], 3)} kg m²` the clamped "
            f"beam rings at {fixed(f_ours, 1)} Hz; {g(f_paper)} Hz would need "
            f"`k ≈ {round(m['k_for_paper_clamped'], -2):,.0f} N m/rad` (or "
            f"{fixed(m['inertia_factor_for_paper_clamped'], 2)}× the rotational inertia about the joint). "
            "The paper notes that most parameters were not measured directly.")
    if m["minimum_phase"]:
        text.append(
            f"The model is minimum phase because `I > m2 r (L − r)` ({fixed(m['I'], 3)} > "
            f"{fixed(m['m2_r_L_minus_r'], 3)} kg m²); below that inertia the tip zeros become real and one "
            "moves into the right half plane (`tests/rasidctl/method/test_model.py`).")
    return "\n\n".join([
        "## Table 1 and the model facts", "Command: `rasidctl design`", params, facts, " ".join(text)])


def _q_text(q) -> str:
    return "diag[" + ", ".join(g(v, 4) for v in q) + "]"


def _q_for(w, r: float) -> str:
    """``diag(Q)`` for the fitted ratios ``w`` and input weight ``r`` (a ≈0 weight shown as 0)."""
    return "diag[" + ", ".join("0" if v < 1e-6 * max(w) else g(v * r) for v in w) + "]"


def _weights(w) -> str:
    first = "≈0" if w[0] < 1e-6 * max(w) else g(w[0], 2)
    return "[" + ", ".join([first] + [g(v, 2) for v in w[1:]]) + "]"


def _far(S) -> bool:
    """``S`` differs from the published one by more than 1 % in some element."""
    return any(abs(s - p) > 0.01 * abs(p) for s, p in zip(S, paper.EXPERIMENT_S))


def render_design(data: dict) -> str:
    d = data["design"]
    rows = [[row["quantity"], str(row["element"]), f"{row['paper']:.7g}", f"{row['ours']:.7g}",
             signed_pct(row["rel"])] for row in d["rows"]]
    head = (f"Command: `rasidctl design --compare-paper` (defaults: `Q = {_q_text(d['q'])}`, `r = {g(d['r'])}`, "
            f"ε = {g(d['eps'])}, {d['method'].upper()} at {g(1.0 / d['dt'] / 1000.0)} kHz)")
    comparison = table(["quantity", "element", "paper", "rasidctl", "relative error"], rows, ["l", "l", "r", "r", "r"])
    stated, fit, zoh_S = d["stated"], d["fit"], d["zoh_S"]
    w = fit["weights"]
    parts = [
        "**The printed weights do not give the printed gains.** " if _far(stated["S"]) else "",
        f"The paper says the surface came from `r = {g(stated['r'])}` and "
        f"`Q = diag[{' '.join(g(v) for v in stated['q'])}]`. "
        f"Those give (`rasidctl design --q {','.join(g(v) for v in stated['q'])} --r {g(stated['r'])} --json`) "
        f"`S = {vector(stated['S'])}`",
        " — the second element even has the wrong sign. " if stated["S"][1] * paper.EXPERIMENT_S[1] < 0 else ". ",
        f"A least-squares fit of `diag(Q)/r` to the published `S` lands on `diag(Q)/r = {_weights(w)}` "
        f"(largest relative error {g(100 * fit['max_rel'], 2)} % per element of `S`), i.e. "
        f"`Q = {_q_for(w, d['r'])}` with `r = {g(d['r'])}` (or `Q = {_q_for(w, stated['r'])}` with "
        f"`r = {g(stated['r'])}`: only the ratio matters). ",
        "That is also consistent with the paper's own rule that the base-velocity weight equals `r`. "
        if abs(w[2] - 1.0) < 0.01 else "",
        ("Only the first-order hold reproduces it; the zero-order hold gives "
         f"`S = {vector(zoh_S)}` (`rasidctl design --method zoh --json`). ") if _far(zoh_S) else "",
        f"The residual {g(100 * d['gains_rel_range'][0], 2)}–{g(100 * d['gains_rel_range'][1], 2)} % on α, β is "
        f"the paper's: its own `S` with our `Ad` gives `γ = −S Ad / (S Bd)` (Eq. 12) within "
        f"{g(100 * d['paper_S_gamma_rel'], 2)} % of its α, β, so its gains were computed from a slightly "
        "different (unrounded) `S`. `tests/rasidctl/method/test_design.py` pins the reproduction to ≤ 0.5 % per "
        "element and pins that the printed weights and ZOH do not reproduce it.",
    ]
    return "\n\n".join([
        "## Experimental sliding surface and gains (paper, \"Experiments\")", head, comparison, "".join(parts)])
