"""``rasidctl tune``: tune a law's own parameters by the documented procedure (rasidctl/studies/tuning.py)."""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

from rasidctl.commands.options import MAX_JOBS, whole_number
from rasidctl.errors import InputError


def add_parser(commands) -> None:
    from rasidctl.studies.tuning import TABLE

    parser = commands.add_parser(
        "tune", help="tune a law's own parameters (differential evolution on the level-3 simulation)",
        description="Minimise the mean log10 tip MSE over the nominal plant, the +15.8 %% tip and the beam's "
        "stiffness +-20 %% (level 3, the drive's PD, the loop's delay predicted over), with no tick at the force "
        "limit and no chattering; "
        "print the tuned: section for rasidctl/config/defaults.yaml or a --config file (docs/tuning.md).",
    )
    parser.add_argument("--controller", required=True, choices=sorted(TABLE), help="the law to tune")
    parser.add_argument("--generations", type=whole_number(1, 1000), default=8, metavar="N",
                        help="differential-evolution generations (default 8)")
    parser.add_argument("--popsize", type=whole_number(2, 100), default=5, metavar="N",
                        help="candidates per generation per parameter (default 5)")
    parser.add_argument("--seed", type=whole_number(0, 2**32 - 1), default=0, metavar="N", help="random seed")
    parser.add_argument("--executor", metavar="SPEC", default="process",
                        help="serial, process (all cores, default) or dask://HOST:PORT")
    parser.add_argument("--jobs", type=whole_number(1, MAX_JOBS), metavar="N", help="worker processes (default: cores)")
    parser.add_argument("--verify", action="store_true",
                        help="then run the tuned law in the loop (rasidctl run --clock lockstep) on the ideal and "
                        "the realistic drive, nominal and +15.8 %% tip; accepted only if every run completes "
                        "within the force limit, else the final population's next best is tried (up to 4; "
                        "with --write: written only when one is accepted)")
    parser.add_argument("--write", metavar="FILE",
                        help="set tuned.<controller> in this YAML file (created if missing; other keys kept)")
    parser.add_argument("--tune-model", action="store_true",
                        help="tune the law's model of the beam too (the shapers' mode, pd's feed-forward mass, a "
                        "tip-mass and a frequency scale of the model-based laws' plant), from its current gains: "
                        "the second round of the shipped tuned: (docs/tuning.md)")
    parser.add_argument("--json", action="store_true", help="print the result as one JSON object")
    parser.set_defaults(run=run)


def tuned_document(law: str, layer: dict) -> dict:
    """``{"tuned": {law: layer}}``: what ``tuned:`` holds for the law."""
    return {"tuned": {law: layer}}


def check_writable(path: str) -> Path:
    """``path`` as a file ``--write`` may replace: a new name in a writable directory, or a regular
    YAML file whose ``tuned:`` (if any) is a mapping — checked before the tuning runs, so a bad
    name costs nothing."""
    from rasidctl.config.files import read_yaml_file

    target = Path(path)
    if target.is_symlink() or (target.exists() and not target.is_file()):
        raise InputError(f"--write {path}: not a regular file")
    parent = target.parent if str(target.parent) else Path(".")
    if not parent.is_dir() or not os.access(parent, os.W_OK):
        raise InputError(f"--write {path}: its directory does not exist or is not writable")
    if target.exists():
        tuned = read_yaml_file(target).get("tuned")
        if tuned is not None and not isinstance(tuned, dict):
            raise InputError(f"--write {path}: its tuned: is not a mapping of laws")
    return target


def write_tuned(path: str, law: str, layer: dict) -> None:
    """Set ``tuned.<law>`` in the YAML file ``path`` (other keys kept, its comments not: the
    file is rewritten by a YAML dumper), atomically, with the file's permissions.

    Raises
    ------
    InputError
        ``path`` is not a regular file (a directory, a device, a symlink), or
        cannot be read or written.
    """
    import stat

    import yaml

    from rasidctl.config.files import read_yaml_file

    target = check_writable(path)
    document = read_yaml_file(target) if target.exists() else {}
    mode = stat.S_IMODE(target.stat().st_mode) if target.exists() else 0o644
    document.setdefault("tuned", {})
    if document["tuned"] is None:
        document["tuned"] = {}
    document["tuned"][law] = layer
    text = yaml.safe_dump(document, sort_keys=False)
    temporary = None
    try:
        fd, temporary = tempfile.mkstemp(prefix=f".{target.name}.", dir=target.parent or ".")
        with os.fdopen(fd, "w", encoding="utf-8") as out:
            out.write(text)
        os.chmod(temporary, mode)
        os.replace(temporary, target)
    except OSError as exc:
        if temporary is not None and os.path.exists(temporary):
            os.unlink(temporary)
        raise InputError(f"--write {path}: {exc.strerror or exc}") from None


