"""Where the runs of a study execute: in-process, local processes, or Dask.

Every executor is a :class:`concurrent.futures.Executor`, so a study only
calls ``submit`` and waits on the futures; the choice is made by a string:

* ``"serial"`` — in this process, one after the other (debugging, tests);
* ``"process"`` — a :class:`~concurrent.futures.ProcessPoolExecutor` with one
  worker per core (the default);
* ``"dask://HOST:PORT"`` — an existing Dask cluster, through
  ``distributed.Client(address).get_executor()`` (optional dependency:
  ``pip install 'rasidctl[dask]'``).
"""

from __future__ import annotations

import os
import sys
import time
from concurrent.futures import Executor, Future, ProcessPoolExecutor, as_completed
from contextlib import contextmanager
from typing import Any, Callable, Iterator, Sequence

from rasidctl.errors import InputError


class ExecutorError(InputError):
    """An executor specification cannot be honoured."""


class SerialExecutor(Executor):
    """Runs each submitted call immediately in the calling process."""

    def submit(self, fn, /, *args, **kwargs) -> Future:  # type: ignore[override]
        future: Future = Future()
        try:
            future.set_result(fn(*args, **kwargs))
        except BaseException as exc:  # noqa: BLE001 - delivered through the future
            future.set_exception(exc)
        return future


@contextmanager
def open_executor(
    spec: str | None = None, jobs: int | None = None, connect_timeout: float = 10.0
) -> Iterator[Executor]:
    """Open the executor named by ``spec`` and close it afterwards.

    ``connect_timeout`` [s] bounds the wait for a Dask scheduler.
    """
    spec = spec or "process"
    if spec == "serial":
        yield SerialExecutor()
        return
    if spec == "process":
        workers = jobs or os.cpu_count() or 1
        with ProcessPoolExecutor(max_workers=workers) as pool:
            yield pool
        return
    if spec.startswith("dask://"):
        try:
            from distributed import Client  # type: ignore[import-not-found]
        except ImportError:
            raise ExecutorError(
                "--executor dask:// needs the optional dependency: pip install 'rasidctl[dask]'"
            ) from None
        address = "tcp://" + spec[len("dask://"):]
        try:
            client = Client(address, timeout=connect_timeout)
        except (OSError, TimeoutError) as exc:
            raise ExecutorError(f"cannot reach the Dask scheduler at {address}: {exc}") from None
        try:
            yield client.get_executor()
        finally:
            client.close()
        return
    raise ExecutorError(f"unknown executor {spec!r}: expected serial, process or dask://HOST:PORT")


def run_all(
    executor: Executor, fn: Callable[..., Any], tasks: Sequence[tuple], label: str = "runs",
    progress: bool | None = None,
) -> list:
    """Submit ``fn(*task)`` for every task; return results in task order.

    A progress line is written to stderr while waiting, by default only when
    stderr is a terminal.
    """
    show = sys.stderr.isatty() if progress is None else progress
    futures = {executor.submit(fn, *task): i for i, task in enumerate(tasks)}
    results: list = [None] * len(tasks)
    start = time.monotonic()
    for done, future in enumerate(as_completed(futures), start=1):
        results[futures[future]] = future.result()
        if show:
            sys.stderr.write(f"\r{label}: {done}/{len(tasks)} ({time.monotonic() - start:.1f} s)")
            sys.stderr.flush()
    if show:
        sys.stderr.write("\n")
    return results
