"""Atomic file output: write to a temporary file beside the target, then rename.

A crash or Ctrl-C mid-write never leaves a truncated output behind; readers see either
the old file or the complete new one.
"""

import contextlib
import os
import tempfile
from pathlib import Path

from prt.errors import PrtError


def _about(path, exc):
    """The same OS error, naming the output ``path`` instead of a temporary file."""
    return type(exc)(exc.errno, exc.strerror, str(path)) if exc.errno else exc


@contextlib.contextmanager
def atomic_path(path):
    """Yield a temporary path in the target's folder; rename it onto ``path`` on success.

    Use it for libraries that insist on writing to a file name themselves (OpenEXR,
    Pillow, numpy's ``savez``). On an exception the temporary file is removed and
    ``path`` is untouched. Parent folders are created. An existing folder named
    ``path`` is a :class:`PrtError`; operating-system failures of the temporary file
    (no permission, a missing or read-only folder) and of the rename are ``OSError``
    naming ``path`` (the CLI reports them as one line).
    """
    path = Path(path)
    if path.is_dir():
        raise PrtError(f"cannot write {str(path)!r}: it is a folder; give a file name")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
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
            os.replace(tmp, path)
        except OSError as exc:
            raise _about(path, exc) from None
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def write_bytes(path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (fsync, then rename)."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())


def write_text(path, text: str) -> None:
    """Write UTF-8 ``text`` to ``path`` atomically."""
    write_bytes(path, text.encode("utf-8"))


def write_npy(path, array) -> None:
    """Write ``array`` as a ``.npy`` file (no pickles) to ``path`` atomically."""
    import io

    import numpy as np

    buf = io.BytesIO()
    np.lib.format.write_array(buf, np.asarray(array), allow_pickle=False)
    write_bytes(path, buf.getvalue())
