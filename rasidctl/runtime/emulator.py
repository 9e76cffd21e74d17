"""The embedded default: run against ``rasid-sim`` on a pty, score on its truth.

With no ``--device``, ``rasidctl run`` starts the emulator as a child process
(``python -m sim_device``), reads the pty path it prints, drives it, and at
the end stops it (SIGTERM) and scores the run on the emulator's ground-truth
file — the true tip position, not the estimate.

The emulated drive's profile (``rasid-sim --profile``: ``ideal``, the paper's
model, or ``realistic``, a drive with model error -- friction, cogging, a
second beam mode, sensor errors; docs/emulator.md) is passed on its command
line and nowhere else: the host's model is not told about it, and HELLO_ACK
is the same under every profile. ``rasidctl run --sim-profile`` sets it
(:class:`rasidctl.runtime.connection.Emulated`'s ``profile``).
"""

from __future__ import annotations

import csv
import dataclasses
import os
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import yaml

from rasidctl.config import Config
from rasidctl.errors import ExitCode
from rasidctl.runtime.errors import RuntimeStop
from rasidctl.scores import cycle_scores, tip_scores


#: Watchdog of the embedded emulator in realtime mode [ticks].
REALTIME_WATCHDOG_TICKS = 20

#: Link-loss timeout with the embedded emulator, either clock [s] (docs/emulator.md).
EMBEDDED_LINK_TIMEOUT = 0.25


def with_embedded_link_timeout(config: Config) -> Config:
    """``config`` with ``runtime.link_timeout`` at least :data:`EMBEDDED_LINK_TIMEOUT`:
    the emulator is another process on this (possibly shared, freezing) machine,
    and its own stalls of tens of ms are not a lost link (in lockstep too: a
    starved emulator is slow, not gone)."""
    if config.runtime.link_timeout >= EMBEDDED_LINK_TIMEOUT:
        return config
    return dataclasses.replace(config, runtime=dataclasses.replace(config.runtime, link_timeout=EMBEDDED_LINK_TIMEOUT))


