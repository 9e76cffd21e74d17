"""Output files created safely: exclusively, never through a symlink, never over a file.

A recording is evidence of what the machine did; overwriting one loses it,
and a daemon that follows a planted symlink truncates whatever it points at
(the service's state directory may be shared with other users). So every
file the daemon writes is created with ``O_CREAT | O_EXCL | O_NOFOLLOW``
(mode 0640, further restricted by the umask): if the name exists — a file,
a symlink, a device such as ``/dev/full`` — it is refused with exit 2 before
anything moves. A directory of recordings gets a new, unique name per run,
claimed atomically by the same exclusive create (no check-then-open race).
"""

from __future__ import annotations

import errno
import os
from pathlib import Path

from rasidctl.errors import RecordingError

#: Permission bits of every file the daemon creates (before the umask).
FILE_MODE = 0o640
#: Names tried per second in a recording directory before giving up.
MAX_NAME_ATTEMPTS = 1000

_FLAGS = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0)


def create_exclusive(path: str | Path, what: str = "--record") -> int:
    """Create ``path`` for writing; it must not exist. Returns the file descriptor.

    Raises
    ------
    RecordingError
        (exit 2) The name exists (recordings are never overwritten), is a
        symlink, or the file cannot be created; the message names the path
        and the cause.
    """
    try:
        return os.open(path, _FLAGS, FILE_MODE)
    except FileExistsError:
        kind = "a symlink" if os.path.islink(path) else "exists"
        raise RecordingError(f"{what} {path}: {kind}; recordings are never overwritten "
                             "(remove it or choose another name)") from None
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise RecordingError(f"{what} {path}: is a symlink; not followed") from None
        raise RecordingError(f"{what} {path}: cannot create: {exc.strerror or exc}") from None


def abandon(fd: int, path: str | Path) -> None:
    """A file claimed by :func:`create_exclusive` and given up: closed and removed, so that
    nothing of it stays (never raises)."""
    try:
        os.close(fd)
    except OSError:
        pass
    try:
        os.unlink(path)
    except OSError:
        pass


def fill_claimed(fd: int, path: str | Path, data: bytes, what: str = "--out") -> None:
    """Write all of ``data`` to the claimed ``path`` and close it; if that fails (a full disk),
    the part written is removed: a cut configuration must not stay to be loaded.

    Raises
    ------
    RecordingError
        (exit 2) The write failed; the message names the path and the cause.
    """
    failed = write_and_close(fd, data)
    if failed:
        try:
            os.unlink(path)
        except OSError:
            pass
        raise RecordingError(f"{what} {path}: {failed}; nothing written")


def claim_run_files(directory: str | Path, stamp: str, suffixes=(".csv", ".json", ".frames")) -> list:
    """Claim ``DIR/run-<stamp>[-n]`` with each of ``suffixes`` (the recording, the
    summary, the frame log), all new.

    Each name is taken by an exclusive create, so two runs started in the
    same second (or a planted file) can never share or overwrite one; a
    base name of which any file exists is skipped whole.

    Returns
    -------
    list of (Path, int)
        Each claimed file and its open descriptor, in the order of ``suffixes``.
    """
    folder = Path(directory)
    if not folder.is_dir():
        raise RecordingError(f"--record-dir {directory}: not a directory")
    for n in range(MAX_NAME_ATTEMPTS):
        base = folder / (f"run-{stamp}" if n == 0 else f"run-{stamp}-{n}")
        claimed: list = []
        try:
            for suffix in suffixes:
                path = base.with_suffix(suffix)
                claimed.append((path, os.open(path, _FLAGS, FILE_MODE)))
        except OSError as exc:
            for path, fd in claimed:
                os.close(fd)
                os.unlink(path)
            if isinstance(exc, FileExistsError):
                continue
            raise RecordingError(f"--record-dir {directory}: cannot create {path.name}: "
                                 f"{exc.strerror or exc}") from None
        return claimed
    raise RecordingError(f"--record-dir {directory}: {MAX_NAME_ATTEMPTS} names for {stamp} are taken")


def write_and_close(fd: int, data: bytes) -> str | None:
    """Write all of ``data`` to ``fd`` and close it; the error text, or ``None``."""
    try:
        view = memoryview(data)
        while view:
            written = os.write(fd, view)
            view = view[written:]
        os.fsync(fd)
        return None
    except OSError as exc:
        return exc.strerror or str(exc)
    finally:
        try:
            os.close(fd)
        except OSError:
            pass
