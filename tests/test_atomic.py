"""Outputs are written atomically: a failure mid-write leaves the old file intact."""

import pytest

from prt import atomic


def test_write_and_replace(tmp_path):
    p = tmp_path / "sub" / "out.txt"
    atomic.write_text(p, "one")
    atomic.write_text(p, "two")
    assert p.read_text() == "two"
    assert [f.name for f in p.parent.iterdir()] == ["out.txt"]


def test_failure_keeps_old_file_and_leaves_no_temp(tmp_path):
    p = tmp_path / "out.bin"
    atomic.write_bytes(p, b"old")
    with pytest.raises(RuntimeError):
        with atomic.atomic_path(p) as tmp:
            tmp.write_bytes(b"half-written")
            raise RuntimeError("crash mid-write")
    assert p.read_bytes() == b"old"
    assert [f.name for f in tmp_path.iterdir()] == ["out.bin"]


def test_output_gets_umask_permissions(tmp_path):
    import os

    p = tmp_path / "perm.txt"
    atomic.write_text(p, "x")
    umask = os.umask(0)
    os.umask(umask)
    assert (p.stat().st_mode & 0o777) == (0o666 & ~umask)
