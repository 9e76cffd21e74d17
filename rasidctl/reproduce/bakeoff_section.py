"""Beyond the paper: the bake-off, every law in the loop on an ideal and a realistic drive.

:func:`rasidctl.studies.bakeoff.bakeoff` on the grid of the report's
settings (the full report: every law, both drive profiles, every plant
error, the shapers mis-set by ±10 %; ``--quick``: fewer laws and plant
errors), on the studies executors.
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

from rasidctl.config import load_config
from rasidctl.reproduce.context import Context, clean
from rasidctl.studies.bakeoff import HELD_OUT, PROFILES, bakeoff, cells, completed
from rasidctl.studies.commissioned import commissioned_rows
from rasidctl.reproduce.fmt import MISSING, figure, g, table


def run_bakeoff(ctx: Context, log_dir: Path) -> dict:
    """The bake-off of the settings' grid; its runs, per-column summary and the grid's axes."""
    s = ctx.settings
    grid = cells(controllers=s.bakeoff_controllers, plants=s.bakeoff_plants, misset=s.bakeoff_misset)
    spec = "serial" if s.jobs == 1 else "process"
    limit = ctx.config.actuator.force_limit
    result = bakeoff(grid, limit, spec, s.jobs, log_dir / "bakeoff", progress=False)
    base = load_config()
    tuned = [c for c in s.bakeoff_controllers
             if any(getattr(load_config(law=c), part) != getattr(base, part) for part in ("pd", "control", "design"))]
    commissioned = commissioned_rows(PROFILES, s.commission_plants, s.bakeoff_controllers, spec, s.jobs,
                                     log_dir / "commissioned")
    return clean({**result, "controllers": list(s.bakeoff_controllers), "profiles": list(PROFILES), "tuned": tuned,
                  "plants": list(s.bakeoff_plants), "misset": list(s.bakeoff_misset), "misset_plant": "nominal",
                  "force_limit_N": limit, "commissioned": commissioned,
                  "repeated_after_link_loss": sum(r["attempts"] - 1 for r in result["runs"])})


# ------------------------------------------------------------------ render

#: How each law is named in the tables (in the order of the grid).
BAKEOFF_TEXT = {
    "pd": "`pd` — the drive's PD, setpoint on time, force feed-forward",
    "shaper-zv": "`shaper-zv`", "shaper-zvd": "`shaper-zvd`", "shaper-ei": "`shaper-ei`",
    "shaper-mzv": "`shaper-mzv`",
    "ff": "`ff` — flatness feed-forward on the drive's PD",
    "lqr": "`lqr` — full state, same estimator and reference",
    "vsc-paper": "`vsc-paper` — the paper's law on its filter",
    "vsc": "**`vsc` — ours**",
}


PROFILE_TEXT = {"ideal": "ideal drive (the host's model but for the plant error)",
                "realistic": "realistic drive (friction, cogging, k_f, a second mode, accelerometer bias "
                             "and band limit, camera jitter)"}


def _run_cell(run: dict | None, force_limit: float) -> str:
    if run is None:
        return MISSING
    if run.get("exit_code") != 0 or run.get("tip_mse_mm2") is None:
        return f"trip {run.get('exit_code')}"
    text = g(run["tip_mse_mm2"])
    if (run.get("peak_force_N") or 0.0) > force_limit:
        text += f" ({g(run['peak_force_N'])} N)"
    elif run.get("force_limit_ticks"):
        ticks = run["force_limit_ticks"]
        text += f" ({ticks} tick{'' if ticks == 1 else 's'} at the limit)"
    return text


def _grid(runs: list[dict], profile: str, misset) -> dict:
    return {(r["cell"]["controller"], r["cell"]["plant"]): r for r in runs
            if r["cell"]["profile"] == profile and r["cell"]["misset"] == misset}


def _ratio_cell(column: dict | None) -> str:
    if column is None:
        return MISSING
    if column["best"] is None:
        return "no competitor completed"
    if column["ratio"] is None:
        return f"ours failed; best `{column['best']}`"
    return f"{g(column['ratio'], 2)} (`{column['best']}`)"


def _commission_of(b: dict, profile: str, plant: str) -> dict | None:
    c = b.get("commissioned") or {}
    return next((r for r in c.get("commissions", []) if (r["profile"], r["plant_error"]) == (profile, plant)), None)


def _commissioned_cell(result: dict | None, law: str) -> str:
    """A law's verification in a column's commissioning: its tip MSE (bold: the one chosen), or why not."""
    if result is None:
        return MISSING
    entry = next((e for e in result.get("laws") or [] if e["controller"] == law), None)
    if entry is None:
        return f"no commissioning ({result.get('exit_reason') or result.get('exit_code')})"
    if entry["accepted"]:
        text = g(entry["tip_mse_mm2"])
        return f"**{text}**" if result.get("chosen") == law else text
    if entry["exit_code"]:
        return f"trip {entry['exit_code']} ({entry['stage']} move)"
    return f"at the limit ({entry['force_limit_ticks']} ticks)"


def _oracle_of(b: dict, profile: str, plant: str, law: str) -> dict | None:
    c = b.get("commissioned") or {}
    return next((r for r in c.get("oracles", [])
                 if (r["profile"], r["plant_error"], r["controller"]) == (profile, plant, law)), None)


class Best(NamedTuple):
    """A column's best law and its tip MSE [mm²]."""

    law: str
    mse: float


