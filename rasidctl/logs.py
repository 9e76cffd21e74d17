"""structlog configuration: once, at the entry point.

Console rendering on a terminal, one JSON object per line otherwise (a
service's journal, a pipe). Logs go to stderr; stdout is for results
(``--json`` summaries). Nothing logs per 1 kHz tick: the daemon aggregates
and logs one line per stats interval.
"""

from __future__ import annotations

import logging
import sys

import structlog


def configure(json_output: bool | None = None, level: str = "info") -> None:
    """Configure structlog for the process (idempotent)."""
    if json_output is None:
        json_output = not sys.stderr.isatty()
    renderer = structlog.processors.JSONRenderer() if json_output else structlog.dev.ConsoleRenderer(colors=False)
    structlog.configure(
        processors=[
            structlog.processors.add_log_level,
            structlog.processors.TimeStamper(fmt="iso", utc=True),
            renderer,
        ],
        wrapper_class=structlog.make_filtering_bound_logger(getattr(logging, level.upper(), logging.INFO)),
        logger_factory=structlog.PrintLoggerFactory(file=sys.stderr),
        cache_logger_on_first_use=False,
    )


def get_logger(name: str = "rasidctl"):
    return structlog.get_logger(name)
