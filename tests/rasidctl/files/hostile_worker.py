"""Run ``rasidctl.cli.main(argv)`` in a long-lived worker process with real bounds.

The hostile-file tests and the fuzz need each example to run as the command
line runs it, but starting Python, numpy, scipy and matplotlib for every
example would cost a second each.  So one worker process imports them once
and then serves examples fed over a pipe, one JSON line each:

* its address space is limited with ``resource.setrlimit(RLIMIT_AS)``, so an
  example that tries to allocate gigabytes fails (a ``MemoryError`` is
  reported as a crash) instead of exhausting the machine;
* the parent waits for each reply at most ``timeout`` seconds (generous:
  hang detection, not a speed assertion), then kills the worker, reports a
  hang and starts a new one;
* each reply carries the exit code, the whole stderr, the wall time and the
  example's peak RSS (``VmHWM`` after resetting it through
  ``/proc/self/clear_refs``; Linux >= 4.0).

Python warnings are shown every time (``simplefilter("always")``) so that a
RuntimeWarning is a line on stderr in every example, as it is in a fresh
process.  Output the libraries write to file descriptors 1 and 2 directly
(not through ``sys.stdout``/``sys.stderr``) is discarded.

Run as a script, this module is the worker: ``python hostile_worker.py LIMIT``.
"""

from __future__ import annotations

import json
import os
import select
import subprocess
import sys
import time
from dataclasses import dataclass

#: Address-space limit of the worker [bytes].  About 300 MB are mapped after
#: the imports; planning the longest trajectory allowed (600 s of the model
#: reference) peaks at about 1 GB resident.
MEMORY_LIMIT = 3 * 1024**3
#: Seconds an example may take before it counts as a hang (the longest
#: allowed trajectory plans in 10-30 s on a loaded two-core machine).
TIMEOUT = 180.0
#: Seconds the worker may take to import everything and say it is ready.
START_TIMEOUT = 180.0


@dataclass
class Result:
    """What one example did."""

    argv: list
    code: int | None = None
    stderr: str = ""
    stdout: str = ""
    seconds: float = 0.0
    peak_rss_kb: int = 0
    crash: str | None = None  # an exception escaped main(): its traceback
    hang: bool = False  # no reply within the timeout: the worker was killed
    died: bool = False  # the worker exited (e.g. a signal) without replying

    @property
    def stderr_lines(self) -> list:
        return self.stderr.splitlines()

    def problems(self, allowed=(0, 2, 3), max_line=1000) -> list:
        """Every way this result breaks the rule (an empty list: it kept it).

        The rule: exit with a code in ``allowed``; 2 or 3 with exactly one
        stderr line; never a traceback or a Python warning; no stderr line
        longer than ``max_line`` characters (a message quotes ~80 characters
        of a value, not the value).
        """
        found = []
        if self.hang:
            found.append(f"hang: no answer within {TIMEOUT:g} s")
        if self.died:
            found.append("the worker process died")
        if self.crash:
            found.append(f"exception escaped main(): {self.crash[-600:]}")
        if not (self.hang or self.died or self.crash):
            if self.code not in allowed:
                found.append(f"exit code {self.code}, expected one of {allowed}")
            if self.code in (2, 3) and (len(self.stderr_lines) != 1 or not self.stderr.endswith("\n")):
                found.append(f"exit {self.code} with {len(self.stderr_lines)} stderr lines")
            if "Traceback" in self.stderr:
                found.append("a traceback on stderr")
            if "Warning:" in self.stderr:
                found.append("a Python warning on stderr")
            if any(len(line) > max_line for line in self.stderr_lines):
                found.append(f"a stderr line longer than {max_line} characters")
        return found

    def describe(self) -> str:
        argv = [a if len(a) < 200 else a[:200] + "..." for a in map(str, self.argv)]
        return (f"argv={argv} code={self.code} seconds={self.seconds:.2f} peak_rss_kb={self.peak_rss_kb} "
                f"stderr={self.stderr[:600]!r}")


