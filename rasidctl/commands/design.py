"""``rasidctl design``: the sliding surface and switched gains for a config."""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from rasidctl.method import paper
from rasidctl.commands.options import DESIGN_FLAGS, add_design_options, load_with_flags
from rasidctl.config import Config
from rasidctl.method.design import VSCDesign, design_vsc
from rasidctl.output.plain import plain


def add_parser(commands) -> None:
    parser = commands.add_parser(
        "design",
        help="compute the sliding surface and switched gains (Eq. 6-12)",
        description="Compute the sliding surface (LQR in regular form or pole placement) "
        "and the switched gains of Eq. 12 for the configured plant.",
    )
    add_design_options(parser)
    output = parser.add_mutually_exclusive_group()
    output.add_argument("--json", action="store_true", help="print one JSON object")
    output.add_argument(
        "--compare-paper", action="store_true",
        help="print the paper-vs-ours table of the experimental S, alpha, beta (markdown)",
    )
    parser.set_defaults(run=run)


def design_summary(config: Config, design: VSCDesign) -> dict:
    """The design as plain data (the ``--json`` object)."""
    analysis = design.analysis
    return plain(
        {
            "S": design.S,
            "alpha": design.alpha,
            "beta": design.beta,
            "gamma": design.gamma,
            "SB": design.SB,
            "poles": analysis.poles,
            "tip_zeros": analysis.tip_zeros,
            "minimum_phase": analysis.minimum_phase,
            "sliding_eigenvalues": design.surface.sliding_eigenvalues,
            "mode_frequency_hz": analysis.mode_frequency_hz,
            "mode_damping": analysis.mode_damping,
            "clamped_frequency_hz": analysis.clamped_frequency_hz,
            "surface": design.surface.how,
            "method": design.discrete.method,
            "dt": design.discrete.dt,
            "Q": config.design.q,
            "r": config.design.r,
            "eps": config.design.eps,
            "T": design.surface.T,
        }
    )


def _vec(values: np.ndarray) -> str:
    return "[" + "  ".join(f"{v:.6g}" for v in values) + "]"


def _roots(values: np.ndarray) -> str:
    parts, skip = [], set()
    for i, v in enumerate(values):
        if i in skip:
            continue
        if abs(v.imag) > 1e-9 * max(1.0, abs(v)):
            parts.append(f"{v.real:.5g} ± {abs(v.imag):.5g}j")
            partner = next((j for j in range(i + 1, len(values)) if abs(values[j] - v.conjugate()) < 1e-6 * max(1, abs(v))), None)
            if partner is not None:
                skip.add(partner)
        else:
            parts.append(f"{v.real:.5g}")
    return ", ".join(parts)


def human_report(config: Config, design: VSCDesign) -> str:
    p, d, a = config.plant, config.design, design.analysis
    q = np.array(d.q)
    q_text = ("diag[" + ", ".join(f"{x:g}" for x in np.diag(q)) + "]") if np.allclose(q, np.diag(np.diag(q))) else str(q.tolist())
    how = "LQR in regular form" if design.surface.how == "lqr" else "pole placement in regular form"
    zeta_eig = design.surface.sliding_eigenvalues
    lines = [
        f"Sliding-mode design: surface by {how}, {design.discrete.method.upper()} at "
        f"{1e3 * design.discrete.dt:g} ms",
        f"  plant (Table 1): m1={p.m1:g} kg  m2={p.m2:g} kg  L={p.L:g} m  r={p.r:g} m  "
        f"I={p.I:g} kg m^2  k={p.k:g} N m/rad  b={p.b:g} N m s/rad",
        "",
        "Model (Eq. 4)",
        f"  poles [rad/s]      {_roots(a.poles)}",
        f"  beam mode          {a.mode_frequency_hz:.2f} Hz, damping ratio {a.mode_damping:.4f} (base free)",
        f"  clamped at joint   {a.clamped_frequency_hz:.2f} Hz (paper: {paper.CLAMPED_FREQUENCY_HZ:g} Hz measured)",
        f"  tip zeros [rad/s]  {_roots(a.tip_zeros)}  ->  "
        + ("minimum phase" if a.minimum_phase else "NON-minimum phase"),
        "",
        f"Design  Q = {q_text}, r = {d.r:g}, eps = {d.eps:g}",
        f"  S      = {_vec(design.S)}",
        f"  S B    = {design.SB:.6g}",
        f"  gamma  = {_vec(design.gamma)}",
        f"  alpha  = {_vec(design.alpha)}   (sigma e_i > 0)",
        f"  beta   = {_vec(design.beta)}   (sigma e_i < 0)",
        f"  sliding eigenvalues (z)  {_roots(zeta_eig)}   max |z| = {np.abs(zeta_eig).max():.4f}",
    ]
    return "\n".join(lines)


def paper_comparison(design: VSCDesign) -> str:
    """Markdown table: the paper's experimental S, alpha, beta vs ours."""
    rows = ["| quantity | element | paper | rasidctl | relative error |", "|---|---|---:|---:|---:|"]
    for name, published, ours in (
        ("S", paper.EXPERIMENT_S, design.S),
        ("alpha", paper.EXPERIMENT_ALPHA, design.alpha),
        ("beta", paper.EXPERIMENT_BETA, design.beta),
    ):
        for i, (p_val, o_val) in enumerate(zip(published, ours)):
            rel = (o_val - p_val) / abs(p_val)
            rows.append(f"| {name} | {i + 1} | {p_val:.7g} | {o_val:.7g} | {100 * rel:+.3f} % |")
    return "\n".join(rows)


def run(args: argparse.Namespace) -> int:
    config = load_with_flags(args, DESIGN_FLAGS)
    design = design_vsc(config)
    if args.json:
        json.dump(design_summary(config, design), sys.stdout)
        sys.stdout.write("\n")
    elif args.compare_paper:
        print(paper_comparison(design))
    else:
        print(human_report(config, design))
    return 0
