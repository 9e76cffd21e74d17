"""Beyond the paper: the paper's four control laws offline (level 3, the drive's PD loop).

``rasidctl simulate --level 3 --pd-model rasid --controller C --true m2=M``
for the four laws and the paper's three tip masses; and our law with the
paper's reaching (``control.reaching_rate: 1``) to separate what the
model-based reference does from what the reaching rate does.
"""

from __future__ import annotations

import dataclasses

from rasidctl.method.laws import LAWS
from rasidctl.method import paper
from rasidctl.reproduce.context import Context, summary
from rasidctl.reproduce.offline_section import configured
from rasidctl.sim.loop import simulate_config
from rasidctl.studies.executors import open_executor, run_all
from rasidctl.reproduce.fmt import by_name, g, mass_header, ok, ratio_text, ratios, run_cell, span, table

#: The laws in the order of the tables: the paper's baseline first, ours last.
LAW_ORDER = ("pd-paper", "vsc-paper", "lqr", "vsc")
# the paper's comparison; the competitors (pd, ff, shapers) are beyond it
assert set(LAW_ORDER) <= set(LAWS)


def tip_masses(config) -> list[float]:
    """The nominal tip mass and the paper's two heavier ones [kg], to the gram."""
    m2 = config.plant.m2
    return [m2] + [round(m2 * (1.0 + pct / 100.0), 3) for pct in paper.TIP_MASS_INCREASES_PCT]


def true_plant(config, m2: float):
    """The nominal plant with tip mass ``m2`` [kg] (as ``--true m2=M``)."""
    return dataclasses.replace(config.plant, m2=float(m2))


def _law_run(config, trajectory, controller: str, m2: float, reaching_rate: float | None = None,
             machine=None) -> dict:
    """One law offline on the ``machine`` plant (default: ``config``'s) with tip mass ``m2``."""
    if reaching_rate is not None:
        config = dataclasses.replace(config, control=dataclasses.replace(config.control, reaching_rate=reaching_rate))
    machine = machine or config.plant
    true = dataclasses.replace(machine, m2=float(m2))
    result = simulate_config(config, 3, trajectory, true_params=true, pd_model="rasid", controller=controller)
    out = summary(result.metrics)
    if m2 == machine.m2 and reaching_rate is None:
        out["trace"] = {"t": result.t, "error": result.state[:, 1] - result.x_d}
    return out


def run_laws(ctx: Context) -> dict:
    """The four laws offline: level 3, drive PD, nominal and heavier tips.

    ``vsc_reaching_rate_1`` (one run per tip mass) is our law with the
    paper's implicit deadbeat reaching (``λ = 1`` in ``σ(k+1) = (1 − λ)
    σ(k)``, Eq. 12's ``γ``): the paper's surface, gains and reaching, only
    the reference changed.
    """
    masses = tip_masses(ctx.config)
    # each law on its own configuration, as `rasidctl simulate --controller LAW` loads it
    # (the machine is the configured plant whatever model a law's configuration tunes)
    machine = ctx.config.plant
    tasks = [(configured(law=law), ctx.trajectory, law, m2, None, machine) for law in LAW_ORDER for m2 in masses]
    tasks += [(configured(law="vsc"), ctx.trajectory, "vsc", m2, 1.0, machine) for m2 in masses]
    spec = "serial" if ctx.settings.jobs == 1 else "process"
    with open_executor(spec, ctx.settings.jobs) as pool:
        runs = run_all(pool, _law_run, tasks, progress=False)
    reference_only = [{"m2": m2, **run} for m2, run in zip(masses, runs[-len(masses):])]
    runs = runs[: -len(masses)]
    table = []
    for i, law in enumerate(LAW_ORDER):
        chunk = runs[i * len(masses) : (i + 1) * len(masses)]
        ctx.traces.setdefault("laws_offline", {})[law] = chunk[0].pop("trace")
        table.append({"controller": law, "runs": [{"m2": m2, **run} for m2, run in zip(masses, chunk)]})
    return {"masses": masses, "increases_pct": list(paper.TIP_MASS_INCREASES_PCT), "laws": table,
            "reaching_rate": ctx.config.control.reaching_rate, "vsc_reaching_rate_1": reference_only}


# ------------------------------------------------------------------ render

HIL_TEXT = {"pd-paper": "`pd-paper`", "vsc-paper": "`vsc-paper`", "lqr": "`lqr`", "vsc": "**`vsc` (ours, the default)**"}


LAW_TEXT = {
    "pd-paper": "`pd-paper` — the paper's baseline: trajectory to the drive PD",
    "vsc-paper": "`vsc-paper` — Eq. 9–12 exactly",
    "lqr": "`lqr` — same estimator, same model reference",
    "vsc": "**`vsc` — ours (the default)**",
}


