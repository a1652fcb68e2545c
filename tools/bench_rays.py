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
"""

from __future__ import annotations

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
