"""``rasidctl reproduce``: the report, its figures, its data and the docs made from it.

One ``reproduce --quick`` run (a real subprocess, as a user runs it) is
shared by the tests of this module; the committed ``docs/results.md`` is
checked against ``docs/results.json`` with the current renderer, and the
README's headline table against the same data.
"""

from __future__ import annotations

import copy
import io
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from rasidctl.cli import main
from rasidctl.method.model import pendulum_state_space
from rasidctl.reproduce.drift import differences
from rasidctl.reproduce.fmt import g
from rasidctl.reproduce.progress import Progress
from rasidctl.reproduce.render import SECTIONS, headline, render
from rasidctl.sim.delay import DelayedSetpointPD
from rasidctl.sim.loop import simulate_config
from rasidctl.sim.plants import SetpointInterpolatingPD
from rasidctl.studies.delay import breaks_at, delay_config, delay_run, split_delay
from rasidctl.method.trajectory import resolve

ROOT = Path(__file__).resolve().parents[3]
DOCS = ROOT / "docs"
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
IMAGE_LINK = re.compile(r"!\[[^\]]*\]\(([^)]+\.png)\)")
#: Cell texts a complete report never shows in a table.
BROKEN_CELLS = ("nan", "None", "inf", "failed (", "not drawn")


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    """``rasidctl reproduce --quick`` into a temporary directory."""
    out = tmp_path_factory.mktemp("reproduce")
    proc = subprocess.run(
        [sys.executable, "-m", "rasidctl", "reproduce", "--quick", "--out", str(out)],
        capture_output=True, text=True, timeout=600, stdin=subprocess.DEVNULL,
    )
    report = (out / "report.md").read_text(encoding="utf-8") if (out / "report.md").exists() else ""
    data = json.loads((out / "results.json").read_text(encoding="utf-8")) if (out / "results.json").exists() else {}
    return {"proc": proc, "out": out, "report": report, "data": data}


def tables(markdown: str) -> list[list[list[str]]]:
    """Every markdown table as rows of cells (header first, rule dropped)."""
    found, current = [], []
    for line in markdown.splitlines() + [""]:
        if line.startswith("|"):
            current.append([cell.strip() for cell in line.strip().strip("|").split("|")])
        elif current:
            found.append([row for row in current if not all(set(c) <= set("-:") for c in row)])
            current = []
    return found


def assert_valid_png(path: Path) -> None:
    assert path.read_bytes()[:8] == PNG_SIGNATURE, f"{path.name} is not a PNG"
    with Image.open(path) as image:
        image.verify()
    with Image.open(path) as image:
        assert image.format == "PNG" and min(image.size) >= 200, f"{path.name}: {image.size}"
        assert np.asarray(image.convert("L")).std() > 1.0, f"{path.name} is blank"


# --- the quick report --------------------------------------------------------


def test_quick_report_exits_0_and_writes_report_data_and_figures(quick):
    assert quick["proc"].returncode == 0, quick["proc"].stderr[-2000:]
    assert quick["report"].startswith("# Results: paper vs rasidctl")
    assert quick["data"]["meta"]["mode"] == "quick"
    assert quick["proc"].stdout.strip().endswith("s"), quick["proc"].stdout


def test_quick_report_states_its_wall_time(quick):
    """(How long it takes is measured, not asserted: this machine is shared.)"""
    wall = quick["data"]["meta"]["wall_time_s"]
    assert 0 < wall
    assert f"{g(wall)} s wall time" in quick["report"]


def test_quick_report_has_every_section_in_order(quick):
    positions = [quick["report"].find(heading) for heading in SECTIONS]
    assert all(p >= 0 for p in positions), [h for h, p in zip(SECTIONS, positions) if p < 0]
    assert positions == sorted(positions)


def test_every_table_of_the_quick_report_is_complete(quick):
    found = tables(quick["report"])
    assert len(found) == 16  # headline, Table 1, model, S/α/β, levels, Figure 6 sweep, Table 3, laws, HIL, margin,
    #                          2 bake-off (quick: no mis-set shapers), 2 delay, steps
    for rows in found:
        header = rows[0]
        assert len(rows) >= 2, f"table without rows: {header}"
        for row in rows[1:]:
            assert len(row) == len(header), row
            assert all(cell for cell in row), f"empty cell in {row}"
            assert not any(bad in cell for cell in row for bad in BROKEN_CELLS), row


