"""``reproduce``: run every section, draw the figures, write the report.

Writes into ``DIR``: the report (``report.md`` by default), ``results.json``
(every number the report shows, strict JSON) and ``figures/*.png``; the log
of any daemon run that did not end with exit code 0 goes to ``logs/``.  The
report is rendered from the JSON as written (:func:`.render.render`), so
``render(json.load(results.json))`` is the report byte for byte.
"""

from __future__ import annotations

import datetime
import json
import os
import platform
import time
from pathlib import Path

from rasidctl import __version__
from rasidctl.config import Config, load_config
from rasidctl.reproduce.bakeoff_section import run_bakeoff
from rasidctl.studies.bakeoff import cells as bakeoff_cells
from rasidctl.studies.commissioned import MODEL_BASED
from rasidctl.errors import InputError
from rasidctl.reproduce import figures
from rasidctl.reproduce.context import Context
from rasidctl.reproduce.delay_section import LOOP_CURVES, UNMODELLED_CURVES, run_delay
from rasidctl.reproduce.hil_section import run_lockstep, run_margin, run_realtime
from rasidctl.reproduce.identify_section import run_identify
from rasidctl.reproduce.laws_section import run_laws
from rasidctl.reproduce.model_section import design_comparison, model_facts
from rasidctl.reproduce.offline_section import run_effort, run_levels
from rasidctl.reproduce.progress import Progress
from rasidctl.reproduce.render import render
from rasidctl.reproduce.robustness_section import run_table3
from rasidctl.reproduce.settings import Settings, settings_for
from rasidctl.method.trajectory import resolve

RESULTS_JSON = "results.json"
FIGURE_DIR = "figures"
LOG_DIR = "logs"


class OutputError(InputError):
    """The output directory or report name cannot be used (exit 2)."""


def prepare_output(out_dir: str | Path, report_name: str) -> Path:
    """Create ``out_dir`` and prove it writable before any work is done."""
    if not report_name or Path(report_name).name != report_name or not report_name.endswith(".md"):
        raise OutputError(f"--report must be a file name ending in .md (no directories), got {report_name!r}")
    if report_name == RESULTS_JSON:
        raise OutputError(f"--report cannot be {RESULTS_JSON}")
    out = Path(out_dir)
    probe = out / f".rasidctl-reproduce-{os.getpid()}"
    try:
        (out / FIGURE_DIR).mkdir(parents=True, exist_ok=True)
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise OutputError(f"cannot write to {out}: {exc.strerror or exc}") from None
    return out


def _write(path: Path, text: str) -> None:
    try:
        path.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise OutputError(f"cannot write {path}: {exc.strerror or exc}") from None


