"""Which recorder a recording's name asks for: the CSV with its frame log, or one MCAP file."""

from __future__ import annotations

from pathlib import Path
from typing import Iterator

from rasidctl.runtime.framelog import frames_path_for
from rasidctl.runtime.records import FrameLogError, decode
from rasidctl.runtime.telemetry import Recorder
from rasidctl.files.writing import claim_run_files

#: ``--record-format`` (and a service job's ``record_format``) choices.
FORMATS = ("csv", "mcap")
#: The MCAP recording's extension (in any case).
MCAP_SUFFIX = ".mcap"


def is_mcap(path: str | Path) -> bool:
    """Does ``path`` name an MCAP recording (by its extension)?"""
    return Path(path).suffix.lower() == MCAP_SUFFIX


def _force_limit(meta: dict) -> float | None:
    try:
        return float(meta["config"]["actuator"]["force_limit"])
    except (KeyError, TypeError, ValueError):
        return None


def open_recorder(path: str | Path, meta: dict, fd: int | None = None, frames_fd: int | None = None) -> Recorder:
    """The recorder for ``path``: ``.mcap`` → :class:`McapRecorder` (one file),
    anything else → the CSV :class:`Recorder` with its frame log beside it.
    ``meta`` is the frame log's metadata; ``fd``/``frames_fd`` are claimed,
    empty files (``--record-dir``), else the files are created here.

    Raises
    ------
    RecordingError
        (exit 2) A file cannot be created; nothing has moved yet.
    """
    if is_mcap(path):
        from rasidctl.runtime.mcap_recorder import McapRecorder  # (the mcap library only when needed)

        return McapRecorder(path, fd, meta, force_limit=_force_limit(meta))
    return Recorder(path, fd, frames=(frames_path_for(path), frames_fd, meta))


def claim_recording(directory: str | Path, stamp: str, fmt: str = "csv") -> tuple:
    """Claim ``DIR/run-<stamp>`` for a recording of ``fmt``: ``((path, fd), (json_path,
    json_fd), frames_fd or None)`` (:func:`rasidctl.files.writing.claim_run_files`)."""
    if fmt == "mcap":
        recording, summary = claim_run_files(directory, stamp, (".mcap", ".json"))
        return recording, summary, None
    recording, summary, (_frames_path, frames_fd) = claim_run_files(directory, stamp)
    return recording, summary, frames_fd


def open_claimed(directory: str | Path, stamp: str, meta: dict, fmt: str = "csv") -> tuple:
    """Claim the files of a ``--record-dir`` run and open its recorder:
    ``(recorder, json_path, json_fd)``."""
    (path, fd), (json_path, json_fd), frames_fd = claim_recording(directory, stamp, fmt)
    return open_recorder(path, meta, fd, frames_fd), json_path, json_fd


class FrameLog:
    """A recording's frame log as typed records (:mod:`rasidctl.runtime.records`), whichever file holds it.

    Attributes
    ----------
    path : Path
        The file read (the ``.frames`` file, or the MCAP recording).
    meta : dict
        The frame log's metadata (:func:`rasidctl.runtime.framelog.metadata`).
    where : str
        ``"<path>: record N"`` of the last record :meth:`records` gave, for messages.
    """

    def __init__(self, reader) -> None:
        self._reader = reader
        self.path = Path(reader.path)
        self.meta = reader.meta
        self.where = str(self.path)

    @property
    def truncated(self) -> bool:
        """The file ends inside a record (a run killed mid-write): what came before it was read."""
        return self._reader.truncated

    def records(self) -> Iterator:
        """Every complete record, in order, decoded and checked (:func:`rasidctl.runtime.records.decode`)."""
        for index, (kind, payload) in enumerate(self._reader.records(), 1):
            self.where = f"{self.path}: record {index}"
            yield decode(kind, payload, self.where)

    def close(self) -> None:
        self._reader.close()

    def __enter__(self) -> "FrameLog":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def open_frame_log(path: str | Path) -> FrameLog:
    """The frame log of a recording: an ``.mcap`` file's ``/rasidctl/frames``, a
    ``.frames`` file, or the ``.frames`` beside a CSV, read as typed records.

    Raises
    ------
    FrameLogError
        (exit 2) No frame log, or a malformed one.
    """
    from rasidctl.runtime.framelog import SUFFIX, FrameLogReader

    path = Path(path)
    if is_mcap(path):
        from rasidctl.runtime.mcap_read import McapFrameLog

        return FrameLog(McapFrameLog(path))
    if path.suffix == SUFFIX:
        return FrameLog(FrameLogReader(path))
    beside = frames_path_for(path)
    if not beside.exists():
        raise FrameLogError(f"{path}: no frame log {beside.name} beside it (recorded by rasidctl run "
                            "--record or --record-dir since the frame log exists)")
    return FrameLog(FrameLogReader(beside))


def read_recording(path: str | Path) -> dict:
    """A recording's table (one array per column): a CSV, or an MCAP file's tick
    messages with the truth joined, exactly as the CSV of the same run reads."""
    if is_mcap(path):
        from rasidctl.runtime.mcap_read import read_mcap_table

        return read_mcap_table(path)
    from rasidctl.output.recording import read_csv

    return read_csv(path)
