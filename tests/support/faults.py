"""Fault injection: stop a job at its n-th I/O or compute event, as a kill would.

A kill leaves exactly the files that exist at that instant (what the job had handed to
the operating system; nothing of Python's buffers, no cleanup handler runs). So at the
chosen event :class:`Faults` copies the job's folder (the state a kill leaves) and then
raises :class:`Killed` to abandon the run in this process; the test resumes from the
copy. The copy's lock names this (live) process, so it is rewritten to name a process
that has exited, as a killed job's lock would.

Events, in the order a run meets them, each a possible kill point:

* ``chunk-write``: inside a chunk's :func:`prt.atomic.save_npz`, half of its bytes
  written;
* ``write-array``: before each array member of an ``.npz`` (chunks and the final file);
* ``fsync``: before each fsync of :mod:`prt.atomic` (a complete temporary file not yet
  renamed, or just renamed);
* ``bounce``: before each bounce of the interreflection solver;
* ``clear``: before the checkpoint is removed (the output already in place).
"""

import io
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

from prt import atomic
from prt.transfer import bounce, store


class Killed(BaseException):
    """The injected death (a BaseException: nothing in prt may swallow it)."""


def dead_pid():
    """The pid of a process that has exited."""
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


class Faults:
    """Count events, or die at event ``kill_at`` (1-based) leaving a copy of ``folder``
    in ``snapshot``. Use as a context manager around one job (it patches the hooks with
    pytest's ``monkeypatch``)."""

    def __init__(self, monkeypatch, folder, kill_at=None, snapshot=None):
        self.mp, self.folder, self.kill_at, self.snapshot = monkeypatch, folder, kill_at, snapshot
        self.events = []  # names of the events met, in order

    def _event(self, name, before_death=None):
        self.events.append(name)
        if len(self.events) == self.kill_at:
            if before_death is not None:
                before_death()
            shutil.copytree(self.folder, self.snapshot)
            for lock in self.snapshot.glob("*.lock"):
                info = json.loads(lock.read_text())
                info["pid"] = dead_pid()
                lock.write_text(json.dumps(info))
            raise Killed(f"killed at event {self.kill_at} ({name})")

    def __enter__(self):
        save_npz, write_array = atomic.save_npz, np.lib.format.write_array
        fsync, kernel, clear = atomic._fsync, bounce._bounce_kernel, store._clear

        def save_npz_hook(file, members):
            if not Path(file).name.startswith(".chunk_"):  # the final file, a round
                return save_npz(file, members)
            buf = io.BytesIO()
            save_npz(buf, members)
            data = buf.getvalue()
            self._event("chunk-write", lambda: Path(file).write_bytes(data[:len(data) // 2]))
            Path(file).write_bytes(data)

        def write_array_hook(*a, **kw):
            self._event("write-array")
            return write_array(*a, **kw)

        def fsync_hook(path):
            self._event("fsync")
            return fsync(path)

        def kernel_hook(*a):
            self._event("bounce")
            return kernel(*a)

        def clear_hook(folder):
            self._event("clear")
            return clear(folder)

        self.mp.setattr(atomic, "save_npz", save_npz_hook)
        self.mp.setattr(np.lib.format, "write_array", write_array_hook)
        self.mp.setattr(atomic, "_fsync", fsync_hook)
        self.mp.setattr(bounce, "_bounce_kernel", kernel_hook)
        self.mp.setattr(store, "_clear", clear_hook)
        return self

    def __exit__(self, *exc):
        self.mp.undo()
        return False
