"""Probes of the packet path for ``tools/bench.py`` stage ``rays`` (issue 18): where its time
goes and which packet order Embree traverses fastest.

* :func:`fill_only` runs the packet kernel's own work (loading every ray into the SoA
  packet, :mod:`prt.geometry.embree`) without calling Embree: its time against the whole
  OCCLUDED call is the share of the trace that is not Embree's.
* :func:`across_vertices` reorders the precompute's rays into packets across vertices:
  within each run of ``group`` consecutive vertices (neighbours on the mesh: the bunny's
  vertex order is spatially coherent, consecutive vertices lie about one edge apart),
  rays sorted by their direction's cell on an octahedral map (Morton order over
  ``cells`` x ``cells``), so a packet holds nearly parallel rays from nearby origins,
  instead of one vertex's rays fanned over part of its hemisphere.
* :class:`Ceiling` builds and runs ``tools/embree_ceiling.c``: the same rays through a
  bare C loop over Embree's packet (and one-ray) calls, with no Python or numba: the
  rate a packet caller of this Embree library can reach at all on this CPU.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from prt._jit import jit
from prt.geometry import embree


@jit
def _fill_kernel(o, d, tfar, K):
    buf, valid = embree._workspace(K)
    embree._packet_init(K, buf, valid)
    acc = 0.0
    for s in range(0, o.shape[0], K):
        embree._packet(K, s, o, d, tfar, buf, valid)
        acc += buf[8 * K]  # keeps the loads alive
    return acc


def fill_only(o: np.ndarray, d: np.ndarray) -> float:
    """Load rays (o, d (N, 3) float32) into OCCLUDED packets as the kernel does, with no
    Embree call."""
    return _fill_kernel(o, d, np.empty(0, np.float32), embree.widths()[0])


def across_vertices(d: np.ndarray, samples: int, group: int = 16,
                    cells: int = 8) -> NDArray[np.int64]:
    """The permutation (N,) of rays (vertex-major, ``samples`` per vertex; directions d
    (N, 3)) into packets across ``group`` consecutive vertices, by direction cell."""
    a = np.abs(d).sum(axis=1, keepdims=True)
    x, y = (d[:, 0:1] / a)[:, 0], (d[:, 1:2] / a)[:, 0]
    low = d[:, 2] < 0  # octahedral map: fold the lower half over the upper
    x, y = (np.where(low, (1 - np.abs(y)) * np.sign(x), x),
            np.where(low, (1 - np.abs(x)) * np.sign(y), y))
    i = np.clip(((x + 1) * 0.5 * cells).astype(np.int64), 0, cells - 1)
    j = np.clip(((y + 1) * 0.5 * cells).astype(np.int64), 0, cells - 1)
    code = np.zeros(len(d), np.int64)
    for bit in range(int(cells - 1).bit_length()):
        code |= ((i >> bit) & 1) << (2 * bit) | ((j >> bit) & 1) << (2 * bit + 1)
    run = np.arange(len(d)) // (samples * group)
    return np.lexsort((code, run))


class Ceiling:
    """The bare C packet caller of ``tools/embree_ceiling.c``, built once with the
    system's C compiler into ``workdir``, on one mesh (vertices (V, 3), faces (F, 3)).

    :meth:`run` casts rays (o, d (N, 3) float32) through it once and returns its
    (wall seconds, CPU seconds, hits); :attr:`available` is False (and :attr:`why`
    says why) where no compiler could build it, and the bench leaves its rows out.
    """

    SOURCE = Path(__file__).with_name("embree_ceiling.c")

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, workdir: Path) -> None:
        self.dir = Path(workdir)
        self.exe = self.dir / "embree_ceiling"
        cc = shutil.which(os.environ.get("CC", "cc")) or shutil.which("gcc")
        self.why = "" if cc else "no C compiler (cc, gcc) on PATH"
        if cc:
            done = subprocess.run([cc, "-O2", "-march=native", "-o", str(self.exe),
                                   str(self.SOURCE), "-ldl"], capture_output=True, text=True)
            self.why = "" if done.returncode == 0 else f"cc failed: {done.stderr.strip()[:200]}"
        self.available = not self.why
        self.lib = embree.library_path()
        self.mesh = (self._write("verts", vertices, np.float32),
                     self._write("faces", faces, np.uint32))
        self._rays: tuple[Path, Path] | None = None
        self._source: tuple[np.ndarray, np.ndarray] | None = None  # the rays on disk

    def _write(self, name: str, a: np.ndarray, dtype) -> Path:
        path = self.dir / f"{name}.bin"
        np.ascontiguousarray(a, dtype).tofile(path)
        return path

    def run(self, o: np.ndarray, d: np.ndarray, intersect: bool, K: int,
            flags: int = embree.SCENE_FLAGS,
            quality: int = embree.BUILD_QUALITY) -> tuple[float, float, int]:
        """One pass over the rays: ``rtcOccludedK`` / ``rtcIntersectK`` packets of K
        (K = 1: one ``rtcOccluded1`` / ``rtcIntersect1`` per ray), one thread."""
        src = self._source
        if src is None or src[0] is not o or src[1] is not d:  # to disk once per ray set
            self._rays = (self._write("origins", o, np.float32),
                          self._write("dirs", d, np.float32))
            self._source = (o, d)  # held, so the identity test cannot see a reused id
        assert self._rays is not None
        out = subprocess.run(
            [str(self.exe), self.lib, str(int(intersect)), str(K), str(flags), str(quality),
             "1", *map(str, self.mesh), *map(str, self._rays)],
            capture_output=True, text=True, check=True).stdout.split()
        return float(out[1]), float(out[2]), int(out[3])