def best_of_column(b: dict, profile: str, plant: str) -> dict:
    """The column's best law as shipped (every law's run, ours too), commissioned (the one chosen)
    and oracle (the model-based laws with the true plant; the model-free ones as shipped, their
    tuning keeping no model): ``{"shipped": (law, mse), "commissioned": …, "oracle": …}``, ``None``
    where nothing completed or nothing ran."""
    limit = b["force_limit_N"]
    shipped = [r for r in b["runs"] if r["cell"]["profile"] == profile and r["cell"]["plant"] == plant
               and r["cell"]["misset"] is None and r["cell"]["controller"] != "vsc-paper" and completed(r, limit)]
    best = min(shipped, key=lambda r: r["tip_mse_mm2"], default=None)
    out = {"shipped": None if best is None else Best(best["cell"]["controller"], best["tip_mse_mm2"])}
    result = _commission_of(b, profile, plant)
    chosen = result.get("chosen") if result else None
    entry = next((e for e in result["laws"] if e["controller"] == chosen), None) if chosen else None
    out["commissioned"] = None if entry is None else Best(chosen, entry["tip_mse_mm2"])
    oracles = [Best(r["controller"], r["tip_mse_mm2"]) for r in (b.get("commissioned") or {}).get("oracles", [])
               if (r["profile"], r["plant_error"]) == (profile, plant) and completed(r, limit)]
    model_free = [Best(r["cell"]["controller"], r["tip_mse_mm2"]) for r in shipped
                  if r["cell"]["controller"] not in ("ff", "lqr", "vsc")]
    out["oracle"] = min(oracles + model_free, key=lambda best: best.mse, default=None) if result else None
    return out


def column_label(plant: str) -> str:
    """A plant error's column heading: its name, and "held out" for the test set no law was tuned on."""
    return f"{plant} (held out)" if plant in HELD_OUT else plant


def commissioned_summary(b: dict) -> str:
    """Per column with a commissioning: the best law as shipped / commissioned / oracle (the headline)."""
    parts = []
    c = b.get("commissioned") or {}
    for profile in b["profiles"]:
        cells = []
        for plant in c.get("plant_errors", []):
            best = best_of_column(b, profile, plant)
            cells.append(f"{column_label(plant)}: " + " / ".join(
                MISSING if best[k] is None else f"{g(best[k].mse)} ({best[k].law})"
                for k in ("shipped", "commissioned", "oracle")))
        parts.append(f"{profile}: " + "; ".join(cells))
    return " — ".join(parts)


def ratio_summary(b: dict) -> str:
    """One line per profile: our tip MSE ÷ the best competitor's, per plant error (the headline)."""
    parts = []
    for profile in b["profiles"]:
        cols = [c for c in b["columns"] if c["profile"] == profile]
        parts.append(f"{profile}: " + " / ".join(
            MISSING if c["ratio"] is None else f"{g(c['ratio'], 2)} ({c['best']})" for c in cols))
    return "; ".join(parts)