def test_every_figure_of_the_quick_report_exists_and_is_a_valid_png(quick):
    links = IMAGE_LINK.findall(quick["report"])
    assert len(links) == 9 and len(set(links)) == 9
    for link in links:
        assert_valid_png(quick["out"] / link)
    assert sorted(p.name for p in (quick["out"] / "figures").iterdir()) == sorted(Path(x).name for x in links)


def test_quick_report_is_its_results_json_rendered(quick):
    assert render(quick["data"]) == quick["report"]


def test_quick_hil_ran_every_law_and_tip_mass_to_completion(quick):
    hil = quick["data"]["hil"]
    assert [law["controller"] for law in hil["laws"]] == ["pd-paper", "vsc-paper", "lqr", "vsc"]
    assert hil["masses"] == [2.55, 2.818, 2.953]
    runs = [run for law in hil["laws"] for run in law["runs"]] + hil["vsc_reaching_rate_1"]
    assert len(runs) == 15
    assert all(run["exit_code"] == 0 and run["tip_mse_mm2"] > 0 for run in runs), runs


def test_the_default_reaching_rate_keeps_its_margin_from_a_lighter_to_a_much_heavier_tip(quick):
    """The reason for the default λ: in the loop it completes with force to
    spare at 85 % and 135 % of the design's tip mass (the quick grid)."""
    margin = quick["data"]["margin"]
    assert margin["factors"] == [0.85, 1.35]
    (default,) = [row for row in margin["rows"] if row["reaching_rate"] == margin["default_rate"]]
    for run in default["runs"]:
        assert run["exit_code"] == 0, run
        assert run["peak_force_N"] < 90.0 and run["tip_mse_mm2"] < 0.01, run
    assert "**0.3 (default)**" in quick["report"]


def test_progress_shows_each_step_once_with_its_time(quick):
    lines = [line for line in quick["proc"].stderr.splitlines() if line.startswith("[")]
    assert [int(re.match(r"\[(\d+)/13\]", line).group(1)) for line in lines] == list(range(1, 14))
    assert all(re.search(r" … \d+\.\d s$", line) for line in lines), lines


def test_quick_identify_finds_table1s_frequency_and_the_23hz_beams_design_beats_table1s(quick):
    machines = {m["machine"]: m for m in quick["data"]["identify"]["machines"]}
    table1, beam = machines["table1"], machines["paper-23hz"]
    assert table1["identify"]["exit_code"] == 0 and beam["identify"]["exit_code"] == 0
    assert table1["identify"]["clamped_frequency_hz"] == pytest.approx(31.94, abs=0.1)
    assert beam["identify"]["clamped_frequency_hz"] == pytest.approx(23.0, abs=0.1)
    runs = beam["runs"]
    assert runs["identified"]["exit_code"] == 0
    assert runs["table1"]["exit_code"] != 0 or runs["table1"]["tip_mse_mm2"] > 10 * runs["identified"]["tip_mse_mm2"]
    assert "## Identifying the beam" in quick["report"] and "reports the beam it measures" in quick["report"]


def test_quick_hil_numbers_are_those_of_the_run_command(quick):
    proc = subprocess.run(
        [sys.executable, "-m", "rasidctl", "run", "--clock", "lockstep", "--controller", "vsc", "--true", "m2=2.953",
         "--json"], capture_output=True, text=True, timeout=300, stdin=subprocess.DEVNULL,
    )
    direct = json.loads(proc.stdout)
    vsc = next(law for law in quick["data"]["hil"]["laws"] if law["controller"] == "vsc")
    assert vsc["runs"][2]["tip_mse_mm2"] == direct["tip_mse_mm2"]
    assert vsc["runs"][2]["max_tip_error_mm"] == direct["max_tip_error_mm"]


