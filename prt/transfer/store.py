"""The chunk store: finished chunks of a precompute kept on disk, so that an interrupted
run resumes without recomputing them.

One ``chunk_NNNNNN.npz`` per finished chunk (written atomically) and a ``manifest.json``
with the job's key: chunks are reused only by a run with the same key (mesh, settings,
chunk size, sampling and origin versions). Every chunk also carries the digest of that
key and its own vertex range, so a chunk another job wrote into the folder (other
settings, a race on the manifest) is never loaded. A damaged chunk (unreadable, wrong
key, shape, dtype, index range or non-finite values: :mod:`prt.transfer.chunkcheck`)
is recomputed, never trusted. Temporary files of writes a kill interrupted are removed.
"""

from __future__ import annotations

import hashlib
import json
import logging
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from prt import atomic
from prt.errors import PrtError
from prt.transfer.chunkcheck import problem
from prt.types import PathLike

log = logging.getLogger("prt")

#: The files a store owns in its folder (and removes).
_OWNED = ("chunk_*.npz", "manifest.json", ".chunk_*.tmp.npz", ".manifest.json.*.tmp.json")


class ChunkStore:
    """A folder of finished chunks, valid only for one exact job (its key).

    Parameters
    ----------
    folder : path, created if missing (checked before any ray is cast)
    key : dict, the job's identity (:attr:`prt.transfer.plan.Plan.key`), stored as
        ``manifest.json``; a folder holding another job's chunks is emptied
    resume : bool, keep the chunks of an identical earlier job (else start over)
    """

    def __init__(self, folder: PathLike, key: dict[str, Any], resume: bool) -> None:
        self.folder = Path(folder)
        self.key = key
        self.digest = hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()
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
        else:
            for f in self.folder.glob(".chunk_*.tmp.npz"):  # writes a kill interrupted
                f.unlink(missing_ok=True)

    def _file(self, i):
        return self.folder / f"chunk_{i:06d}.npz"

    def load(self, i: int, lo: int, hi: int, keys: Sequence[str], n_vertices: int, n_coeffs: int,
             **expect: int) -> dict[str, np.ndarray] | None:
        """The arrays of chunk i (vertices lo..hi-1), or None when it is missing, damaged
        or not this job's (:func:`prt.transfer.chunkcheck.problem` for the arguments)."""
        f = self._file(i)
        if not f.is_file():
            return None
        try:
            with np.load(f, allow_pickle=False) as z:
                got: dict[str, np.ndarray] | None = {k: z[k] for k in z.files}
        except Exception:  # any damage at all: recomputed, never trusted
            got = None
        why = "unreadable" if got is None else (
            self._foreign(got, i, lo, hi)
            or problem(got, keys, lo, hi, n_vertices, n_coeffs, **expect))
        if why is not None:
            log.warning("checkpoint chunk %s is %s; recomputing it", f,
                        why if why in ("unreadable", "another job's") else f"damaged ({why})")
            return None
        return got

    def _foreign(self, got, i, lo, hi):
        key, where = got.pop("key", None), got.pop("bounds", None)
        if key is None or key.shape != () or str(key) != self.digest:
            return "another job's"
        if where is None or where.shape != (3,) or where.tolist() != [i, lo, hi]:
            return "another job's"
        return None

    def save(self, i: int, lo: int, hi: int, arrays: Mapping[str, np.ndarray]) -> None:
        """Store chunk i (vertices lo..hi-1) atomically, stamped with the job's key."""
        self.save_many([(i, lo, hi, arrays)])

    def save_many(self, chunks: Sequence[tuple[int, int, int, Mapping[str, np.ndarray]]]
                  ) -> None:
        """Store several chunks ``[(i, lo, hi, arrays), ...]`` in one durable step (one
        file each, every file atomic, the folder flushed once for all:
        :func:`prt.atomic.atomic_paths`). When it returns every one of them is on disk;
        a kill before leaves each chunk either complete or absent (recomputed)."""
        with atomic.atomic_paths([self._file(i) for i, _, _, _ in chunks]) as tmps:
            for tmp, (i, lo, hi, arrays) in zip(tmps, chunks, strict=True):
                atomic.save_npz(tmp, {"key": np.str_(self.digest),
                                      "bounds": np.array([i, lo, hi]), **arrays})

    def clear(self) -> None:
        """Remove the chunks, the manifest and stray temporary files (and the folder, when
        nothing else is in it)."""
        _clear(self.folder)


def _clear(folder):
    if folder.is_dir():
        for pattern in _OWNED:
            for f in folder.glob(pattern):
                f.unlink(missing_ok=True)
        try:
            folder.rmdir()
        except OSError:
            pass  # someone else's files are in there: leave them


def chunks_in(folder: PathLike) -> int:
    """How many finished chunks a checkpoint folder holds (0 when it is missing)."""
    folder = Path(folder)
    return sum(1 for _ in folder.glob("chunk_*.npz")) if folder.is_dir() else 0


def discard_if_empty(folder: PathLike) -> int:
    """Remove a checkpoint folder that holds no finished chunk (a job that failed before
    finishing one leaves nothing behind); returns the chunks kept."""
    n = chunks_in(folder)
    if n == 0:
        _clear(Path(folder))
    return n
