"""Atomic file output: write to a temporary file beside the target, then rename.

A crash or Ctrl-C mid-write never leaves a truncated output behind; readers see either
the old file or the complete new one. The new file is flushed to disk (fsync) before the
rename and the rename itself after it, so "written" means durably in place: a caller may
delete what the output replaces (a precompute's checkpoint) once the write returns. A
process killed mid-write leaves its temporary file (``.NAME.<random>.tmp.SUFFIX``);
:func:`remove_temporaries` removes those of one output.
"""

from __future__ import annotations

import contextlib
import glob
import os
import signal
import tempfile
import threading
import zipfile
from collections.abc import Iterator, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any, BinaryIO

from prt.errors import PrtError
from prt.types import PathLike


def _about(path, exc):
    """The same OS error, naming the output ``path`` instead of a temporary file."""
    return type(exc)(exc.errno, exc.strerror, str(path)) if exc.errno else exc


@contextlib.contextmanager
def atomic_path(path: PathLike) -> Iterator[Path]:
    """Yield a temporary path in the target's folder; rename it onto ``path`` on success.

    Use it for libraries that insist on writing to a file name themselves (OpenEXR,
    Pillow, numpy's ``savez``). On an exception the temporary file is removed and
    ``path`` is untouched. Parent folders are created (:func:`make_folder`). An existing
    folder named ``path`` is a :class:`PrtError`; operating-system failures of the
    temporary file (no permission, a read-only folder, a full disk while writing or
    flushing it) and of the rename are ``OSError`` naming ``path`` (the CLI reports them
    as one line).
    """
    path = Path(path)
    if path.is_dir():
        raise PrtError(f"cannot write {str(path)!r}: it is a folder; give a file name")
    with new_folders(path.parent):  # a failed write leaves no folder it made
        make_folder(path.parent, path)
        with _replaced(path) as tmp:
            yield tmp


@contextlib.contextmanager
def _replaced(path):
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp" + path.suffix,
                                   dir=path.parent)
    except OSError as exc:
        raise _about(path, exc) from None
    os.close(fd)
    try:
        yield Path(tmp)
        # mkstemp creates files private (0600); give the output the usual permissions
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        try:
            _fsync(tmp)
            os.replace(tmp, path)
            _fsync(path.parent)
        except OSError as exc:
            raise _about(path, exc) from None
    except BaseException as exc:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        if isinstance(exc, OSError) and exc.errno and exc.filename != str(path):
            # a full disk while the library wrote the temporary file: name the output
            raise _about(path, exc) from None
        raise


@contextlib.contextmanager
def atomic_paths(paths: Sequence[PathLike]) -> Iterator[list[Path]]:
    """Several outputs of one existing folder made durable together: yield one temporary
    path per output; on success flush every file, rename each onto its output, then
    flush the folder's entries once (one folder flush for the group instead of one per
    file: what a group of checkpoint chunks saves). Each output is still atomic on its
    own (old file or complete new one); a kill during the renames leaves some outputs
    new and the others untouched. On an exception every temporary file is removed.
    """
    outs = [Path(p) for p in paths]
    if not outs:
        yield []
        return
    folder = outs[0].parent
    if any(p.parent != folder for p in outs):
        raise ValueError("atomic_paths: every output must be in one folder")
    make_folder(folder, outs[0])
    tmps: list[Path] = []
    try:
        for path in outs:
            try:
                fd, name = tempfile.mkstemp(prefix=f".{path.name}.",
                                            suffix=".tmp" + path.suffix, dir=folder)
            except OSError as exc:
                raise _about(path, exc) from None
            os.close(fd)
            tmps.append(Path(name))
        yield tmps
        umask = os.umask(0)
        os.umask(umask)
        def flush(tmp, path):
            try:
                os.chmod(tmp, 0o666 & ~umask)
                _fsync(tmp)
            except OSError as exc:
                raise _about(path, exc) from None

        # flushed at once, from threads: the file system commits concurrent flushes
        # together (one journal commit for the group on ext4) instead of one after another
        with ThreadPoolExecutor(min(len(tmps), 8), thread_name_prefix="prt-fsync") as pool:
            list(pool.map(flush, tmps, outs))
        for tmp, path in zip(tmps, outs, strict=True):
            try:
                os.replace(tmp, path)
            except OSError as exc:
                raise _about(path, exc) from None
        _fsync(folder)
    except BaseException:
        for left in tmps:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(left)
        raise


def make_folder(folder: PathLike, output: PathLike | None = None) -> None:
    """Create ``folder`` and its parents; a PrtError naming the part that is in the way
    (a file where a folder should be) or the OS reason, for ``output`` (default: the
    folder itself)."""
    folder = Path(folder)
    output = folder if output is None else Path(output)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        blocker = next((p for p in (folder, *folder.parents) if p.exists() and not p.is_dir()),
                       None)
        why = (f"{str(blocker)!r} is a file, not a folder" if blocker is not None
               else exc.strerror or str(exc))
        raise PrtError(f"cannot write {str(output)!r}: the folder {str(folder)!r} is missing "
                       f"and cannot be created ({why})") from None