class EmbeddedEmulator:
    """A ``rasid-sim`` child process serving a pty.

    ``profile`` is the drive profile (``rasid-sim --profile``). ``drive_gains``
    ``(kp, kd)`` are the PD gains the emulated drive is set up with: those of
    the host's configuration, as a user sets up the drive for the law that
    runs (the handshake checks them like a real drive's); ``None``: the
    emulator's own defaults. ``truth=False`` writes no ground-truth file (a
    long-running service: the file would grow by a row every tick, forever).
    """

    def __init__(self, clock: str = "realtime", true_params=(), faults=(), extra_args=(),
                 profile: str = "ideal", drive_gains: tuple[float, float] | None = None,
                 truth: bool = True, seed: int | None = None) -> None:
        self.clock = clock
        self.seed = seed
        self.truth = truth
        self.profile = profile
        self.drive_gains = drive_gains
        self.true_params = list(true_params)
        self.faults = list(faults)
        self.extra_args = list(extra_args)
        self._dir = tempfile.TemporaryDirectory(prefix="rasidctl-emulator-")
        self.truth_path = Path(self._dir.name) / "truth.csv"
        self.process: subprocess.Popen | None = None
        self.pty: str | None = None
        self.stderr_path = Path(self._dir.name) / "rasid-sim.stderr"

    def start(self, timeout: float = 20.0) -> str:
        """Start the emulator; return the pty path it serves."""
        args = [sys.executable, "-m", "sim_device", "--clock", self.clock, "--profile", self.profile]
        if self.truth:
            args += ["--truth", str(self.truth_path)]
        config = Path(self._dir.name) / "emulator.yaml"
        settings: dict = {}
        if self.clock == "lockstep":
            # a scoring run: the drive waits for every answer (a frozen VM must
            # not make it skip ticks); a stalled host still trips our link check
            settings["clock"] = {"lockstep_timeout": 2.0}
        else:
            # realtime on a shared VM: the machine freezes for tens of ms now and
            # then (docs/emulator.md); a 20 ms watchdog rides out the common ones
            settings["drive"] = {"watchdog_ticks": REALTIME_WATCHDOG_TICKS}
        if self.drive_gains is not None:
            kp, kd = self.drive_gains
            settings.setdefault("drive", {}).update(kp=float(kp), kd=float(kd))
        config.write_text(yaml.safe_dump(settings), encoding="utf-8")
        args += ["--config", str(config)]
        for name, value in self.true_params:
            args += ["--true", f"{name}={value}"]
        for fault in self.faults:
            args += ["--fault", fault]
        if self.seed is not None:
            args += ["--seed", str(int(self.seed))]
        args += self.extra_args
        self._stderr = self.stderr_path.open("wb")
        try:
            self.process = subprocess.Popen(
                args, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=self._stderr,
                start_new_session=True,
            )
        except OSError as exc:
            raise RuntimeStop("emulator", ExitCode.EMULATOR, f"cannot start rasid-sim: {exc}") from None
        import selectors

        with selectors.DefaultSelector() as sel:
            sel.register(self.process.stdout, selectors.EVENT_READ)
            if not sel.select(timeout):
                self.stop()
                raise RuntimeStop("emulator", ExitCode.EMULATOR, f"rasid-sim printed no pty path within {timeout:g} s")
        line = self.process.stdout.readline().decode(errors="replace").strip()
        if not line.startswith("/"):
            code = self.process.poll()
            self.stop()
            raise RuntimeStop(
                "emulator", ExitCode.EMULATOR,
                f"rasid-sim did not start (exit {code}): {self.stderr_text().strip() or line or 'no output'}",
            )
        self.pty = line
        return line

    def running(self) -> bool:
        """The child process is alive."""
        return self.process is not None and self.process.poll() is None

    def stderr_text(self) -> str:
        try:
            return self.stderr_path.read_text(errors="replace")[-2000:]
        except OSError:
            return ""

    def stop(self, timeout: float = 10.0) -> int | None:
        """SIGTERM the emulator and wait; returns its exit code."""
        if self.process is None:
            return None
        if self.process.poll() is None:
            try:
                os.killpg(self.process.pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
            try:
                self.process.wait(timeout)
            except subprocess.TimeoutExpired:
                os.killpg(self.process.pid, signal.SIGKILL)
                self.process.wait(5)
        if self.process.stdout is not None:
            self.process.stdout.close()
        self._stderr.close()
        return self.process.returncode

    def read_truth(self) -> dict[str, np.ndarray] | None:
        if not self.truth_path.exists():
            return None
        with self.truth_path.open(newline="") as handle:
            reader = csv.reader(handle)
            header = next(reader, None)
            rows = [row for row in reader if row]
        if header is None or not rows:
            return None
        data = np.array([[float(v) for v in row] for row in rows if len(row) == len(header)])
        return {name: data[:, i] for i, name in enumerate(header)}

    def cleanup(self) -> None:
        self._dir.cleanup()


def score_on_truth(truth: dict, tick0: int, run_start: int, reference, x0: float, end: int | None = None,
                   cycle_starts=(0,)) -> dict:
    """Tip error of the true tip against the reference over the trajectory.

    ``reference`` is the list of ``(X_d, F_d)`` rows; ``tick0`` the device
    tick of the first enabled sample; ``run_start`` ticks after it the
    trajectory begins; ``end`` (ticks after ``tick0``) where the run left it
    (a trip or a signal), if it did: the stop that follows is not scored.
    ``cycle_starts``: the trajectory's tick where each cycle begins
    (:func:`rasidctl.scores.cycle_scores`: the summary's ``cycles``).
    """
    ticks = truth["tick"].astype(np.int64)
    k = (ticks - tick0) & 0xFFFFFFFF  # the drive's counter wraps
    index = k - run_start
    n = len(reference)
    valid = (index >= 0) & (index < n) & (k < (run_start + n if end is None else end))
    if not np.any(valid):
        return {}
    x2_ref = np.array([row[0][1] for row in reference]) + x0
    error = truth["x2"][valid] - x2_ref[index[valid]]
    return {
        **tip_scores(error),
        "cycles": cycle_scores(error, index[valid], cycle_starts),
        "peak_force_N": float(np.max(np.abs(truth["force"][valid]))),
        "scored_ticks": int(np.count_nonzero(valid)),
    }
