"""``rasidctl commission`` as a subprocess on the lockstep realistic emulator (the true plant not told
to the host): the tests' handle, run to its end or signalled at a line of its stderr."""

from __future__ import annotations

import json
import os
import subprocess
import sys

DRIVE = ["--emulator", "--clock", "lockstep", "--sim-profile", "realistic", "--true", "m2=2.953"]
RASIDCTL = [sys.executable, "-m", "rasidctl"]


def commission(*args, timeout=600):
    """``rasidctl commission`` on the drive above; ``(code, --json object or None, stderr)``."""
    done = subprocess.run(RASIDCTL + ["commission", *DRIVE, *args], capture_output=True, text=True,
                          timeout=timeout, stdin=subprocess.DEVNULL)
    return done.returncode, (json.loads(done.stdout) if done.stdout.startswith("{") else None), done.stderr


def identify_into(record_dir, timeout=300) -> list:
    """``rasidctl identify`` on the drive above, its two experiments kept in ``record_dir``; the
    ``--from``/``--validate`` flags that make a commissioning identify from them (no experiment)."""
    done = subprocess.run(RASIDCTL + ["identify", *DRIVE, "--record-dir", str(record_dir)], capture_output=True,
                          text=True, timeout=timeout, stdin=subprocess.DEVNULL)
    assert done.returncode == 0, done.stderr[-2000:]
    return kept(record_dir)


def kept(record_dir) -> list:
    """``--from``/``--validate`` of the identification experiments kept in ``record_dir``."""
    from pathlib import Path

    (estimation,) = sorted(Path(record_dir).glob("identify-*-estimation.csv"))
    (validation,) = sorted(Path(record_dir).glob("identify-*-validation.csv"))
    return ["--from", str(estimation), "--validate", str(validation)]


def signalled_at(args, at, sig, timeout=120) -> tuple[int, str]:
    """``rasidctl commission`` with ``args``, sent ``sig`` at the first stderr line for which ``at(line)``
    holds; ``(code, stderr)``."""
    proc = subprocess.Popen(RASIDCTL + ["commission", *DRIVE, *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL)
    lines = []
    for line in proc.stderr:
        lines.append(line)
        if at(line):
            os.kill(proc.pid, sig)
            break
    _, rest = proc.communicate(timeout=timeout)
    return proc.returncode, "".join(lines) + rest


def run_ends(stderr: str) -> list:
    """The ``run end`` log lines of every run the commissioning made."""
    return [json.loads(line) for line in stderr.splitlines() if line.startswith("{") and '"run end"' in line]
