"""structlog configuration: once, at the entry point.

Console rendering on a terminal, one JSON object per line otherwise (a
service's journal, a pipe). Logs go to stderr; stdout is for results
(``--json`` summaries). Nothing logs per 1 kHz tick: the daemon aggregates
and logs one line per stats interval.

When stderr is the journal (systemd sets ``JOURNAL_STREAM`` to the device
and inode of the stream it connected, sd-daemon(3)), each line starts with
its syslog priority, ``<3>`` for an error … ``<7>`` for debug, so that
``journalctl -u rasidctl -p err`` finds every trip. ``--log-level`` sets the
threshold.
"""

from __future__ import annotations

import logging
import os
import sys

import structlog

#: structlog level → syslog priority (sd-daemon(3) prefixes).
PRIORITY = {"critical": 2, "error": 3, "warning": 4, "info": 6, "debug": 7}
LEVELS = ("debug", "info", "warning", "error")


def stderr_is_journal(environ=None) -> bool:
    """``JOURNAL_STREAM`` names this process's stderr (``<dev>:<inode>``)."""
    value = (os.environ if environ is None else environ).get("JOURNAL_STREAM", "")
    try:
        dev, ino = (int(part) for part in value.split(":"))
        st = os.fstat(sys.stderr.fileno())
    except (ValueError, OSError, AttributeError):
        return False
    return (st.st_dev, st.st_ino) == (dev, ino)


def _with_priority(renderer):
    """Prefix each rendered line with its ``<N>`` priority."""
    def render(logger, name, event_dict):
        priority = PRIORITY.get(event_dict.get("level", "info"), 6)
        return f"<{priority}>" + renderer(logger, name, event_dict)
    return render


class _CurrentStderr:
    """``sys.stderr`` as it is at each write, not as it was when logging was configured: a caller
    that runs rasidctl in its own process (a test's captured stream, an application that redirects
    stderr) and later closes or swaps the stream gets the lines on the new one, not an error."""

    def write(self, text: str) -> int:
        return sys.stderr.write(text)

    def flush(self) -> None:
        sys.stderr.flush()


def configure(json_output: bool | None = None, level: str = "info", journal: bool | None = None) -> None:
    """Configure structlog for the process (idempotent)."""
    if json_output is None:
        json_output = not sys.stderr.isatty()
    if journal is None:
        journal = stderr_is_journal()
    renderer = structlog.processors.JSONRenderer() if json_output else structlog.dev.ConsoleRenderer(colors=False)
    if journal:
        renderer = _with_priority(renderer)
    structlog.configure(
        processors=[
            structlog.contextvars.merge_contextvars,  # a job's id (bound around the job: the service)
            structlog.processors.add_log_level,
            structlog.processors.TimeStamper(fmt="iso", utc=True),
            renderer,
        ],
        wrapper_class=structlog.make_filtering_bound_logger(getattr(logging, level.upper(), logging.INFO)),
        logger_factory=structlog.PrintLoggerFactory(file=_CurrentStderr()),
        cache_logger_on_first_use=False,
    )


def get_logger(name: str = "rasidctl"):
    return structlog.get_logger(name)


#: The headline numbers of the final line of a run.
_HEADLINE = ("max_tip_error_mm", "tip_mse_mm2", "peak_force_N", "ticks", "missed_ticks",
             "reply_latency_us_p99")


def log_run_end(log, summary: dict, **context) -> None:
    """The one canonical line that ends every run and every job: ``run end`` with
    the cause, the exit code and the headline metrics; an error if the code is not 0."""
    fields = {key: summary.get(key) for key in _HEADLINE if summary.get(key) is not None}
    code = summary.get("exit_code")
    emit = log.info if code in (0, None) else log.error
    emit("run end", cause=summary.get("exit_reason"), exit_code=code, **context, **fields)