def verify(law: str, layer: dict) -> list[dict]:
    """The tuned law in the loop: ``rasidctl run --clock lockstep --config F`` with F holding ``tuned.<law>``,
    on the ideal and the realistic drive (:data:`rasidctl.studies.tuning.VERIFY_RUNS`)."""
    import yaml

    from rasidctl.config import load_config
    from rasidctl.studies.bakeoff import true_values
    from rasidctl.studies.daemon_runs import lockstep_run
    from rasidctl.studies.tuning import VERIFY_RUNS

    config = load_config()  # the truth: the configured plant, not the law's tuned model
    runs = []
    with tempfile.TemporaryDirectory(prefix="rasidctl-tune-") as tmp:
        path = Path(tmp) / "tuned.yaml"
        path.write_text(yaml.safe_dump(tuned_document(law, layer)), encoding="utf-8")
        for profile, plant in VERIFY_RUNS:
            extra = [arg for name, value in true_values(config, plant).items() for arg in ("--true", f"{name}={value:g}")]
            args = ["rasidctl", "run", "--clock", "lockstep", "--controller", law, "--sim-profile", profile,
                    "--config", str(path), *extra, "--json"]
            summary, _ = lockstep_run(args, None, f"tune-{law}-{len(runs)}",
                                      ("exit_code", "exit_reason", "tip_mse_mm2", "peak_force_N"))
            runs.append({"profile": profile, "plant": plant, **summary})
    return runs


def gate(law: str, result: dict) -> None:
    """The acceptance gate over ``result``'s candidates (the final population's best, lowest cost
    first): each runs in the loop (:func:`verify`) until one is accepted, which becomes the result's
    ``best`` and ``layer``; ``result["gate"]`` lists every try, ``result["verified"]`` the runs of the
    accepted one (or of the last tried), ``result["accepted"]`` whether one was."""
    from rasidctl.config import load_config
    from rasidctl.studies.tuning import accepted

    limit = load_config(law=law).actuator.force_limit
    result["gate"] = []
    for candidate in result["candidates"]:
        runs = verify(law, candidate["layer"])
        ok = accepted(runs, limit)
        result["gate"].append({"values": candidate["values"], "cost": candidate["cost"], "accepted": ok,
                               "runs": runs})
        result["verified"], result["accepted"] = runs, ok
        if ok:
            result["best"] = {key: candidate[key] for key in ("values", "cost", "scores")}
            result["layer"] = candidate["layer"]
            return
    result.setdefault("accepted", False)


def _text(result: dict) -> str:
    import yaml

    from rasidctl.reproduce.fmt import g

    lines = [f"rasidctl tune --controller {result['controller']}: {result['evaluations']} candidates, "
             f"{result['generations']} generations, seed {result['seed']} "
             f"(cost: mean log10 tip MSE [mm^2] over {', '.join(result['plants'])})"]
    for key, default, best in zip(result["parameters"], result["default"]["values"], result["best"]["values"]):
        lines.append(f"  {key:24s} {g(default, 4):>10s} -> {g(best, 4)}")
    for label in ("default", "best"):
        part = result[label]
        scores = ", ".join(f"{s['plant']} {g(s.get('tip_mse_mm2'))}" for s in part["scores"])
        lines.append(f"  {label:8s} cost {g(part['cost'], 4)}: tip MSE {scores}")
    for number, attempt in enumerate(result.get("gate", [])[:-1], 1):
        lines.append(f"  candidate {number} (cost {g(attempt['cost'], 4)}) not accepted in the loop: "
                     + ", ".join(f"{run['profile']}/{run['plant']} exit {run['exit_code']} "
                                 f"peak {g(run.get('peak_force_N'))} N" for run in attempt["runs"]))
    for run in result.get("verified", []):
        lines.append(f"  in the loop, {run['profile']} drive, {run['plant']}: exit {run['exit_code']}, "
                     f"tip MSE {g(run.get('tip_mse_mm2'))}, peak {g(run.get('peak_force_N'))} N")
    if "accepted" in result:
        lines.append("  accepted: every run in the loop completed within the force limit" if result["accepted"] else
                     "  NOT accepted: a run in the loop tripped or reached the force limit; keep the current values")
    lines.append(yaml.safe_dump(tuned_document(result["controller"], result["layer"]), sort_keys=False).rstrip())
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from rasidctl.studies.tuning import tune

    if args.write:
        check_writable(args.write)
    result = tune(args.controller, generations=args.generations, popsize=args.popsize, seed=args.seed,
                  executor=args.executor, jobs=args.jobs, model=args.tune_model)
    if args.verify:
        gate(args.controller, result)
    if args.json:  # the result first: a failing --write must not lose minutes of tuning
        from rasidctl.reproduce.context import clean

        print(json.dumps(clean(result), allow_nan=False), flush=True)
    else:
        print(_text(result), flush=True)
    if args.write and result.get("accepted", True):
        write_tuned(args.write, args.controller, result["layer"])
        sys.stderr.write(f"rasidctl tune: wrote tuned.{args.controller} to {args.write}\n")
    elif args.write:
        sys.stderr.write(f"rasidctl tune: tuned.{args.controller} not written to {args.write}: not accepted "
                         "in the loop\n")
    return 0
