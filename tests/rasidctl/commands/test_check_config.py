"""``rasidctl check-config``: a configuration and its device path checked without moving anything."""

from __future__ import annotations

import os
import pty
import select
import stat
from pathlib import Path

import pytest

from rasidctl.errors import ExitCode
from rasidctl.cli import main
from rasidctl.commands.check_config import check_device
from rasidctl.errors import InputError

EXAMPLE = Path(__file__).resolve().parents[3] / "deploy" / "rasidctl.yaml"


@pytest.fixture
def tty():
    """A real tty: a pty pair; yields (master fd, slave path)."""
    master, slave = pty.openpty()
    yield master, os.ttyname(slave)
    os.close(master)
    os.close(slave)


def check(capsys, *args):
    code = main(["check-config", *args])
    out, err = capsys.readouterr()
    return code, out.strip(), err.strip()


def test_the_defaults_are_valid_and_the_built_in_emulator_would_be_used(capsys):
    code, out, err = check(capsys)
    assert code == ExitCode.OK, err
    assert out.startswith("OK: defaults: valid; controller vsc, trajectory 55mm (")
    assert out.endswith("device: none configured, the built-in emulator would be used")
    assert "\n" not in out


def test_the_example_production_config_passes_with_a_real_tty_and_nothing_is_sent(capsys, tty):
    master, slave = tty
    code, out, err = check(capsys, str(EXAMPLE), "--device", slave)
    assert code == ExitCode.OK, err
    assert out.startswith(f"OK: {EXAMPLE}: valid;")
    assert f"device: {slave}: tty (pts)" in out and out.endswith("read/write")
    assert select.select([master], [], [], 0.2)[0] == []  # not a byte reached the "drive"


def test_the_example_config_on_a_machine_without_the_drive_names_the_missing_device(capsys, tmp_path):
    config = tmp_path / "config.yaml"
    missing = tmp_path / "rasid"
    config.write_text(EXAMPLE.read_text().replace("device: /dev/rasid", f"device: {missing}"))
    code, out, err = check(capsys, str(config))
    assert code == ExitCode.USAGE and out == ""
    assert err == (f"rasidctl check-config: error: device {missing}: no such device "
                   "(drive unplugged, or the udev rule does not match it?)")


def test_a_dangling_udev_symlink_is_reported_as_such(capsys, tmp_path):
    link = tmp_path / "rasid"
    link.symlink_to(tmp_path / "ttyACM7")
    code, _, err = check(capsys, "--device", str(link))
    assert code == ExitCode.USAGE
    assert err.endswith(f"device {link}: a dangling symlink to {tmp_path / 'ttyACM7'} (drive unplugged?)")


def test_a_symlink_to_a_tty_is_followed_and_shown(capsys, tmp_path, tty):
    _, slave = tty
    link = tmp_path / "rasid"
    link.symlink_to(slave)
    code, out, err = check(capsys, "--device", str(link))
    assert code == ExitCode.OK, err
    assert f"device: {link} -> {slave}: tty (pts)" in out


def test_a_regular_file_is_not_a_device(capsys, tmp_path):
    path = tmp_path / "not-a-tty"
    path.write_text("x")
    code, _, err = check(capsys, "--device", str(path))
    assert code == ExitCode.USAGE
    assert err.endswith(f"device {path}: not a character device (a tty is expected)")


def test_a_character_device_that_is_not_a_tty_is_refused(capsys):
    code, _, err = check(capsys, "--device", "/dev/null")
    assert code == ExitCode.USAGE
    assert err.endswith("device /dev/null: character device 1:3 (mem) is not a tty")


def test_a_tty_this_user_may_not_open_names_its_group(tty):
    if os.geteuid() != 0:
        if os.environ.get("CI"):
            pytest.fail("CI runs as root; this test needs it")
        pytest.skip("needs root to make a tty another user cannot open")
    _, slave = tty
    os.chmod(slave, 0o600)
    read, write = os.pipe()
    pid = os.fork()
    if pid == 0:
        try:
            os.setgroups([])
            os.setgid(65534)
            os.setuid(65534)
            check_device(slave)
            message = "no error"
        except InputError as exc:
            message = str(exc)
        except BaseException as exc:
            message = repr(exc)
        os.write(write, message.encode())
        os._exit(0)
    os.close(write)
    message = os.read(read, 4096).decode()
    os.waitpid(pid, 0)
    os.close(read)
    assert stat.S_IMODE(os.stat(slave).st_mode) == 0o600
    assert message.startswith(f"device {slave}: permission denied for uid 65534 (group ")
    assert message.endswith("?)") and "mode 0600" in message


def test_an_invalid_config_fails_with_its_one_line_error(capsys, tmp_path):
    config = tmp_path / "bad.yaml"
    config.write_text("runtime:\n  realtime:\n    sched_priority: 120\n")
    code, out, err = check(capsys, str(config))
    assert code == ExitCode.USAGE and out == ""
    assert err == (f"rasidctl check-config: error: {config}: runtime.realtime.sched_priority: expected a whole "
                   "number from 1 to 99 (SCHED_FIFO priority), got 120")


def test_an_impossible_design_is_a_bad_configuration_exit_2(capsys, tmp_path):
    config = tmp_path / "marginal.yaml"
    config.write_text("design:\n  q: [0.0, 0.0, 1.0]\n")
    code, _, err = check(capsys, str(config))
    assert code == ExitCode.USAGE
    assert err.startswith(f"rasidctl check-config: error: {config}: design: ")


def test_an_unknown_trajectory_is_refused(capsys):
    code, _, err = check(capsys, "--trajectory", "bogus")
    assert code == ExitCode.USAGE
    assert "unknown trajectory 'bogus'" in err


def test_a_configuration_names_its_law_in_control_law_and_a_flag_still_overrides_it(capsys, tmp_path):
    config = tmp_path / "commissioned.yaml"
    config.write_text("control:\n  law: lqr\n")
    code, out, err = check(capsys, str(config))
    assert code == ExitCode.OK and "valid; controller lqr, trajectory" in out, err
    code, out, err = check(capsys, str(config), "--controller", "pd")
    assert code == ExitCode.OK and "valid; controller pd, trajectory" in out, err


def test_an_unknown_control_law_is_refused_naming_the_key_and_the_choices(capsys, tmp_path):
    config = tmp_path / "bad.yaml"
    config.write_text("control:\n  law: fuzzy\n")
    code, out, err = check(capsys, str(config))
    assert code == ExitCode.USAGE and out == ""
    assert "control.law" in err and "vsc" in err and "shaper-mzv" in err