@contextlib.contextmanager
def new_folders(*paths: PathLike) -> Iterator[None]:
    """On an exception in the block, remove the folders among ``paths`` and their
    parents that did not exist before it and are empty now (a failed command leaves no
    empty folders behind)."""
    created = []
    for path in map(Path, paths):
        p = path
        while not p.exists() and p != p.parent:
            created.append(p)
            p = p.parent
    try:
        yield
    except BaseException:
        for d in sorted(set(created), key=lambda p: len(p.parts), reverse=True):
            with contextlib.suppress(OSError):
                d.rmdir()  # only an empty folder goes
        raise


def _fsync(path):
    """Flush a file's (or a folder's entries') data to the disk."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def temporaries(path: PathLike) -> list[Path]:
    """The temporary files :func:`atomic_path` left beside ``path`` (killed writers)."""
    path = Path(path)
    return sorted(path.parent.glob(f".{glob.escape(path.name)}.*.tmp{glob.escape(path.suffix)}"))


def remove_temporaries(path: PathLike) -> None:
    """Remove what :func:`temporaries` finds: only safe while no one writes ``path``
    (hold its :mod:`prt.lock`)."""
    for f in temporaries(path):
        with contextlib.suppress(FileNotFoundError):
            f.unlink()


def write_bytes(path: PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (fsync, then rename)."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(data)


def write_text(path: PathLike, text: str) -> None:
    """Write UTF-8 ``text`` to ``path`` atomically."""
    write_bytes(path, text.encode("utf-8"))


def write_folder(folder: PathLike, files: dict[str, bytes]) -> Path:
    """Write ``files`` (name -> bytes) as the new folder ``folder``, atomically: into a
    temporary sibling folder, every file and the folder flushed, then renamed into place,
    so readers see no folder or the complete one. An existing ``folder`` is a
    :class:`PrtError` (a folder is never overwritten); on any failure the temporary
    folder is removed."""
    import shutil

    out = Path(folder)
    if out.exists():
        raise PrtError(f"{str(out)!r} exists: give a new folder (prt does not overwrite a "
                       f"folder)")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        for name, body in files.items():
            (tmp / name).write_bytes(body)
            _fsync(tmp / name)
        tmp.chmod(0o755)
        _fsync(tmp)
        tmp.rename(out)
        _fsync(out.parent)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out


#: The date of every member of the ``.npz`` files prt writes (the zip epoch): equal
#: arrays give equal bytes, whenever they are written.
ZIP_TIME = (1980, 1, 1, 0, 0, 0)


def save_npz(file: PathLike | BinaryIO, members: Mapping[str, Any]) -> None:
    """Write ``members`` (name -> array) as an uncompressed ``.npz`` to ``file`` (the
    temporary path of :func:`atomic_path` or :func:`atomic_paths`, or a binary file),
    what ``numpy.load`` reads: one ``NAME.npy`` per member, no pickles, zip64 headers,
    every member dated :data:`ZIP_TIME`. A Ctrl-C during the write is taken when it ends
    (:func:`uninterrupted`): landing inside zipfile's bookkeeping it would become the
    ValueError of closing a half-open member (and a traceback when the zip is freed)."""
    import numpy as np

    with uninterrupted(), zipfile.ZipFile(file, "w", compression=zipfile.ZIP_STORED) as zf:
        for name, arr in members.items():
            info = zipfile.ZipInfo(name + ".npy", date_time=ZIP_TIME)
            info.compress_type = zipfile.ZIP_STORED
            info.external_attr = 0o644 << 16
            with zf.open(info, "w", force_zip64=True) as f:
                np.lib.format.write_array(f, np.asarray(arr), allow_pickle=False)


@contextlib.contextmanager
def uninterrupted() -> Iterator[None]:
    """Take a Ctrl-C (SIGINT) that arrives in the block when the block ends, as the
    ``KeyboardInterrupt`` it would have been: for short writes whose libraries cannot
    unwind from an interrupt at every point. Only where Python's own handler is in
    place, on the main thread (the only one that can set handlers); elsewhere the
    block runs as it is."""
    if (threading.current_thread() is not threading.main_thread()
            or signal.getsignal(signal.SIGINT) is not signal.default_int_handler):
        yield
        return
    caught: list[int] = []
    signal.signal(signal.SIGINT, lambda signum, frame: caught.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler)
        if caught:
            raise KeyboardInterrupt


def write_npy(path: PathLike, array: Any) -> None:
    """Write ``array`` as a ``.npy`` file (no pickles) to ``path`` atomically."""
    import io

    import numpy as np

    buf = io.BytesIO()
    np.lib.format.write_array(buf, np.asarray(array), allow_pickle=False)
    write_bytes(path, buf.getvalue())
