"""The chunk store: finished chunks of a precompute kept on disk, so that an interrupted
run resumes without recomputing them.

One ``chunk_NNNNNN.npz`` per finished chunk (written atomically) and a ``manifest.json``
with the job's key: chunks are reused only by a run with the same key (mesh, settings,
chunk size, sampling and origin versions). A damaged chunk is recomputed, never trusted.
"""

import json
import logging
from pathlib import Path

import numpy as np

from prt import atomic
from prt.errors import PrtError

log = logging.getLogger("prt")


class ChunkStore:
    """A folder of finished chunks, valid only for one exact job (its key).

    Parameters
    ----------
    folder : path, created if missing (checked before any ray is cast)
    key : dict, the job's identity (:attr:`prt.transfer.plan.Plan.key`), stored as
        ``manifest.json``; a folder holding another job's chunks is emptied
    resume : bool, keep the chunks of an identical earlier job (else start over)
    """

    def __init__(self, folder, key, resume):
        self.folder = Path(folder)
        self.key = key
        manifest = self.folder / "manifest.json"
        ok = False
        if resume and manifest.is_file():
            try:
                ok = json.loads(manifest.read_text()) == key
            except (OSError, ValueError):
                ok = False
            if not ok:
                log.warning("checkpoint %s is for another job; starting over", self.folder)
        if not ok:
            self.clear()
            try:
                self.folder.mkdir(parents=True, exist_ok=True)
            except OSError as exc:  # checked before any ray is cast, not after hours
                raise PrtError(f"cannot create checkpoint folder {str(self.folder)!r}: "
                               f"{exc.strerror or exc} (is the output folder writable?)"
                               ) from None
            atomic.write_text(manifest, json.dumps(key, sort_keys=True))

    def _file(self, i):
        return self.folder / f"chunk_{i:06d}.npz"

    def load(self, i):
        """The arrays of chunk i, or None when it is missing or damaged."""
        f = self._file(i)
        if not f.is_file():
            return None
        try:
            with np.load(f, allow_pickle=False) as z:
                return {k: z[k] for k in z.files}
        except Exception:  # a damaged chunk is recomputed, never trusted
            return None

    def save(self, i, arrays):
        """Store chunk i's arrays atomically."""
        with atomic.atomic_path(self._file(i)) as tmp:
            with open(tmp, "wb") as fh:
                np.savez(fh, **arrays)

    def clear(self):
        """Remove the chunks and the manifest (and the folder, when nothing else is in it)."""
        if self.folder.is_dir():
            for f in self.folder.glob("chunk_*.npz"):
                f.unlink()
            for f in self.folder.glob("manifest.json"):
                f.unlink()
            try:
                self.folder.rmdir()
            except OSError:
                pass  # someone else's files are in there: leave them