def test_quick_offline_numbers_are_those_of_the_listed_commands(quick, capsys):
    assert main(["simulate", "--level", "1", "--q", "0,1,0", "--r", "1", "--json"]) == 0
    level1 = json.loads(capsys.readouterr().out)
    assert quick["data"]["offline"]["level1_initial"]["max_tip_error_mm"] == level1["max_tip_error_mm"]
    assert main(["simulate", "--level", "3", "--pd-model", "rasid", "--controller", "lqr", "--true", "m2=2.818",
                 "--json"]) == 0
    lqr = json.loads(capsys.readouterr().out)
    row = next(law for law in quick["data"]["laws"]["laws"] if law["controller"] == "lqr")
    assert row["runs"][1]["tip_mse_mm2"] == lqr["tip_mse_mm2"]
    assert main(["design", "--compare-paper"]) == 0
    assert capsys.readouterr().out.strip() in quick["report"]


def test_quick_delay_study_shows_where_each_law_breaks(quick):
    curves = {(c["controller"], c["compensate"]): c for c in quick["data"]["delay"]["loop"]["curves"]}
    assert curves[("vsc-paper", False)]["breaks_at_ms"] == 1.0  # one tick ignored: unstable
    assert curves[("vsc", True)]["breaks_at_ms"] is None  # predicted over: holds to 3 ms
    assert all(run["max_tip_error_mm"] < 0.2 for run in curves[("vsc", True)]["runs"])


# --- the committed docs ------------------------------------------------------


def test_docs_results_md_is_the_full_report_rendered_from_docs_results_json():
    data = json.loads((DOCS / "results.json").read_text(encoding="utf-8"))
    assert data["meta"]["mode"] == "full"
    assert render(data) == (DOCS / "results.md").read_text(encoding="utf-8"), (
        "docs/results.md is not docs/results.json rendered by the current renderer: "
        "run `rasidctl reproduce --out docs --report results.md`")


def test_docs_results_match_a_fresh_quick_run_in_every_section_the_modes_share(quick):
    """The committed numbers are what the code gives now, within the drift a CPU or a
    library release makes (:mod:`rasidctl.reproduce.drift`: 1e-4 relative on a smooth
    run, 15 % and counts within 25 % or 3 on a run at the force limit; Table 3, delay
    and realtime differ by mode or run).

    In the loop only the four laws' rows are compared: the force-limited
    ``λ = 1`` variant is the run that a starved CPU can change
    (``rasidctl/reproduce/hil_section.py``).
    """
    docs = json.loads((DOCS / "results.json").read_text(encoding="utf-8"))
    hint = "docs/results.md is stale; run `rasidctl reproduce --out docs --report results.md`"
    found = []
    for section in ("model", "design", "offline", "effort", "laws"):
        found += differences(docs[section], quick["data"][section], section)
    found += differences(docs["hil"]["laws"], quick["data"]["hil"]["laws"], "hil/laws")
    assert not found, f"{hint}\n" + "\n".join(found[:8])


def test_the_drift_rule_allows_rounding_and_a_clamp_a_tick_apart_and_nothing_more():
    smooth = {"tip_mse_mm2": 0.0134, "switches": 976, "saturated_ticks": 0}
    assert differences(smooth, {**smooth, "tip_mse_mm2": 0.0134 * (1 + 1e-6)}) == []
    assert differences(smooth, {**smooth, "tip_mse_mm2": 0.0134 * (1 + 1e-3)})  # a real change
    assert differences(smooth, {**smooth, "switches": 975})  # a smooth run's counts are exact
    limited = {**smooth, "saturated_ticks": 8}
    assert differences(limited, {**limited, "saturated_ticks": 6, "switches": 966,
                                 "tip_mse_mm2": 0.0134 * 1.1}) == []  # measured: another CPU
    assert differences(limited, {**limited, "saturated_ticks": 20})
    assert differences(limited, {**limited, "tip_mse_mm2": 0.0134 * 1.3})
    # the limit marks the run it belongs to, not its neighbours
    assert differences([limited, smooth], [{**limited, "saturated_ticks": 6}, {**smooth, "switches": 975}])
    # structure, texts and missing values are exact
    assert differences({"a": 1}, {"b": 1}) and differences([1], [1, 2])
    assert differences({"exit_reason": "x"}, {"exit_reason": "y"}) and differences({"v": None}, {"v": 0.0})
    assert differences({"ok": True}, {"ok": 1})


