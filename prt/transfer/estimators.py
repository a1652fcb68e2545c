"""Chunk estimators: the transfer of a run of vertices, one top-level function per mode.

Each estimator takes plain, picklable inputs (a :class:`prt.transfer.plan.Geometry`, the
:class:`prt.settings.TransferSettings` and a vertex range lo..hi) and returns a dict of
arrays, so any executor (threads here; processes or a cluster elsewhere) can run it. The
Embree scene is built once per process and geometry (:func:`ray_scene`, keyed by the
geometry's hash) and reused by every chunk.

* **shadowed**: Embree OCCLUDED queries; ``{"T": (B, C) float64}``.
* **interreflected**: Embree INTERSECT queries; the shadowed-style direct transfer ``T``
  plus the chunk's rows of the bounce operator in CSR form (``indptr``, ``indices``,
  ``data`` float32; :mod:`prt.transfer.bounce` assembles and applies them). Each hit
  that may gather (the front of a face, or the back of a face with a twin:
  :func:`prt.geometry.twins.hit_side`) gives the three vertices of the gathering face a
  weight bary / S.
"""

import threading

import numpy as np

from prt._jit import jit
from prt.geometry.raycast import RayScene
from prt.geometry.twins import hit_side
from prt.transfer.sampler import sampler

_SCENES = {}  # geometry hash -> RayScene, per process
_SCENES_LOCK = threading.Lock()
_LOCAL = threading.local()  # per-thread workspace of the row kernel


def ray_scene(geometry):
    """The Embree scene of ``geometry``'s traced faces, built once per process.

    Only the most recent geometry is kept: a process works on one precompute at a time,
    and an Embree scene of a large mesh holds hundreds of megabytes.
    """
    with _SCENES_LOCK:
        scene = _SCENES.get(geometry.key)
        if scene is None:
            _SCENES.clear()
            scene = RayScene(geometry.positions, geometry.traced_faces, threads=1)
            _SCENES[geometry.key] = scene
        return scene


def shadowed_chunk(geometry, settings, lo, hi):
    """Shadowed transfer of vertices lo..hi-1: ``{"T": (hi-lo, C) float64}``."""
    smp = sampler(settings.samples, settings.order)
    O, D, R, J = smp.rays(geometry.origins, geometry.normals, geometry.eps, lo, hi,
                          settings.seed)
    free = ~ray_scene(geometry).occluded(O, D, parallel=False, validate=False)
    return {"T": smp.project(free, R, J, geometry.normals[lo:hi])}


def interreflected_chunk(geometry, settings, lo, hi):
    """Direct transfer ``T`` (hi-lo, C) float64 and bounce-operator rows (CSR:
    ``indptr`` (hi-lo+1,) int64, ``indices`` int32, ``data`` float32) of vertices
    lo..hi-1."""
    smp = sampler(settings.samples, settings.order)
    O, D, R, J = smp.rays(geometry.origins, geometry.normals, geometry.eps, lo, hi,
                          settings.seed)
    hits = ray_scene(geometry).intersect(O, D, parallel=False, validate=False)
    free = hits.prim < 0
    T = smp.project(free, R, J, geometry.normals[lo:hi])
    V = geometry.positions.shape[0]
    slot = getattr(_LOCAL, "slot", None)
    if slot is None or slot.shape[0] != V:
        slot = _LOCAL.slot = np.full(V, -1, dtype=np.int64)
    indptr = np.empty(hi - lo + 1, dtype=np.int64)
    cols = np.empty(3 * (free.shape[0] - int(np.count_nonzero(free))), np.int32)
    vals = np.empty(cols.shape[0])
    nnz = _hit_rows_kernel(hits.prim, hits.u, hits.v, D, geometry.faces, geometry.fnormal,
                           geometry.face_twin, settings.samples, slot, indptr, cols, vals)
    return {"T": T, "indptr": indptr, "indices": cols[:nnz].copy(),
            "data": vals[:nnz].astype(np.float32)}


#: The estimator of each ray-traced mode (``unshadowed`` is a closed form, no chunks).
ESTIMATORS = {"shadowed": shadowed_chunk, "interreflected": interreflected_chunk}

#: Arrays each mode's chunk result holds (a stored chunk without them is recomputed).
RESULT_KEYS = {"shadowed": ("T",), "interreflected": ("T", "indptr", "indices", "data")}


@jit
def _hit_rows_kernel(prim, u, v, D, faces, fnormal, twin, S, slot, indptr, cols, vals):
    """Rows of the bounce operator for the B = len(indptr) - 1 vertices of a chunk.

    For each hit that may gather (front of a face, or back of a face with a twin,
    ``twin[p] >= 0``) the three vertices of the gathering face get weight bary / S;
    equal columns are merged, in the order of their first hit (deterministic).
    ``slot`` (V,) int64 is a workspace that must hold -1 everywhere on entry, and does
    again on return (each row resets what it used: no O(V) pass per chunk). Writes
    indptr (B+1,) and the first indptr[B] entries of cols/vals; returns nnz.
    """
    B = indptr.shape[0] - 1
    nnz = 0
    indptr[0] = 0
    inv_s = 1.0 / S
    for b in range(B):
        start = nnz
        for k in range(S):
            r = b * S + k
            p = np.int64(prim[r])
            if p < 0:
                continue
            facing = (D[r, 0] * fnormal[p, 0] + D[r, 1] * fnormal[p, 1]
                      + D[r, 2] * fnormal[p, 2])
            # float32 barycentrics can stray ~1e-7 outside the triangle: clamp and
            # renormalise so the weights stay a convex combination (energy bound)
            bu = max(np.float64(u[r]), 0.0)
            bv = max(np.float64(v[r]), 0.0)
            b0 = max(1.0 - bu - bv, 0.0)
            scale = inv_s / (b0 + bu + bv)
            b0 *= scale
            bu *= scale
            bv *= scale
            # the back of a face gathers from its twin (u, v swapped for the reversed
            # winding); the back of a single-sided face reflects nothing, still blocks
            p, bu, bv = hit_side(p, facing, bu, bv, twin)
            if p < 0:
                continue
            for q in range(3):
                col = faces[p, q]
                wt = b0 if q == 0 else (bu if q == 1 else bv)
                at = slot[col]
                if at < 0:
                    slot[col] = nnz
                    cols[nnz] = col
                    vals[nnz] = wt
                    nnz += 1
                else:
                    vals[at] += wt
        for q in range(start, nnz):
            slot[cols[q]] = -1
        indptr[b + 1] = nnz
    return nnz
