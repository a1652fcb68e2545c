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

Both modes honour the vertex definition (``TransferSettings.vertex_transfer``): for the
face limit each ray carries its weight W (:mod:`prt.geometry.fans`), in the projections
(visibility free * W) and in the bounce rows, for every kind alike.
"""

from __future__ import annotations

import threading

import numpy as np

from prt._jit import jit
from prt.geometry.raycast import Hits, RayScene, ray_path
from prt.settings import TransferSettings
from prt.transfer import glossy as glossy_kernels
from prt.transfer.hits import gathering_hit
from prt.transfer.plan import Geometry
from prt.transfer.sampler import sampler

_SCENES: dict[tuple[str, str], RayScene] = {}  # geometry hash -> RayScene, per process
_SCENES_LOCK = threading.Lock()
_LOCAL = threading.local()  # per-thread workspace of the row kernel


def ray_scene(geometry: Geometry) -> RayScene:
    """The Embree scene of ``geometry``'s traced faces, built once per process (and
    ray-casting path, :func:`prt.geometry.raycast.ray_path`).

    Only the most recent geometry is kept: a process works on one precompute at a time,
    and an Embree scene of a large mesh holds hundreds of megabytes.
    """
    key = (geometry.key, ray_path())  # PRT_RAYS may change between precomputes
    with _SCENES_LOCK:
        scene = _SCENES.get(key)
        if scene is None:
            _SCENES.clear()
            scene = RayScene(geometry.positions, geometry.traced_faces, threads=1,
                             path=key[1])
            _SCENES[key] = scene
        return scene


def _cast(geometry, settings, lo, hi):
    """The sampler, rays (O, D in cast order, frames R, sets J), the chunk's glossy
    rows (local int64 indices) and the rays' face-limit weights W (cast order, float64;
    None for the transfer of the vertex point: every weight 1) of vertices lo..hi-1."""
    smp = sampler(settings.samples, settings.order)
    glossy = geometry.glossy
    O, D, R, J = smp.rays(geometry.origins, geometry.normals, geometry.eps, lo, hi,
                          settings.seed, glossy)
    W = None if geometry.fans is None else geometry.fans.weights(D, lo, hi)
    return smp, O, D, R, J, np.flatnonzero(glossy[lo:hi]).astype(np.int64), W


def _project(smp, vis, R, J, geometry, lo, hi, rows):
    """Transfer vectors of the chunk, and the glossy rows' visibility coefficients;
    ``vis`` (B S,) float64 the rays' visibility (free times W), base order."""
    normals = geometry.normals[lo:hi]
    T = smp.project(vis, R, J, normals)
    if not rows.size:
        return {"T": T}
    T[rows], coeffs = glossy_kernels.project(smp, vis, R, J, normals, rows)
    return {"T": T, "vis": coeffs}


def shadowed_chunk(geometry: Geometry, settings: TransferSettings, lo: int, hi: int) -> dict[str, np.ndarray]:
    """Shadowed transfer of vertices lo..hi-1: ``{"T": (hi-lo, C) float64}``, and for
    the glossy ones ``"vis"`` (G_chunk, (2N-1)^2) (:mod:`prt.transfer.glossy`)."""
    smp, O, D, R, J, rows, W = _cast(geometry, settings, lo, hi)
    vis = (~ray_scene(geometry).occluded(O, D, parallel=False, validate=False)).astype(np.float64)
    if W is not None:
        vis *= W
    vis = smp.to_base_order(vis, J, geometry.glossy[lo:hi])
    return _project(smp, vis, R, J, geometry, lo, hi, rows)