def render_bakeoff(data: dict) -> str:
    b = data["bakeoff"]
    limit = b["force_limit_N"]
    plants = b["plants"]
    parts = ["## The bake-off: every law in the loop, on an ideal and a realistic drive"]
    parts.append(
        "Each cell is `rasidctl run --clock lockstep --controller C [--sim-profile realistic] "
        "[--true NAME=VALUE …] --json`: the daemon against the emulator over a real pty, scored on the "
        "emulator's ground truth, each law on its own configuration (the defaults with its `tuned:` section). "
        f"Tip MSE [mm²]; a trip shows its exit code; a peak beyond {g(limit)} N or ticks at the force limit "
        "are shown with the value. Plant errors: the paper's two heavier tips, the beam's stiffness ±20 % and two corners of the paper's "
        "Table 3, none told to the host's model. Every law went through `rasidctl tune` (`docs/tuning.md`) on the "
        "nominal plant, the +15.8 % tip and the stiffness ±20 %; the columns marked *held out* are the test set "
        "no law was tuned on; "
        + (f"tuned values the loop accepted: {', '.join(f'`{c}`' for c in b['tuned'])}; " if b["tuned"] else "")
        + "the others run with their defaults (a tuning that trips or reaches the force limit on the realistic "
        "drive is not accepted; `vsc-paper` keeps the paper's design). "
        f"The goal (issue 14): our MSE ≤ {g(b['goal_ratio'])} × the best competitor's in every column.")
    columns = {(c["profile"], c["plant"]): c for c in b["columns"]}
    for profile in b["profiles"]:
        grid = _grid(b["runs"], profile, None)
        rows = [[BAKEOFF_TEXT.get(c, f"`{c}`")] + [_run_cell(grid.get((c, p)), limit) for p in plants]
                for c in b["controllers"]]
        rows.append(["**ours ÷ best competitor**"] + [_ratio_cell(columns.get((profile, p))) for p in plants])
        commissioned = b.get("commissioned")
        if commissioned:
            for law in commissioned["commissioned_laws"]:
                rows.append([f"`{law}`, commissioned"]
                            + [_commissioned_cell(_commission_of(b, profile, p), law) for p in plants])
            for law in commissioned["oracle_laws"]:
                rows.append([f"`{law}`, oracle"] + [
                    _run_cell(_oracle_of(b, profile, p, law), limit) if _commission_of(b, profile, p) else MISSING
                    for p in plants])
            bests = [best_of_column(b, profile, p) for p in plants]
            for key, label in (("shipped", "best as shipped"), ("commissioned", "best commissioned"),
                               ("oracle", "best oracle (the limit)")):
                rows.append([f"**{label}**"] + [
                    MISSING if best[key] is None else f"{g(best[key].mse)} (`{best[key].law}`)" for best in bests])
        parts.append(f"**{PROFILE_TEXT[profile].capitalize()}** (`--sim-profile {profile}`):")
        parts.append(table(["controller"] + [column_label(p) for p in plants], rows))
    met, total = b["goal_met_columns"], len(b["columns"])
    parts.append(
        f"**Goal met in {met} of {total} columns.** " + (
            "Our VSC beats every competitor by the factor asked for." if b["goal_met"] else
            "Where it is not, the table says by how much and against which law. Why: `docs/tuning.md` "
            "(the model-based laws share the model reference, whose error with a wrong mass or stiffness their "
            "feedback does not remove; the tuned shapers carry no model) and `docs/estimator.md` (\"A drive "
            "with model error\": what the realistic drive does to each law)."))
    if b.get("commissioned"):
        parts.append(
            "**Commissioned** rows: `rasidctl commission --emulator --clock lockstep --sim-profile P --true … "
            "--json` per column (the command in `docs/results.json`): one identification, every law verified "
            "in the loop on the identified plant, the chosen one in bold (docs/commissioning.md); a law that "
            "trips or touches the force limit is not accepted. Every law gets the same identification and "
            "keeps its own tuned values. **Oracle** rows: the model-based laws with the emulator's true "
            "parameters in their configuration (on the realistic drive the pendulum's values ÷ its force "
            "constant 0.95, and its true bias, friction and accelerometer pole): the limit no identification can beat with that "
            "law. The model-free laws keep no model, so their oracle is their shipped run; the best oracle "
            "is taken over both.")
    if b["misset"]:
        factors = b["misset"]
        header = ["shaper"] + [f"{p}, f ×{g(f)}" for p in b["profiles"] for f in factors]
        rows = []
        for c in b["controllers"]:
            cells = []
            for profile in b["profiles"]:
                for f in factors:
                    grid = _grid(b["runs"], profile, f)
                    cells.append(_run_cell(grid.get((c, b["misset_plant"])), limit))
            if any(cell != MISSING for cell in cells):
                rows.append([BAKEOFF_TEXT.get(c, f"`{c}`")] + cells)
        parts.append(f"The shapers with their frequency mis-set (`--config F`, F: `control: {{shaper_hz: "
                     f"f × its configured frequency}}`), {b['misset_plant']} tip, tip MSE [mm²]:")
        parts.append(table(header, rows))
    parts.append(figure(data, "bakeoff", "The bake-off: tip MSE of every law in the loop"))
    return "\n\n".join(parts)
