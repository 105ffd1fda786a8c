"""Atomic writes: the file appears whole, with the mode the umask gives (not mkstemp's 0600)."""

from __future__ import annotations

import os
import stat

import pytest

from spatialactor_core.atomic import atomic_write, atomic_write_text, current_umask


@pytest.fixture
def umask_022():
    before = os.umask(0o022)
    yield
    os.umask(before)


def test_written_files_honour_the_umask(tmp_path, umask_022) -> None:
    assert current_umask() == 0o022
    atomic_write_text(tmp_path / "a.txt", "x")
    atomic_write(tmp_path / "sub" / "b.bin", lambda p: p.write_bytes(b"\0"))
    for path in (tmp_path / "a.txt", tmp_path / "sub" / "b.bin"):
        assert stat.S_IMODE(path.stat().st_mode) == 0o644, path
    os.umask(0o077)
    atomic_write_text(tmp_path / "a.txt", "y")
    assert stat.S_IMODE((tmp_path / "a.txt").stat().st_mode) == 0o600
    assert (tmp_path / "a.txt").read_text() == "y"


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path) -> None:
    atomic_write_text(tmp_path / "a.txt", "old")

    def fail(p):
        p.write_text("half")
        raise RuntimeError("killed")

    with pytest.raises(RuntimeError):
        atomic_write(tmp_path / "a.txt", fail)
    assert (tmp_path / "a.txt").read_text() == "old" and sorted(os.listdir(tmp_path)) == ["a.txt"]