def interreflected_chunk(geometry: Geometry, settings: TransferSettings, lo: int,
                         hi: int) -> dict[str, np.ndarray]:
    """Direct transfer ``T`` (hi-lo, C) float64 and bounce-operator rows (CSR:
    ``indptr`` (hi-lo+1,) int64, ``indices`` int32, ``data`` float32) of vertices
    lo..hi-1; for the glossy ones also ``vis`` and their gathering hits (``hptr``,
    ``hface``, ``hbary``, ``hdir``: :func:`prt.transfer.glossy.hits`).

    With face-limit weights W (:mod:`prt.geometry.fans`) a ray's share W goes where the
    ray goes (the sky, or the face it hits) and its share 1 - W sees the point's own
    face next to the point, whose radiance in the limit is the vertex's own: that share
    gathers from the vertex itself (a diagonal entry of the bounce operator), as a
    per-pixel tracer's ray hits its own face beside its origin."""
    smp, O, D, R, J, rows, W = _cast(geometry, settings, lo, hi)
    cast = ray_scene(geometry).intersect(O, D, parallel=False, validate=False)
    W = np.ones(D.shape[0]) if W is None else W
    # back to base order: the projections and the rows sum in it (bit-identical results)
    prim, u, v, t, D, W = (smp.to_base_order(x, J, geometry.glossy[lo:hi])
                           for x in (cast.prim, cast.u, cast.v, cast.t, D, W))
    hits = Hits(prim, u, v, t)
    out = _project(smp, (hits.prim < 0) * W, R, J, geometry, lo, hi, rows)
    V = geometry.positions.shape[0]
    slot = getattr(_LOCAL, "slot", None)
    if slot is None or slot.shape[0] != V:
        slot = _LOCAL.slot = np.full(V, -1, dtype=np.int64)
    indptr = np.empty(hi - lo + 1, dtype=np.int64)
    n_self = int(np.count_nonzero(W < 1.0))
    cols = np.empty(3 * int(np.count_nonzero(hits.prim >= 0)) + n_self, np.int32)
    vals = np.empty(cols.shape[0])
    wts = glossy_kernels.ray_weights(geometry.glossy[lo:hi], J, smp)
    nnz = _hit_rows_kernel(hits.prim, hits.u, hits.v, D, geometry.faces, geometry.fnormal,
                           geometry.face_twin, wts, W, lo, slot, indptr, cols, vals)
    out.update(indptr=indptr, indices=cols[:nnz].copy(), data=vals[:nnz].astype(np.float32))
    if rows.size:
        out.update(glossy_kernels.hits(hits, D, W, geometry, lo, rows, settings.samples))
    return out


#: The estimator of each ray-traced mode (``unshadowed`` is a closed form, no chunks).
ESTIMATORS = {"shadowed": shadowed_chunk, "interreflected": interreflected_chunk}

#: Arrays each mode's chunk result holds (a stored chunk without them is recomputed).
RESULT_KEYS = {"shadowed": ("T",), "interreflected": ("T", "indptr", "indices", "data")}

#: What a chunk with glossy vertices holds in addition.
GLOSSY_KEYS = {"shadowed": ("vis",), "interreflected": ("vis", "hptr", "hface", "hbary",
                                                        "hdir")}


def result_keys(mode: str, glossy: bool) -> tuple[str, ...]:
    """The arrays a chunk of ``mode`` must hold; ``glossy``: whether it has glossy
    vertices."""
    return RESULT_KEYS[mode] + (GLOSSY_KEYS[mode] if glossy else ())


@jit
def _add(col, wt, slot, cols, vals, nnz):
    """Add ``wt`` to column ``col`` of the current row (merged through ``slot``); the
    new entry count."""
    at = slot[col]
    if at < 0:
        slot[col] = nnz
        cols[nnz] = col
        vals[nnz] = wt
        return nnz + 1
    vals[at] += wt
    return nnz


@jit
def _hit_rows_kernel(prim, u, v, D, faces, fnormal, twin, wts, W, lo, slot, indptr, cols,
                     vals):
    """Rows of the bounce operator for the B = len(indptr) - 1 vertices lo..lo+B-1 of a
    chunk.

    For each hit that may gather (front of a face, or back of a face with a twin,
    ``twin[p] >= 0``) the three vertices of the gathering face get weight
    bary * wts[r] * W[r] (wts[r] = 1 / S for cosine-sampled rays,
    :func:`prt.transfer.glossy.ray_weights`; W the face-limit weight, 1 for the point),
    and the vertex itself wts[r] (1 - W[r]) (its own face, :func:`interreflected_chunk`);
    equal columns are merged, in the order of their first hit (deterministic).
    ``slot`` (V,) int64 is a workspace that must hold -1 everywhere on entry, and does
    again on return (each row resets what it used: no O(V) pass per chunk). Writes
    indptr (B+1,) and the first indptr[B] entries of cols/vals; returns nnz.
    """
    B = indptr.shape[0] - 1
    S = prim.shape[0] // B if B else 0
    nnz = 0
    indptr[0] = 0
    for b in range(B):
        start = nnz
        for k in range(S):
            r = b * S + k
            share = wts[r] * W[r]
            if share != 0.0:
                p, b0, bu, bv = gathering_hit(prim, u, v, D, fnormal, twin, r, share)
                if p >= 0:
                    nnz = _add(faces[p, 0], b0, slot, cols, vals, nnz)
                    nnz = _add(faces[p, 1], bu, slot, cols, vals, nnz)
                    nnz = _add(faces[p, 2], bv, slot, cols, vals, nnz)
            if W[r] < 1.0:
                nnz = _add(lo + b, wts[r] * (1.0 - W[r]), slot, cols, vals, nnz)
        for q in range(start, nnz):
            slot[cols[q]] = -1
        indptr[b + 1] = nnz
    return nnz