def _cpu() -> str:
    """The CPU's model name (the report's numbers depend on it in their last bits: drift.py)."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as info:
            for line in info:
                if line.startswith("model name"):
                    return line.partition(":")[2].strip()[:80]
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


def _libraries() -> dict:
    """The numerical libraries the numbers were computed with."""
    import numpy
    import scipy

    return {"numpy": numpy.__version__, "scipy": scipy.__version__}


def _meta(settings: Settings, started: str, wall: float, steps: dict, load: float | None) -> dict:
    return {
        "cpu": _cpu(), "libraries": _libraries(),
        "mode": settings.mode, "date": started, "wall_time_s": round(wall, 1), "load_average": load,
        "steps": [{"step": label, "seconds": round(seconds, 1)} for label, seconds in steps.items()],
        "cores": os.cpu_count(), "jobs": settings.jobs, "python": platform.python_version(),
        "rasidctl": __version__,
        "settings": {"robustness_step_pct": settings.robustness_step_pct, "delay_ms": list(settings.delay_ms),
                     "fine_delay_ms": list(settings.fine_delay_ms), "realtime_runs": settings.realtime_runs},
    }


def _offline_sections(ctx: Context) -> dict:
    """Run the sections that need no daemon: the model, levels 1–3, sweeps, laws, delays.

    Parameters
    ----------
    ctx : Context
        The run's state; each section is one step of ``ctx.progress``.

    Returns
    -------
    dict
        The report's data of those sections, in the report's order.
    """
    config, settings, progress = ctx.config, ctx.settings, ctx.progress
    data: dict = {}
    with progress.step("Table 1, model facts, experimental S/alpha/beta"):
        data["model"] = model_facts(config)
        data["design"] = design_comparison(config)
    with progress.step("Levels 1-3 (Figs. 4-6)"):
        data["offline"] = run_levels(ctx)
    with progress.step("Effort sweeps (r from 1 to 1e-8)"):
        data["effort"] = run_effort(ctx)
    with progress.step(f"Table 3 sweep ({settings.robustness_step_pct:g} % grid)"):
        data["table3"] = run_table3(ctx)
    with progress.step("Control laws offline (level 3, drive PD)"):
        data["laws"] = run_laws(ctx)
    runs = len(settings.delay_ms) * len(LOOP_CURVES) + len(settings.fine_delay_ms) * len(UNMODELLED_CURVES)
    with progress.step(f"Delay study ({runs} runs)"):
        data["delay"] = run_delay(ctx)
    return data


def _daemon_sections(ctx: Context, logs: Path) -> dict:
    """Run the sections that run the daemon: HIL, margin, bake-off, identify, realtime.

    Parameters
    ----------
    ctx : Context
        The run's state; each section is one step of ``ctx.progress``.
    logs : Path
        Where the log of a daemon run that did not exit 0 goes.

    Returns
    -------
    dict
        The report's data of those sections, in the report's order.
    """
    settings, progress = ctx.settings, ctx.progress
    data: dict = {}
    with progress.step("HIL: daemon against the emulator, lockstep (15 runs)"):
        data["hil"] = run_lockstep(ctx, logs)
    margin_runs = len(settings.margin_rates) * len(settings.margin_factors)
    with progress.step(f"HIL: reaching rate against tip mass, lockstep ({margin_runs} runs)"):
        data["margin"] = run_margin(ctx, logs)
    grid = len(bakeoff_cells(settings.bakeoff_controllers, plants=settings.bakeoff_plants,
                             misset=settings.bakeoff_misset))
    columns = 2 * len(settings.commission_plants)  # (both drive profiles)
    oracles = columns * sum(c in MODEL_BASED for c in settings.bakeoff_controllers)
    with progress.step(f"Bake-off: every law in the loop, ideal and realistic drive, lockstep ({grid} runs, "
                       f"{columns} commissionings, {oracles} oracle runs)"):
        data["bakeoff"] = run_bakeoff(ctx, logs)
    with progress.step("rasidctl identify: Table 1 and the 23 Hz beam, lockstep (2 identifications, 2 runs)"):
        data["identify"] = run_identify(ctx, logs)
    with progress.step(f"Realtime daemon runs ({settings.realtime_runs})"):
        data["realtime"] = run_realtime(ctx, logs)
    return data


def _write_outputs(out: Path, report_name: str, data: dict, progress: Progress) -> dict:
    """Write ``results.json`` and the report rendered from it, as the last step.

    Parameters
    ----------
    out : Path
        The output directory (:func:`prepare_output`).
    report_name : str
        File name of the report inside ``out``.
    data : dict
        The report's data, ``meta`` included.
    progress : Progress
        The run's progress display.

    Returns
    -------
    dict
        The data as read back from the JSON text written (what the report
        was rendered from).

    Raises
    ------
    OutputError
        A file cannot be written.
    """
    with progress.step(f"Report {out / report_name}"):
        text = json.dumps(data, indent=1, allow_nan=False) + "\n"
        _write(out / RESULTS_JSON, text)
        data = json.loads(text)
        _write(out / report_name, render(data))
    return data


def reproduce(
    out_dir: str | Path = "report", quick: bool = False, jobs: int | None = None, report_name: str = "report.md",
    stream=None, live: bool | None = None, config: Config | None = None,
) -> dict:
    """Regenerate every result of the paper with this project; write the report.

    Parameters
    ----------
    out_dir : path
        Output directory (created).
    quick : bool
        Coarser grids and fewer realtime runs (:mod:`.settings`).
    jobs : int, optional
        Parallel simulation processes (default: cores); the daemon runs go
        one at a time (:mod:`.hil_section`).
    report_name : str
        File name of the report inside ``out_dir``.
    stream, live
        Progress display (:class:`.progress.Progress`; default stderr).
    config : Config, optional
        Default: the packaged defaults.  The daemon runs always use the
        defaults (they are separate ``rasidctl run`` processes).

    Returns
    -------
    dict
        The report's data (what ``results.json`` holds).

    Raises
    ------
    OutputError
        ``out_dir`` cannot be written, or a bad ``report_name``.
    rasidctl.output.plots.PlotError
        matplotlib is not installed.
    """
    out = prepare_output(out_dir, report_name)
    figures.check_matplotlib()
    settings = settings_for(quick, jobs)
    config = load_config() if config is None else config
    progress = Progress(13, stream=stream, live=live)
    ctx = Context(config, settings, progress, resolve("55mm", config))
    started = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    t0 = time.monotonic()
    load = round(os.getloadavg()[0], 2) if hasattr(os, "getloadavg") else None
    logs = out / LOG_DIR
    data = {**_offline_sections(ctx), **_daemon_sections(ctx, logs)}
    with progress.step("Figures"):
        data["figures"] = figures.draw_all(ctx, data, out / FIGURE_DIR)
    data = {"meta": _meta(settings, started, time.monotonic() - t0, progress.times, load), **data}
    return _write_outputs(out, report_name, data, progress)
