"""Table 3: the robustness ranges, paper vs ours.

:func:`rasidctl.studies.robustness.robustness_sweep` — the library call of
``rasidctl sweep robustness [--step S]`` — plus the error on both sides of
each upper bound (is it a cliff?) and the paper's two heavier tips at
level 2 with the design nominal.
"""

from __future__ import annotations

import numpy as np

from rasidctl.method import paper
from rasidctl.reproduce.context import Context, clean, summary
from rasidctl.reproduce.laws_section import tip_masses, true_plant
from rasidctl.method.design import zoh
from rasidctl.method.laws import build_law
from rasidctl.method.model import pendulum_state_space
from rasidctl.sim.loop import simulate, simulate_config
from rasidctl.sim.plants import DesignModelPlant
from rasidctl.studies.robustness import robustness_sweep
from rasidctl.reproduce.fmt import MISSING, err, figure, g, pct_range, table


def _cliff(factors: np.ndarray, errors: np.ndarray, bound) -> dict | None:
    """Max tip error at the upper bound of a range and at the next grid point."""
    if bound is None:
        return None
    hi = bound[1] / 100.0
    i = int(np.argmin(np.abs(factors - hi)))
    if i + 1 >= len(factors):
        return None
    return {"at_pct": 100.0 * float(factors[i]), "error_mm": float(errors[i]),
            "next_pct": 100.0 * float(factors[i + 1]), "next_error_mm": float(errors[i + 1])}


def _level2_at(config, trajectory, m2: float) -> dict:
    true = true_plant(config, m2)
    return summary(simulate_config(config, 2, trajectory, true_params=true).metrics)


#: The m2 grid of the truth comparison [fraction of nominal].
M2_GRID = tuple(round(1.0 + 0.05 * i, 2) for i in range(21))


def _m2_error_level1_zoh(config, trajectory, factor: float) -> float:
    """Level 1 with a ZOH-discretised true plant (the design model is FOH)."""
    law = build_law(config, "vsc-paper", trajectory)
    Ad, Bd = zoh(pendulum_state_space(config.plant.scaled(m2=factor)), config.rates.control_period)
    plant = DesignModelPlant(Ad, Bd, config.actuator.force_limit)
    return simulate(law.controller, plant, law.reference, config.rates.control_hz, 1).metrics["max_tip_error_mm"]


def m2_bound_by_truth(config, trajectory, threshold_mm: float) -> dict:
    """The largest tip mass [% of nominal, 5 % grid] with max tip error below the
    threshold, for three truths of the same nominal design: the FOH design model
    itself (level 1), the pendulum under ZOH at the tick (level 1, ZOH plant) and
    the paper-style PD loop (level 2, this section's table)."""
    def level(n):
        return lambda f: simulate_config(config, n, trajectory, true_params=config.plant.scaled(m2=f)).metrics[
            "max_tip_error_mm"]

    truths = {"level1_foh": level(1), "level1_zoh": lambda f: _m2_error_level1_zoh(config, trajectory, f),
              "level2": level(2)}
    out = {}
    for name, error in truths.items():
        passing = None
        for factor in M2_GRID:
            if not error(factor) < threshold_mm:
                break
            passing = factor
        out[name] = None if passing is None else round(100.0 * passing, 6)
    return out


def run_table3(ctx: Context) -> dict:
    """The Table 3 sweep, the cliff at each upper bound and the heavier tips at level 2."""
    step = ctx.settings.robustness_step_pct
    result = robustness_sweep(ctx.config, ctx.trajectory, step_pct=step, level=2,
                              executor="serial" if ctx.settings.jobs == 1 else "process",
                              jobs=ctx.settings.jobs, progress=False)
    ctx.traces["table3"] = result
    rows = []
    for name, ours in result.ranges.items():
        lo, hi = paper.TABLE3_RANGES_PCT[name]
        rows.append({"parameter": name, "paper": [lo, hi], "ours": None if ours is None else list(ours),
                     "cliff": _cliff(result.factors, result.errors_mm[name], ours)})
    heavier = [{"m2": m2, "pct": pct, **_level2_at(ctx.config, ctx.trajectory, m2)}
               for m2, pct in zip(tip_masses(ctx.config)[1:], paper.TIP_MASS_INCREASES_PCT)]
    return clean({
        "step_pct": step, "level": result.level, "threshold_mm": result.threshold_mm,
        "factors_pct": [round(100.0 * f, 6) for f in result.factors],
        "errors_mm": {k: v.tolist() for k, v in result.errors_mm.items()},
        "rows": rows, "heavier_tips_level2": heavier,
        "m2_bound_by_truth": m2_bound_by_truth(ctx.config, ctx.trajectory, result.threshold_mm),
    })