def test_docs_bakeoff_has_the_quick_bakeoffs_numbers_in_the_cells_both_ran(quick):
    """Every quick bake-off cell is in the committed full bake-off with the same tip MSE
    (within 5 %: these runs go two at a time, and a loaded machine can move a lockstep
    start by a tick, `rasidctl/studies/daemon_runs.py`)."""
    def by_cell(data):
        return {tuple(sorted((k, str(v)) for k, v in r["cell"].items())): r for r in data["bakeoff"]["runs"]}

    docs = by_cell(json.loads((DOCS / "results.json").read_text(encoding="utf-8")))
    fresh = by_cell(quick["data"])
    assert len(fresh) == 16 and set(fresh) <= set(docs)
    for key, run in fresh.items():
        assert run["exit_code"] == docs[key]["exit_code"], key
        if run["tip_mse_mm2"] is not None:
            assert run["tip_mse_mm2"] == pytest.approx(docs[key]["tip_mse_mm2"], rel=0.05), key


def test_quick_bakeoff_ratio_is_ours_over_the_best_completed_competitor_in_each_column(quick):
    b = quick["data"]["bakeoff"]
    assert [(c["profile"], c["plant"]) for c in b["columns"]] == [
        (p, m) for p in ("ideal", "realistic") for m in ("nominal", "m2 +15.8 %")]
    for column in b["columns"]:
        here = [r for r in b["runs"] if r["cell"]["profile"] == column["profile"]
                and r["cell"]["plant"] == column["plant"]]
        ours = next(r for r in here if r["cell"]["controller"] == "vsc")
        rivals = [r for r in here if r["cell"]["controller"] != "vsc" and r["exit_code"] == 0
                  and not r["force_limit_ticks"] and r["peak_force_N"] < 99.9]
        best = min(rivals, key=lambda r: r["tip_mse_mm2"])
        assert column["best"] == best["cell"]["controller"]
        assert column["ratio"] == ours["tip_mse_mm2"] / best["tip_mse_mm2"]
    assert b["goal_met"] == all(c["ratio"] <= 0.5 for c in b["columns"])


#: The bake-off's ratios, pinned (the committed full bake-off of 2026-12-24, each law with its `tuned:` section):
#: (profile, plant error) → ({law: its tip MSE ÷ ours}, our tip MSE [mm²]).
PINNED_BAKEOFF = {
    ("ideal", "nominal"): ({"lqr": 0.923, "ff": 563.0, "shaper-zv": 835}, 1.22e-7),
    ("realistic", "nominal"): ({"lqr": 0.927, "ff": 7.84, "shaper-zv": 75.8}, 1.68e-5),
    ("ideal", "m2 +15.8 %"): ({"lqr": 0.915, "ff": 0.00967, "shaper-zv": 0.125}, 4.84e-5),
    ("realistic", "m2 +15.8 %"): ({"lqr": 0.807, "ff": 1.17, "shaper-zv": 17.6}, 7.32e-5),
}


@pytest.mark.parametrize("column", list(PINNED_BAKEOFF), ids=lambda c: f"{c[0]}-{c[1]}")
def test_the_quick_bakeoff_keeps_each_laws_mse_relative_to_ours_in_a_15_percent_band(quick, column):
    """The daemon against the emulator (the quick report's lockstep runs): a regression in any law —
    ours or a competitor's, the estimator, the realistic drive, a tuned value — moves a ratio out of
    its band (±15 %; lockstep moves by one start tick on a loaded machine, ≈ 2 %)."""
    ratios, ours_mse = PINNED_BAKEOFF[column]
    runs = {r["cell"]["controller"]: r for r in quick["data"]["bakeoff"]["runs"]
            if (r["cell"]["profile"], r["cell"]["plant"]) == column and r["cell"]["misset"] is None}
    ours = runs["vsc"]
    assert ours["exit_code"] == 0 and ours["peak_force_N"] < 100.0, ours
    assert ours["tip_mse_mm2"] == pytest.approx(ours_mse, rel=0.2)
    for law, pinned in ratios.items():
        assert runs[law]["exit_code"] == 0, runs[law]
        assert runs[law]["tip_mse_mm2"] / ours["tip_mse_mm2"] == pytest.approx(pinned, rel=0.15), law


