"""Run an identification experiment on the drive, through the daemon.

The experiment is a run of the ``pd-paper`` law (the target sent straight
to the drive's PD, no feedback from the host) along the excitation, so
everything a run has, it has: the handshake and the check of the drive's
constants, the motion check against the drive's absolute travel before
ENABLE, every monitor (a trip ends it in a controlled stop), the drive's
plan over a host stall, and a recording with its frame log, from which
:mod:`rasidctl.identify.data` reads the experiment. The excitation is also
written as a trajectory CSV beside the recording (``<name>.excitation.csv``)
and the frame log names that file, so ``rasidctl replay`` replays the
experiment like any run.

One monitor is off during an experiment: the estimator's outlier count
(``runtime.outlier_limit`` is set to 1). It compares the sensors with the
*nominal* model's predictions, and a beam that differs from its nominal
values, shaken at its resonance, is exactly what it would call outliers;
the law uses no estimate. Every other monitor stays (base following,
travel, speed, saturation, the sensors' plausibility, the link).
"""

from __future__ import annotations

import csv
import dataclasses
import os
from dataclasses import dataclass
from pathlib import Path

from rasidctl.config import Config
from rasidctl.errors import ExitCode
from rasidctl.identify.errors import IdentifyError
from rasidctl.identify.excitation import Excitation
from rasidctl.method.trajectory import from_csv
from rasidctl.files.writing import create_exclusive

#: The law an experiment runs: the target straight to the drive's PD.
EXPERIMENT_LAW = "pd-paper"


@dataclass
class ExperimentRun:
    """A finished experiment: its recording (CSV; the frame log beside it) and the run's summary."""

    recording: Path
    summary: dict


def write_excitation_csv(excitation: Excitation, path: Path) -> Path:
    """The excitation as a ``t,x_d,v_d,a_d`` CSV (created exclusively), read back as the run's trajectory.

    The values are written with ``repr``, so :func:`rasidctl.method.trajectory.from_csv`
    gives back the same samples bit for bit.
    """
    seg = excitation.trajectory.segments
    fd = create_exclusive(path)
    with os.fdopen(fd, "w", newline="") as out:
        writer = csv.writer(out)
        writer.writerow(("t", "x_d", "v_d", "a_d"))
        for row in zip(seg.t0, seg.p0, seg.v0, seg.a0):
            writer.writerow([float.__repr__(float(v)) for v in row])
    return path


def run_experiment(config: Config, excitation: Excitation, recording: Path, *, connection,
                   keep: bool = True) -> ExperimentRun:
    """Run ``excitation`` on the drive (a :mod:`rasidctl.runtime.connection`: a device or the
    embedded emulator), recorded in ``recording`` (its frame log beside it); ``keep``: the
    recording stays (``--record-dir``), else it is in a folder the caller removes (a failure's
    message then does not name it).

    Raises
    ------
    IdentifyError
        The run did not complete (a trip, a refused motion, no drive): the
        message carries the run's exit reason; ``code`` is the run's exit code.
    """
    from rasidctl.runtime.connection import Emulated
    from rasidctl.runtime.job import execute, open_recording, plan_job

    recording = Path(recording)
    config = dataclasses.replace(config, runtime=dataclasses.replace(config.runtime, outlier_limit=1.0))
    csv_path = write_excitation_csv(excitation, recording.with_name(recording.stem + ".excitation.csv"))
    trajectory = from_csv(csv_path, rate_hz=config.rates.control_hz)
    planned = plan_job(config, trajectory, EXPERIMENT_LAW, embedded=isinstance(connection, Emulated),
                       motion=excitation.motion, trajectory_text=str(csv_path))
    outcome = execute(planned, connection, open_recording(planned, str(recording)))
    summary = outcome.summary
    if outcome.code != ExitCode.OK or summary.get("exit_reason") != "trajectory complete":
        kept = f"its recording is {recording}" if keep else "its recording was not kept (--record-dir keeps it)"
        error = IdentifyError(f"the experiment did not complete: {summary.get('exit_reason')} "
                              f"(code {outcome.code}); {kept}")
        error.code = outcome.code if outcome.code != ExitCode.OK else ExitCode.IDENTIFY
        error.exit_reason = str(summary.get("exit_reason"))  # (a signal's stop: "stopped by SIGTERM")
        raise error
    return ExperimentRun(recording=recording, summary=summary)
