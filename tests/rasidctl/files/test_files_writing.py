"""A file claimed exclusively is either written whole or not there at all."""

from __future__ import annotations

import os

import pytest

from rasidctl.errors import RecordingError
from rasidctl.files.writing import abandon, create_exclusive, fill_claimed


def test_a_claimed_file_is_written_whole_and_closed(tmp_path):
    path = tmp_path / "out.yaml"
    fd = create_exclusive(path, "--out")
    fill_claimed(fd, path, b"plant:\n  m1: 8.0\n")
    assert path.read_bytes() == b"plant:\n  m1: 8.0\n"
    with pytest.raises(OSError):
        os.fstat(fd)


def test_a_write_that_fails_leaves_no_part_of_the_file(tmp_path):
    path = tmp_path / "out.yaml"
    fd = create_exclusive(path, "--out")
    read_only = os.open(path, os.O_RDONLY)  # (a descriptor that refuses the write, as a full disk does)
    os.close(fd)
    with pytest.raises(RecordingError, match=r"--out .*out.yaml: .*nothing written"):
        fill_claimed(read_only, path, b"plant:\n")
    assert not path.exists()


def test_an_abandoned_claim_is_closed_and_removed(tmp_path):
    path = tmp_path / "out.yaml"
    fd = create_exclusive(path, "--out")
    abandon(fd, path)
    assert not path.exists()
    with pytest.raises(OSError):
        os.fstat(fd)
