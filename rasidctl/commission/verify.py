"""Each law in the loop on the drive: a short move first, then the full one.

A law is **accepted** when both runs complete (exit 0, "trajectory
complete") with no tick at the amplifier's limit and the peak force within
it; the first run that does not ends the law's verification (the drive is
disabled by the run, as every run ends). Runs are scored on the emulator's
ground truth or, on a drive, on the estimate (``scored_on``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable, NamedTuple

from rasidctl.config import load_config
from rasidctl.errors import ExitCode, RasidctlError
from rasidctl.runtime.connection import Device, Emulated
from rasidctl.runtime.job import Outcome, RunHooks, execute, open_recording, plan_job, unstarted
from rasidctl.studies.bakeoff import completed

#: The short move each law makes before the full trajectory (one cycle).
SHORT_MOVE = "10mm"
#: What a stopped run's exit reason begins with (a signal or a stop request: not a verdict on the law).
STOPPED = "stopped by "
#: ... and that of a run a signal ended before it enabled the drive (``signal: SIGINT before …``).
SIGNALLED = "signal: "


def stopping_signal(reason: str) -> str | None:
    """The signal (or stop request) that ended a run, from its exit reason: its controlled stop
    (``stopped by SIGINT``) or before it enabled the drive (``signal: SIGINT before the drive was
    enabled; nothing moved``); ``None`` for any other end."""
    if reason.startswith(STOPPED):
        return reason[len(STOPPED):]
    if reason.startswith(SIGNALLED):
        return reason[len(SIGNALLED):].split(" ", 1)[0]
    return None


class DriveAccess(NamedTuple):
    """The drive every run connects to: the device, or the emulator's settings (each run
    starts its own, with the same true plant, profile and seed: every law on the same machine)."""

    device: str | None
    emulated: Emulated | None = None

    @property
    def embedded(self) -> bool:
        return self.device is None

    def connection(self):
        return Device(self.device) if self.device is not None else self.emulated


class Verification(NamedTuple):
    """One law's verification: the last run it made (the full move's, if it got there)."""

    controller: str
    stage: str  # "short" | "full": the move of the run reported
    exit_code: int
    exit_reason: str
    tip_mse_mm2: float | None
    max_tip_error_mm: float | None
    peak_force_N: float | None
    force_limit_ticks: int
    scored_on: str | None
    record: str | None = None

    def accepted(self, force_limit: float) -> bool:
        """Completed the full move, never at the amplifier's limit: as the bake-off's
        :func:`rasidctl.studies.bakeoff.completed` (its peak below the limit by more than
        :data:`~rasidctl.studies.bakeoff.AT_LIMIT_N`: the drive's PD sub-steps clamp there)."""
        return (self.stage == "full" and self.exit_reason == "trajectory complete"
                and completed(self._asdict(), force_limit))

    @property
    def interrupted(self) -> bool:
        """Its run was stopped by a signal (the commissioning stops too)."""
        return stopping_signal(self.exit_reason) is not None

    def as_dict(self) -> dict:
        return dict(self._asdict())


def _of(controller: str, stage: str, outcome: Outcome) -> Verification:
    summary = outcome.summary
    return Verification(controller, stage, int(outcome.code), str(summary.get("exit_reason")),
                        summary.get("tip_mse_mm2"), summary.get("max_tip_error_mm"), summary.get("peak_force_N"),
                        int(summary.get("force_limit_ticks") or 0), summary.get("scored_on"), outcome.record)


def verify_law(document: dict, source: str, controller: str, trajectory: str, cycles: int | None,
               drive: DriveAccess, record_dir: Path | None = None, record_format: str = "csv",
               progress: Callable[[str], None] = lambda line: None,
               between: Callable[[], None] = lambda: None) -> Verification:
    """One law verified in the loop on the drive: the short move, then the full one.

    Parameters
    ----------
    document : dict
        The law's configuration document (:func:`rasidctl.commission.candidates.commissioned_document`),
        named ``source`` in messages.
    controller : str
        The law.
    trajectory : str
        The full move (a preset, ``<N>mm`` or a CSV file), ``cycles`` of it (``None``: the configuration's).
    drive : DriveAccess
        What each run connects to (a fresh connection per run).
    record_dir : Path, optional
        Keep each run's recording there (``record_format``).
    progress : callable
        Takes one line per run.
    between : callable
        Called before each run, before anything is claimed (the commissioning's signal check: it
        may raise to end the commissioning there).

    Returns
    -------
    Verification
        The last run's (the full move's, if the short one passed). The law's own failure is its
        verdict, never an exception: a refusal (a design the plant cannot stand, a move beyond a
        limit: the pre-motion check) is its exit code, nothing having moved.
    """
    try:
        config = load_config(source, law=controller, document=document)
    except RasidctlError as exc:
        return _of(controller, "short", unstarted(exc.code, f"error: {exc}"))
    result = None
    for stage, move, n in (("short", SHORT_MOVE, 1), ("full", trajectory, cycles)):
        between()  # (before anything is claimed: a stop here leaves no file behind)
        try:
            planned = plan_job(config, move, controller, cycles=n, embedded=drive.embedded)
            recording = (open_recording(planned, record_dir=str(record_dir), fmt=record_format,
                                        stamp=f"commission-{controller}-{stage}") if record_dir is not None else None)
        except RasidctlError as exc:
            return _of(controller, stage, unstarted(exc.code, f"error: {exc}"))
        progress(f"{controller}: {stage} move ({move})")
        result = _of(controller, stage, execute(planned, drive.connection(), recording, RunHooks()))
        if result.exit_code != ExitCode.OK or result.exit_reason != "trajectory complete" or result.interrupted:
            break
        if result.force_limit_ticks:
            break  # (at the amplifier's limit already on the short move: not accepted, no full move)
    return result
