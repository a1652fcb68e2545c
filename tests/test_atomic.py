"""Outputs are written atomically: a failure mid-write leaves the old file intact."""

import numpy as np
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


def test_several_outputs_made_durable_together(tmp_path, monkeypatch):
    flushed = []
    real = atomic._fsync
    monkeypatch.setattr(atomic, "_fsync", lambda p: (flushed.append(str(p)), real(p)))
    paths = [tmp_path / f"c{i}.bin" for i in range(3)]
    paths[1].write_bytes(b"old")
    with atomic.atomic_paths(paths) as tmps:
        for k, tmp in enumerate(tmps):
            tmp.write_bytes(b"new %d" % k)
    assert [p.read_bytes() for p in paths] == [b"new 0", b"new 1", b"new 2"]
    assert sorted(f.name for f in tmp_path.iterdir()) == ["c0.bin", "c1.bin", "c2.bin"]
    # every file flushed, the folder once for the three (not once per file)
    assert len(flushed) == 4 and flushed.count(str(tmp_path)) == 1


def test_several_outputs_failure_keeps_old_files_and_leaves_no_temp(tmp_path):
    paths = [tmp_path / "a.bin", tmp_path / "b.bin"]
    paths[0].write_bytes(b"old")
    with pytest.raises(RuntimeError):
        with atomic.atomic_paths(paths) as tmps:
            tmps[0].write_bytes(b"half-written")
            raise RuntimeError("crash mid-write")
    assert paths[0].read_bytes() == b"old" and not paths[1].exists()
    assert [f.name for f in tmp_path.iterdir()] == ["a.bin"]
    with pytest.raises(ValueError, match="one folder"):
        with atomic.atomic_paths([tmp_path / "x", tmp_path / "sub" / "y"]):
            pass


def test_write_folder_is_all_or_nothing(tmp_path):
    out = tmp_path / "site"
    assert atomic.write_folder(out, {"a.txt": b"one", "b.bin": b"\x00\x01"}) == out
    assert sorted(p.name for p in out.iterdir()) == ["a.txt", "b.bin"]
    assert (out / "a.txt").read_bytes() == b"one"
    with pytest.raises(atomic.PrtError, match="exists: give a new folder"):
        atomic.write_folder(out, {"c.txt": b"two"})
    assert sorted(p.name for p in out.iterdir()) == ["a.txt", "b.bin"]
    # a file that cannot be written (a name that is a path into a missing folder): no
    # folder and no temporary folder left
    with pytest.raises(OSError):
        atomic.write_folder(tmp_path / "other", {"ok.txt": b"x", "no/such.txt": b"y"})
    assert sorted(p.name for p in tmp_path.iterdir()) == ["site"]


def _ctrl_c():
    """Ctrl-C as the terminal sends it: SIGINT to this process."""
    import os
    import signal

    os.kill(os.getpid(), signal.SIGINT)


def test_a_ctrl_c_in_an_uninterrupted_block_is_taken_when_it_ends():
    import signal

    done = []
    with pytest.raises(KeyboardInterrupt):
        with atomic.uninterrupted():
            _ctrl_c()
            for _ in range(1000):  # bytecodes after the signal: Python would raise here
                done.append(1)
    assert len(done) == 1000
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    with atomic.uninterrupted():  # no Ctrl-C, no KeyboardInterrupt
        done.append(2)
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_uninterrupted_leaves_other_threads_and_handlers_alone():
    import signal
    import threading

    seen = []
    t = threading.Thread(target=lambda: seen.append(_block_handler()))
    t.start()
    t.join()
    assert seen == [signal.default_int_handler]  # off the main thread: nothing changed
    mine = signal.signal(signal.SIGINT, lambda s, f: seen.append(s))
    try:
        with atomic.uninterrupted():
            _ctrl_c()
        assert seen[-1] == signal.SIGINT  # the caller's own handler ran, at once
    finally:
        signal.signal(signal.SIGINT, mine)


def _block_handler():
    import signal

    with atomic.uninterrupted():
        return signal.getsignal(signal.SIGINT)


def test_save_npz_survives_a_ctrl_c_inside_zipfile(tmp_path, monkeypatch):
    """A Ctrl-C landing between zipfile's opening of a member and the handle's return
    used to become zipfile's ValueError (closing with a member half open); the write now
    finishes and the interrupt follows as itself."""
    import zipfile

    real = zipfile._ZipWriteFile.__init__
    calls = []

    def ctrl_c_in_open(self, *a, **k):
        calls.append(1)
        if len(calls) == 2:
            _ctrl_c()
        real(self, *a, **k)

    monkeypatch.setattr(zipfile._ZipWriteFile, "__init__", ctrl_c_in_open)
    members = {"a": np.arange(5.0), "b": np.eye(2, dtype=np.float32), "s": np.str_("x")}
    with pytest.raises(KeyboardInterrupt) as info:
        with atomic.atomic_path(tmp_path / "f.npz") as tmp:
            atomic.save_npz(tmp, members)
    assert info.value.__context__ is None  # nothing replaced it
    assert len(calls) == 3  # every member was written before the interrupt was taken
    assert not (tmp_path / "f.npz").exists() and not list(tmp_path.iterdir())
    monkeypatch.undo()
    atomic.save_npz(tmp_path / "g.npz", members)
    with np.load(tmp_path / "g.npz", allow_pickle=False) as z:
        assert z.files == ["a", "b", "s"]
        np.testing.assert_array_equal(z["a"], members["a"])
        assert z["b"].dtype == np.float32 and str(z["s"]) == "x"
        assert all(i.date_time == atomic.ZIP_TIME for i in z.zip.infolist())
