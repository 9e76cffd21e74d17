"""``rasidctl identify`` on the paper's machine, and on the machine its 23 Hz describes.

The paper reports a clamped frequency of 23 Hz "measured", while its Table 1
implies 31.9 Hz (:mod:`.model_section`). Two emulated machines, lockstep:

* **Table 1** as the truth: what the identification reports for the beam
  the paper's parameters describe;
* **the 23 Hz beam**: Table 1 with ``k = (2π · 23 Hz)² (I + m2 r²)``, the
  stiffness the measured 23 Hz needs with Table 1's inertias (one reading of
  the disagreement; a larger inertia is the other, and the clamped frequency
  cannot tell them apart). On it, the ``vsc`` law designed from Table 1 —
  the paper's situation — against the law designed from the identified model.
"""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

from rasidctl.method import paper
from rasidctl.reproduce.context import Context
from rasidctl.reproduce.fmt import g, table
from rasidctl.studies.daemon_runs import daemon_run, lockstep_run

IDENTIFY_KEYS = ("exit_code", "exit_reason", "parameters", "relative_stderr", "fit_percent", "nominal_fit_percent",
                 "clamped_frequency_hz", "pd_beam_mode_hz")
RUN_KEYS = ("exit_code", "exit_reason", "tip_mse_mm2", "max_tip_error_mm", "peak_force_N")


def _periods(ctx: Context) -> int:
    return 1 if ctx.settings.quick else 8


def run_identify(ctx: Context, log_dir: Path) -> dict:
    """Identify both machines; on the 23 Hz one, run the 55 mm move with both designs."""
    p = ctx.config.plant
    joint_inertia = p.I + p.m2 * p.r**2
    k23 = float(f"{(2 * math.pi * paper.CLAMPED_FREQUENCY_HZ) ** 2 * joint_inertia:.6g}")
    machines = {"table1": {}, "paper-23hz": {"k": k23}}
    periods = _periods(ctx)
    out = {"periods": periods, "machines": []}
    done = ctx.progress.counter(4, "identify runs")
    n = 0
    with tempfile.TemporaryDirectory(prefix="rasidctl-reproduce-identify-") as tmp:
        for name, true in machines.items():
            flags = ["--clock", "lockstep", *[f for k, v in true.items() for f in ("--true", f"{k}={v!r}")]]
            plant = Path(tmp) / f"{name}.yaml"
            args = ["rasidctl", "identify", *flags, "--periods", str(periods), "--out", str(plant), "--json"]
            result = daemon_run(args, log_dir, f"identify-{name}", IDENTIFY_KEYS)
            n += 1
            done(n)
            truth = {key: true.get(key, getattr(p, key)) for key in ("m1", "m2", "I", "k", "b")}
            entry = {"machine": name, "true": truth, "identify": result,
                     "true_clamped_hz": math.sqrt(truth["k"] / (truth["I"] + truth["m2"] * p.r**2)) / (2 * math.pi),
                     "command": " ".join(args[:-3] + ["--json"])}
            if name == "paper-23hz" and result.get("exit_code") == 0:
                runs = {}
                for label, config in (("table1", None), ("identified", str(plant))):
                    run_args = ["rasidctl", "run", "--trajectory", "55mm", *flags, "--json"]
                    if config is not None:
                        run_args += ["--config", config]
                    runs[label], _ = lockstep_run(run_args, log_dir, f"identify-{name}-{label}", RUN_KEYS)
                    n += 1
                    done(n)
                entry["runs"] = runs
            out["machines"].append(entry)
    return out


def _pct(value: float, truth: float) -> str:
    return f"{100 * (value / truth - 1):+.2f} %"


def render_identify(data: dict) -> str:
    section = data["identify"]
    rows = []
    for m in section["machines"]:
        r = m["identify"]
        if r.get("exit_code") != 0:
            rows.append([m["machine"], g(m["true_clamped_hz"], 4), f"failed: {r.get('exit_reason')}", "", "", "", ""])
            continue
        par = r["parameters"]
        rows.append([m["machine"], g(m["true_clamped_hz"], 4), g(r["clamped_frequency_hz"], 4),
                     _pct(par["k"], m["true"]["k"]), _pct(par["m2"], m["true"]["m2"]), _pct(par["b"], m["true"]["b"]),
                     f"{r['fit_percent']['accel']:.1f} / {r['nominal_fit_percent']['accel']:.1f}"])
    intro = (
        "`rasidctl identify` (docs/identification.md) runs two small multisine experiments through the drive's PD "
        f"({section['periods']} periods of 2 s each), fits the pendulum model to the encoder, accelerometer, camera "
        "and force, and checks it on the held-out one. Two emulated machines (lockstep): Table 1 itself, and the "
        f"beam the paper's measured {g(paper.CLAMPED_FREQUENCY_HZ)} Hz describes with Table 1's inertias "
        "(k = (2π · 23 Hz)² (I + m2 r²)). Command: `" + section["machines"][0]["command"] + "` (`--true k=…` for "
        "the second).")
    header = ["true machine", "clamped [Hz]", "identified [Hz]", "k error", "m2 error", "b error",
              "held-out accel fit % (identified / Table 1)"]
    parts = ["## Identifying the beam (`rasidctl identify`)", intro, table(header, rows)]
    beam = next((m for m in section["machines"] if m["machine"] == "paper-23hz"), None)
    table1 = next((m for m in section["machines"] if m["machine"] == "table1"), None)
    text = []
    measured = [m for m in (table1, beam) if m and m["identify"].get("exit_code") == 0]
    if len(measured) == 2:
        close = all(abs(m["identify"]["clamped_frequency_hz"] / m["true_clamped_hz"] - 1.0) < 0.01 for m in measured)
        text.append(
            f"The identified clamped frequency is {g(table1['identify']['clamped_frequency_hz'], 4)} Hz on the Table 1 "
            f"machine and {g(beam['identify']['clamped_frequency_hz'], 4)} Hz on the 23 Hz beam: "
            + ("each machine's own, within 1 %. So the method reports the beam it measures, not the model it starts "
               "from; had the paper identified a beam that rings at 23 Hz, it could not have found Table 1's "
               "parameters, whose clamped frequency is 31.9 Hz. The paper's measured frequency and its Table 1 "
               "disagree, and this experiment cannot say which is the paper's beam."
               if close else "not each machine's own within 1 % (see docs/identification.md)."))
    if beam and "runs" in beam:
        runs = beam["runs"]

        def cell(run):
            if run.get("exit_code") != 0:
                return f"trip: {run.get('exit_reason')}"
            return f"{g(run['tip_mse_mm2'], 3)} mm² (max {g(run['max_tip_error_mm'], 3)} mm)"
        text.append(f"On the 23 Hz beam the loop designed from Table 1 scores {cell(runs['table1'])}; designed from "
                    f"the identified model, {cell(runs['identified'])}.")
        both = all(r.get("exit_code") == 0 for r in runs.values())
        if both and runs["identified"]["tip_mse_mm2"] < runs["table1"]["tip_mse_mm2"]:
            text.append("The paper puts part of its experiments' shortfall on modelling uncertainty; on this emulated "
                        "beam that part is what identification removes.")
    parts.append(" ".join(text))
    return "\n\n".join(parts)