def test_docs_figures_of_the_results_page_exist_and_are_valid_pngs():
    links = IMAGE_LINK.findall((DOCS / "results.md").read_text(encoding="utf-8"))
    assert len(links) == 9
    for link in links:
        assert_valid_png(DOCS / link)


def test_readme_shows_the_headline_table_of_the_docs_report():
    data = json.loads((DOCS / "results.json").read_text(encoding="utf-8"))
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert headline(data) in readme, "README's results table is not headline(docs/results.json)"
    assert "(docs/results.md)" in readme


# --- errors ------------------------------------------------------------------


def test_unwritable_out_is_one_line_and_exit_2(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert main(["reproduce", "--quick", "--out", str(blocker / "report")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "cannot write to" in err and "Traceback" not in err


def test_report_name_with_a_directory_is_refused_with_exit_2(tmp_path, capsys):
    assert main(["reproduce", "--out", str(tmp_path), "--report", "../report.md"]) == 2
    assert "--report must be a file name" in capsys.readouterr().err


def test_missing_matplotlib_is_one_line_naming_the_extra_and_exit_2(tmp_path):
    code = ("import sys; sys.modules['matplotlib'] = None\n"
            "from rasidctl.cli import main\n"
            f"sys.exit(main(['reproduce', '--quick', '--out', {str(tmp_path)!r}]))\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "rasidctl[plot]" in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "results.json").exists()  # refused before any work


# --- the renderer and the progress display -----------------------------------


def test_a_failed_daemon_run_is_reported_as_failed_not_as_numbers(quick):
    data = copy.deepcopy(quick["data"])
    run = data["hil"]["laws"][3]["runs"][1]
    run.update(exit_code=21, exit_reason="fault: watchdog", tip_mse_mm2=None, max_tip_error_mm=None)
    text = render(data)
    assert "failed (exit 21: fault: watchdog)" in text
    assert "**1 run(s) failed** (vsc)" in text


def test_numbers_use_short_exponents_and_a_dash_for_missing():
    assert g(3.1622776e-7, 2) == "3.2e-7"
    assert g(10000.36, 3) == "1e4"
    assert g(0.0843338) == "0.0843"
    assert g(None) == "—"


def test_progress_rewrites_the_live_line_and_ends_each_step_with_its_time():
    stream = io.StringIO()
    progress = Progress(2, stream=stream, live=True)
    with progress.step("first"):
        progress.update("3/12 runs")
    with progress.step("second"):
        pass
    text = stream.getvalue()
    assert "\r\033[K[1/2] first … 3/12 runs (" in text
    assert re.search(r"\r\033\[K\[1/2\] first … \d+\.\d s\n", text)
    assert text.endswith(" s\n") and "[2/2] second" in text


def test_progress_off_a_terminal_writes_only_the_final_lines():
    stream = io.StringIO()
    progress = Progress(1, stream=stream, live=False)
    with progress.step("only"):
        progress.update("ignored")
    assert re.fullmatch(r"\[1/1\] only … \d+\.\d s\n", stream.getvalue())


# --- the fractional delay (rasidctl/sim/delay.py, rasidctl/studies/delay.py) --


def _plants(config, delay_substeps):
    args = (pendulum_state_space(config.plant), config.pd, config.rates.control_period, config.rates.pd_substeps,
            config.actuator.force_limit, config.sensors.encoder_resolution)
    return SetpointInterpolatingPD(*args), DelayedSetpointPD(*args, delay_substeps=delay_substeps)


def test_delayed_plant_without_delay_is_the_drive_pd_plant(default_config):
    plain, delayed = _plants(default_config, 0)
    rng = np.random.default_rng(3)
    for plant in (plain, delayed):
        plant.reset((0.0, 0.0, 0.0, 0.0))
    for r in np.cumsum(rng.normal(0.0, 2e-5, 200)):
        assert plain.advance(0.0, float(r)) == delayed.advance(0.0, float(r))


def test_delayed_setpoint_path_is_the_undelayed_path_shifted_by_the_delay(default_config):
    n = default_config.rates.pd_substeps
    for m in (1, 3, 7):
        _, plant = _plants(default_config, m)
        plant.reset((0.0, 0.0, 0.0, 0.0))
        targets = [1e-4 * k * k for k in range(1, 8)]
        delayed, undelayed, previous = [], [], 0.0
        for r in targets:
            delayed += plant.setpoint_path(r)
            undelayed += [previous + (r - previous) * j / n for j in range(1, n + 1)]
            previous = r
            plant.advance(0.0, r)
        assert np.allclose(delayed[m:], undelayed[:-m], rtol=0, atol=1e-15), m


def test_delay_is_split_into_whole_ticks_and_pd_substeps():
    assert split_delay(0.0, 1000.0, 10) == (0, 0)
    assert split_delay(0.0025, 1000.0, 10) == (2, 5)
    assert split_delay(0.003, 1000.0, 10) == (3, 0)
    assert split_delay(0.0003, 1000.0, 10) == (0, 3)


def test_delay_run_with_whole_ticks_is_the_level3_simulation_of_those_config_keys(default_config):
    trajectory = resolve("55mm", default_config, cycles=1)
    for controller, delay, compensate in (("vsc", 0.002, True), ("vsc-paper", 0.001, False)):
        ours = delay_run(default_config, trajectory, controller, delay, compensate, default_config.plant)
        config = delay_config(default_config, round(delay * 1000), compensate)
        reference = simulate_config(config, 3, trajectory, pd_model="rasid", controller=controller).metrics
        assert ours["tip_mse_mm2"] == reference["tip_mse_mm2"]
        assert ours["max_tip_error_mm"] == reference["max_tip_error_mm"]


def test_breaks_at_is_the_first_delay_reaching_the_threshold():
    runs = [{"delay_ms": d, "max_tip_error_mm": e, "diverged": False}
            for d, e in ((0, 0.2), (0.5, 0.9), (1, 1.0), (1.5, 0.3))]
    assert breaks_at(runs) == 1
    assert breaks_at(runs[:2]) is None
    assert breaks_at([{"delay_ms": 2.0, "max_tip_error_mm": 0.1, "diverged": True}]) == 2.0



def test_a_lockstep_run_is_repeated_only_after_a_lost_link(monkeypatch, tmp_path):
    from rasidctl.studies import daemon_runs

    codes = iter([20, 20, 0])
    monkeypatch.setattr(daemon_runs, "daemon_run", lambda args, log_dir, name, keys=None: {"exit_code": next(codes)})
    assert daemon_runs.lockstep_run(["rasidctl", "run"], tmp_path, "x") == ({"exit_code": 0}, 3)
    monkeypatch.setattr(daemon_runs, "daemon_run", lambda args, log_dir, name, keys=None: {"exit_code": 22})
    assert daemon_runs.lockstep_run(["rasidctl", "run"], tmp_path, "x") == ({"exit_code": 22}, 1)
    monkeypatch.setattr(daemon_runs, "daemon_run", lambda args, log_dir, name, keys=None: {"exit_code": 20})
    assert daemon_runs.lockstep_run(["rasidctl", "run"], tmp_path, "x") == ({"exit_code": 20}, daemon_runs.ATTEMPTS)


def test_the_quick_report_commissions_its_column_and_shows_the_shipped_commissioned_and_oracle_bests(quick):
    """The commissioned and oracle rows (issue 27): the heavier tip's column commissioned on both
    drives, the chosen law the accepted one of least tip MSE, the oracle a run of every model-based law."""
    b = quick["data"]["bakeoff"]
    c = b["commissioned"]
    assert [(r["profile"], r["plant_error"]) for r in c["commissions"]] == [("ideal", "m2 +15.8 %"),
                                                                      ("realistic", "m2 +15.8 %")]
    for result in c["commissions"]:
        accepted = [law for law in result["laws"] if law["accepted"]]
        assert result["chosen"] == min(accepted, key=lambda law: law["tip_mse_mm2"])["controller"]
    assert {(r["profile"], r["controller"]) for r in c["oracles"]} == {
        (p, law) for p in ("ideal", "realistic") for law in ("ff", "lqr", "vsc")}
    report = quick["report"]
    assert "`lqr`, commissioned" in report and "`vsc`, oracle" in report and "**best oracle (the limit)**" in report