class Worker:
    """The parent's handle on one worker process (restarted after a hang or crash)."""

    def __init__(self, memory_limit: int = MEMORY_LIMIT, timeout: float = TIMEOUT, cwd: str | None = None):
        self.memory_limit = memory_limit
        self.timeout = timeout
        self.cwd = cwd
        self.proc: subprocess.Popen | None = None
        self.restarts = 0

    def __enter__(self) -> "Worker":
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def start(self) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, os.path.abspath(__file__), str(self.memory_limit)],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, cwd=self.cwd,
        )
        line = self._read_line(START_TIMEOUT)
        if line != b"ready\n":
            self.close()
            raise RuntimeError(f"the worker did not start: {line!r}")

    def close(self) -> None:
        if self.proc is not None:
            if self.proc.poll() is None:
                self.proc.kill()
            self.proc.wait(timeout=30)
            for pipe in (self.proc.stdin, self.proc.stdout):
                pipe.close()
            self.proc = None

    def _read_line(self, timeout: float) -> bytes | None:
        """One line from the worker, b"" at its end, None after ``timeout`` s."""
        assert self.proc is not None
        ready, _, _ = select.select([self.proc.stdout], [], [], timeout)
        if not ready:
            return None
        return self.proc.stdout.readline()

    def _restart(self) -> None:
        self.close()
        self.restarts += 1
        self.start()

    def run(self, argv: list) -> Result:
        """Run ``rasidctl`` with ``argv`` in the worker and report what happened."""
        if self.proc is None or self.proc.poll() is not None:
            self._restart()
        result = Result(argv=list(argv))
        try:
            self.proc.stdin.write(json.dumps({"argv": list(argv)}).encode() + b"\n")
            self.proc.stdin.flush()
        except BrokenPipeError:
            result.died = True
            self._restart()
            return result
        line = self._read_line(self.timeout)
        if line is None:
            result.hang = True
            self._restart()
            return result
        if not line:
            result.died = True
            self._restart()
            return result
        reply = json.loads(line)
        for key in ("code", "stderr", "stdout", "seconds", "peak_rss_kb", "crash"):
            setattr(result, key, reply[key])
        if result.crash:  # a MemoryError or worse may leave the worker unusable
            self._restart()
        return result


# --------------------------------------------------------------------------
# The worker side
# --------------------------------------------------------------------------


def _reset_peak() -> bool:
    try:
        with open("/proc/self/clear_refs", "w") as handle:
            handle.write("5")
        return True
    except OSError:
        return False


def _peak_rss_kb() -> int:
    with open("/proc/self/status") as handle:
        for line in handle:
            if line.startswith("VmHWM:"):
                return int(line.split()[1])
    return 0


def serve(memory_limit: int) -> None:  # pragma: no cover - runs in the worker process
    import contextlib
    import io
    import resource
    import traceback
    import warnings

    resource.setrlimit(resource.RLIMIT_AS, (memory_limit, memory_limit))
    protocol = os.fdopen(os.dup(1), "w", buffering=1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    os.dup2(devnull, 2)
    import rasidctl.cli
    from rasidctl.output import plots

    plt = plots.pyplot()
    warnings.simplefilter("always")
    protocol.write("ready\n")
    for line in sys.stdin:
        argv = json.loads(line)["argv"]
        _reset_peak()
        out, err = io.StringIO(), io.StringIO()
        code, crash = None, None
        start = time.monotonic()
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = rasidctl.cli.main(argv)
            except SystemExit as exc:  # argparse: usage errors (2), --help (0)
                code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
            except BaseException as exc:  # noqa: BLE001 - exactly what the tests look for
                crash = "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))
        seconds = time.monotonic() - start
        plt.close("all")
        protocol.write(json.dumps({
            "code": code, "stderr": err.getvalue()[:20_000], "stdout": out.getvalue()[:2_000],
            "seconds": seconds, "peak_rss_kb": _peak_rss_kb(), "crash": crash and crash[-4_000:],
        }) + "\n")


if __name__ == "__main__":  # pragma: no cover
    serve(int(sys.argv[1]))