def render_laws(data: dict) -> str:
    s = data["laws"]
    laws = by_name(s)
    pd = laws["pd-paper"]
    header = ["controller"] + mass_header(s["masses"], s["increases_pct"]) + ["MSE vs pd-paper"]
    rows = [[LAW_TEXT[law["controller"]]] + [run_cell(r) for r in law["runs"]] + [ratio_text(ratios(law, pd))]
            for law in s["laws"]]
    lam1 = {"controller": "vsc", "runs": s["vsc_reaching_rate_1"]}
    rows.append(["`vsc` with λ = 1 (`control.reaching_rate: 1`)"] + [run_cell(r) for r in lam1["runs"]]
                + [ratio_text(ratios(lam1, pd))])
    intro = (
        "Estimated states (30 Hz camera delayed 25 ms, sensor noise), the drive's setpoint-interpolating 10 kHz PD "
        "on its quantised encoder, setpoints rounded to 1 µm, the true tip mass nominal and "
        f"+{g(s['increases_pct'][0])} % / +{g(s['increases_pct'][1])} % (the paper's experiments; the design stays "
        "nominal). Tip MSE [mm²] / max tip error [mm]. Command: "
        "`rasidctl simulate --level 3 --pd-model rasid --controller C --true m2=M` with M = "
        + ", ".join(g(m, 4) for m in s["masses"]) + "; the λ = 1 row adds `--config F` with F: "
        "`control: {reaching_rate: 1.0}`.")
    vp, ours, lqr = laws["vsc-paper"]["runs"][0], laws["vsc"]["runs"][0], laws["lqr"]["runs"][0]
    ref_only = s["vsc_reaching_rate_1"][0]
    text = [
        "What `vsc` changes (`rasidctl/method/laws.py`, `rasidctl/method/reference.py`): the paper's surface and Eq. 12 gains are "
        "kept; (1) the reference is the state and force for which the model's tip follows `x_d` exactly (flatness "
        "through the tip zeros) instead of `[x_d, x_d, ẋ_d, ẋ_d]`; (2) a reaching rate "
        f"`λ = {g(s['reaching_rate'])}` instead of the implicit deadbeat `λ = 1` of Eq. 12's `γ`."]
    if ok(vp) and ok(ref_only) and ok(ours):
        text.append(
            f"The reference alone (λ = 1) takes the paper's nominal MSE from {g(vp['tip_mse_mm2'])} to "
            f"{g(ref_only['tip_mse_mm2'])} mm² ({g(vp['tip_mse_mm2'] / ref_only['tip_mse_mm2'], 2)}× lower): it "
            "removes the bending lag that dominates the paper's error. "
            + (f"The default reaching rate λ = {g(s['reaching_rate'])} gives {g(ours['tip_mse_mm2'])} mm², "
               f"{span([a['tip_mse_mm2'] / b['tip_mse_mm2'] for a, b in zip(laws['vsc']['runs'], s['vsc_reaching_rate_1'])], 2)}"
               "× *more* than λ = 1 at the three tip masses; λ = 1 asks for more than the force limit in "
               f"{span([r['saturated_ticks'] for r in s['vsc_reaching_rate_1']])} ticks per run, λ = "
               f"{g(s['reaching_rate'])} in {span([r['saturated_ticks'] for r in laws['vsc']['runs']])}."
               if all(ok(a) and ok(b) and a["tip_mse_mm2"] > b["tip_mse_mm2"]
                                for a, b in zip(laws["vsc"]["runs"], s["vsc_reaching_rate_1"]))
               else f"The default reaching rate λ = {g(s['reaching_rate'])} gives {g(ours['tip_mse_mm2'])} mm²."))
    if ok(lqr) and ok(ours):
        better = lqr["tip_mse_mm2"] < ours["tip_mse_mm2"]
        text.append(
            ("With the same estimate and reference, full-state LQR (our weights, `control.lqr_q`) is better than "
             f"our default VSC ({g(ours['tip_mse_mm2'] / lqr['tip_mse_mm2'], 2)}× lower MSE)") if better else
            (f"Our default VSC beats full-state LQR on the same estimate and reference "
             f"({g(lqr['tip_mse_mm2'] / ours['tip_mse_mm2'], 2)}× lower MSE)"))
        if ok(ref_only):
            lam1_better = ref_only["tip_mse_mm2"] < lqr["tip_mse_mm2"]
            text[-1] += (
                f", while our VSC with λ = 1 is {'better' if lam1_better else 'worse'} than LQR "
                f"({g(max(ref_only['tip_mse_mm2'], lqr['tip_mse_mm2']) / min(ref_only['tip_mse_mm2'], lqr['tip_mse_mm2']), 2)}×): "
                "the paper's ranking VSC < LQR depends on the tuning of both laws, not on the method.")
        else:
            text[-1] += "."
    return "\n\n".join([
        "## Beyond the paper: the control laws offline (level 3, the drive's PD loop)", intro,
        table(header, rows), " ".join(text)])
