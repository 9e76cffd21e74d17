"""The drive's tty under contention: TIOCEXCL keeps others out; a thief is named (exit 30)."""

from __future__ import annotations

import errno
import json
import os
import subprocess
import sys
import termios
import threading

from rasidctl.errors import ExitCode


def _start_daemon(*args):
    """Start a lockstep run; return once the drive is enabled (the daemon holds the tty)."""
    proc = subprocess.Popen([sys.executable, "-m", "rasidctl", "run", "--json", "--clock", "lockstep", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL)
    pty = None
    for line in proc.stderr:  # the embedded emulator's pty, from the log
        if '"emulator started"' in line:
            pty = json.loads(line)["pty"]
        elif '"enabled"' in line and pty is not None:
            return proc, pty
    raise AssertionError("the daemon never enabled the drive")


def _finish(proc):
    out, err = proc.communicate(timeout=120)
    return proc.returncode, json.loads(out), err


def _open_as_nobody(path: str) -> int:
    """errno of opening ``path`` from an unprivileged process (0 if it opened)."""
    if os.getuid() == 0:
        os.chmod(path, 0o666)  # so only TIOCEXCL can refuse it, not the permissions
    pid = os.fork()
    if pid == 0:  # the child: drop privileges, try, report the errno as the exit status
        status = 0
        try:
            if os.getuid() == 0:
                os.setgid(65534)
                os.setuid(65534)
            os.close(os.open(path, os.O_RDWR | os.O_NOCTTY))
        except OSError as exc:
            status = exc.errno or 255
        os._exit(status)
    _, status = os.waitpid(pid, 0)
    return os.waitstatus_to_exitcode(status)


def test_while_the_daemon_holds_the_drive_another_process_cannot_open_it():
    proc, pty = _start_daemon("--cycles", "2")
    try:
        assert _open_as_nobody(pty) == errno.EBUSY
    finally:
        code, summary, err = _finish(proc)
    assert code == 0, err[-2000:]


def test_a_process_that_steals_frames_during_the_run_is_named_and_the_run_ends_30():
    proc, pty = _start_daemon("--cycles", "3")
    if os.getuid() != 0:  # without privileges the theft itself is impossible
        try:
            assert _open_as_nobody(pty) == errno.EBUSY
        finally:
            _finish(proc)
        return
    fd = os.open(pty, os.O_RDWR | os.O_NOCTTY)  # root passes TIOCEXCL: a real thief could
    stolen = []
    stop = threading.Event()

    def steal():  # like `cat /dev/rasid`: a blocking read that wakes with the data
        attrs = termios.tcgetattr(fd)
        attrs[6][termios.VMIN], attrs[6][termios.VTIME] = 1, 0
        termios.tcsetattr(fd, termios.TCSANOW, attrs)
        while not stop.is_set():
            try:
                stolen.append(len(os.read(fd, 4096)))
            except OSError:
                return

    thief = threading.Thread(target=steal, daemon=True)
    thief.start()
    try:
        code, summary, err = _finish(proc)
    finally:
        stop.set()
        thief.join(5)
        os.close(fd)
    assert sum(stolen) > 0
    assert code == ExitCode.DEVICE_STOLEN, (code, summary["exit_reason"])
    assert f"PID {os.getpid()}" in summary["exit_reason"] and "took frames" in summary["exit_reason"]
    assert "Traceback" not in err