# ------------------------------------------------------------------ render

def render_table3(data: dict) -> str:
    t = data["table3"]
    rows = [[row["parameter"], pct_range(row["paper"]), pct_range(row["ours"])] for row in t["rows"]]
    by_name = {row["parameter"]: row for row in t["rows"]}
    intro = (
        f"Each true-plant parameter scaled alone from 10 % to 200 %, design nominal (the default: FOH design "
        f"model, `Q = diag[0, 100, 0.01]`, `r = 0.01`, ε = 5, the paper's law), perfect feedback, saturation "
        f"on, level {t['level']}: the truth is the pendulum model under ZOH at the 10 kHz PD sub-step inside the "
        f"paper-style PD loop; {g(t['step_pct'])} % grid; range with max tip error < {g(t['threshold_mm'])} mm. "
        f"Command: `rasidctl sweep robustness --step {g(t['step_pct'])}`.")
    truth = t.get("m2_bound_by_truth")
    if truth:
        def upto(name):
            return MISSING if truth[name] is None else f"{g(truth[name], 4)} %"

        intro += (
            f" Which truth the design meets decides the ranges: m2 holds up to {upto('level1_foh')} with the FOH "
            f"design model itself as the plant (level 1), up to {upto('level1_zoh')} with the pendulum under ZOH "
            f"at 1 kHz, and up to {upto('level2')} in the paper-style PD loop (5 % grid, the table's design and "
            "threshold).")
    tight = []
    for name, side in (("m2", 1), ("L", 1), ("I", 0)):
        row = by_name[name]
        if row["ours"] is not None:
            lo, hi = sorted((row["paper"][side], row["ours"][side]))
            tight.append(f"{name} at {g(lo, 4)}–{g(hi, 4)} %")
    cliff = by_name["m2"]["cliff"]
    text = [f"The tight bounds, paper and ours: {', '.join(tight)}."]
    if cliff is not None:
        steep = cliff["next_error_mm"] > 10 * cliff["error_mm"]
        text.append(
            ("The m2 bound is a cliff, not gradual degradation: " if steep else "")
            + f"at m2 = {g(cliff['at_pct'], 4)} % the max tip error is {g(cliff['error_mm'])} mm, at "
            f"{g(cliff['next_pct'], 4)} % it is {g(cliff['next_error_mm'])} mm"
            + (" (the loop has become unstable and saturates)." if steep else "."))
    heavier = t["heavier_tips_level2"]
    text.append(
        "With the design nominal, the paper's experimental tip masses at this level (perfect feedback, the "
        "paper's law): " + "; ".join(f"+{g(h['pct'])} % → {err(h)}" for h in heavier) + ".")
    wider = [n for n, row in by_name.items() if row["ours"] is not None
             and row["ours"][0] <= row["paper"][0] and row["ours"][1] >= row["paper"][1]
             and tuple(row["ours"]) != tuple(row["paper"])]
    if wider:
        text.append(f"Our ranges contain the paper's and are wider for {', '.join(wider)}; the trajectories differ "
                    "(the paper's is not available), which may explain part of it.")
    text.append(
        "These bounds are for this section's model: the paper's law (`vsc-paper`) on the *paper-style* 10 kHz PD "
        "(`--pd-model paper`, force interpolated).")
    drive_pd = next((law["runs"] for law in data["laws"]["laws"] if law["controller"] == "vsc-paper"), [])
    if drive_pd[1:] and all(r.get("max_tip_error_mm") is not None and r["max_tip_error_mm"] < t["threshold_mm"]
                            for r in drive_pd[1:]):
        text[-1] += (
            " The same law on the drive-like PD (`--pd-model rasid`, setpoint interpolated), as in the laws table "
            "below and in the loop, stays within the threshold at both heavier tips: the m2 bound is a property of "
            "this design's stability margin with the paper-style PD model, which the design sits close to, not of "
            "the law alone.")
    return "\n\n".join([
        "## Robustness to parameter errors (paper Table 3)", intro,
        table(["parameter", "paper", "rasidctl"], rows), " ".join(text),
        figure(data, "table3", "Table 3: ranges with max tip error < 1 mm, paper vs ours")])
