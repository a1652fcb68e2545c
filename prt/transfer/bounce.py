"""The bounce solver of interreflected transfer.

T = T_0 + T_1 + ..., per colour channel c (shape (V, C, 3)), with T_0 the shadowed-style
direct transfer and T_(b+1)(v) = integral over the directions that hit something of
max(n . w, 0) (rho_c(h) / pi) T_b(h) dw, h the hit point, where T_b(h) and rho(h) are
interpolated barycentrically from the hit triangle's vertices. With cosine-distributed
directions each hit contributes (1 / S) rho T(h), so the bounce operator B (V x V, sparse,
rows from :func:`prt.transfer.estimators.interreflected_chunk`) is built once and applied
per bounce: T_(b+1) = B (rho_c * T_b), all three channels in one pass over B.

A bounce gathers, for each vertex, the rows of the vertices its rays hit: ~0.3 per ray,
each a (3C,) float32 row (300 bytes at order 5), from all over the mesh. In the mesh's
own vertex order those rows are anywhere in memory (a scanned or decimated mesh keeps
no locality), so the gathers miss the caches. Visited along a Morton curve of the
vertex positions (:func:`locality_order`), consecutive vertices see mostly the same
surfaces and the rows they gather stay in cache: the bounces ran 1.2-1.6x faster on the
bunny scene (17617 vertices, 1024 rays, 5.5 M nonzeros) and 1.4-1.95x on a subdivided
armadillo (173k and 692k vertices; docs/DISTRIBUTED.md), 1.0x on a scan whose own vertex
order already follows its surface. Only where rows live changes, not the arithmetic:
each row's sum runs over its entries in the same order, so the transfer is bit for bit
the same.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence

import numpy as np
from numba import prange
from numpy.typing import NDArray

from prt._jit import pjit
from prt.settings import MAX_BOUNCES

log = logging.getLogger("prt")


@pjit
def _bounce_init_kernel(T0, rho, total, lit):
    """total[v, 3 i + c] = T0[v, i] and lit[v, 3 i + c] = rho[v, c] T0[v, i]: the
    direct transfer per channel, (V, 3C) float64 (channel fastest, like the output),
    and the albedo-weighted transfer the first bounce gathers (float32)."""
    C = T0.shape[1]
    for v in prange(T0.shape[0]):
        for i in range(C):
            for c in range(3):
                total[v, 3 * i + c] = T0[v, i]
                lit[v, 3 * i + c] = rho[v, c] * T0[v, i]


#: Rows per parallel task of the bounce kernel (one accumulator allocation each).
_ROW_BLOCK = 64


@pjit
def _bounce_kernel(indptr, indices, data, lit, rho, active, total, lit_next, peak, order):
    """One bounce of all channels through the CSR operator B (V x V).

    The buffers hold vertices in ``order`` (V,) (place p holds vertex order[p]; the
    columns ``indices`` are places, :func:`assemble`); the CSR rows are the vertices'.
    For each place p, row r = order[p]: cur = sum_e data[e] lit[indices[e]] over (3C,)
    (channel c = k % 3), summed in float64; on active channels total[p] += cur,
    lit_next[p] = rho[p, c] cur (0 elsewhere) and peak[p] = (max |cur_c|, max |total_c|)
    per channel, (V, 2, 3), for the tolerance test. ``lit`` and ``lit_next`` are float32
    (the gathered rows are the memory traffic; float32 rounding, 6e-8 relative per
    bounce, is far below the Monte Carlo error), ``total`` float64. Each nonzero is
    read once for all 3C values; blocks of places run in parallel, each row summed in
    a fixed order, so the result depends neither on the thread count nor on ``order``."""
    V, K = lit.shape
    C = K // 3
    for blk in prange((V + _ROW_BLOCK - 1) // _ROW_BLOCK):
        acc = np.empty(K)  # private to the block: the compiler sees no aliasing
        for p in range(blk * _ROW_BLOCK, min(V, (blk + 1) * _ROW_BLOCK)):
            r = order[p]
            for k in range(K):
                acc[k] = 0.0
            for e in range(indptr[r], indptr[r + 1]):
                j = indices[e]
                wt = np.float64(data[e])
                for k in range(K):
                    acc[k] += wt * lit[j, k]
            for c in range(3):
                pc = 0.0
                pt = 0.0
                if active[c]:
                    rc = rho[p, c]
                    for i in range(C):
                        k = 3 * i + c
                        t = total[p, k] + acc[k]
                        total[p, k] = t
                        pc = max(pc, abs(acc[k]))
                        pt = max(pt, abs(t))
                        lit_next[p, k] = rc * acc[k]
                else:
                    for i in range(C):
                        lit_next[p, 3 * i + c] = 0.0
                peak[p, 0, c] = pc
                peak[p, 1, c] = pt


def locality_order(positions: np.ndarray, bits: int = 10) -> NDArray[np.int64]:
    """The vertices (V,) int64 along a Morton curve of their positions (V, 3) (a
    2^bits grid per axis over the bounding cube, ties in vertex order): the order in
    which a bounce visits them and keeps their rows (module docstring)."""
    P = np.asarray(positions, dtype=np.float64)
    if P.shape[0] == 0:
        return np.zeros(0, np.int64)
    lo = P.min(axis=0)
    span = max(float((P.max(axis=0) - lo).max()), 1e-300)
    q = np.clip(((P - lo) / span * (2 ** bits - 1)).astype(np.int64), 0, 2 ** bits - 1)
    code = np.zeros(P.shape[0], np.int64)
    for b in range(bits):
        for a in range(3):
            code |= ((q[:, a] >> b) & 1) << (3 * b + a)
    return np.argsort(code, kind="stable")


def _places(order: np.ndarray) -> NDArray[np.int32]:
    """Each vertex's place in ``order`` (the inverse permutation): p with order[p] = j."""
    place = np.empty(len(order), dtype=np.int32)
    place[order] = np.arange(len(order), dtype=np.int32)
    return place


def assemble(rows: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray]],
             bounds: Sequence[tuple[int, int]], order: np.ndarray | None = None
             ) -> tuple[NDArray[np.int64], NDArray[np.int32], NDArray[np.float32]]:
    """Concatenate per-chunk CSR rows into one (V x V) operator.

    With ``order`` (V,) (a permutation, :func:`locality_order`) each column j is stored
    as its place in that order (p with order[p] = j), as :func:`bounce` reads it with
    the same ``order``; the rows stay in vertex order."""
    nnz = sum(r[1].shape[0] for r in rows)
    V = bounds[-1][1]
    place = None if order is None else _places(order)
    indptr = np.empty(V + 1, dtype=np.int64)
    indices = np.empty(nnz, dtype=np.int32)
    data = np.empty(nnz, dtype=np.float32)
    at = 0
    indptr[0] = 0
    for (lo, hi), (ip, ix, dt) in zip(bounds, rows, strict=True):
        n = ix.shape[0]
        indptr[lo + 1:hi + 1] = at + ip[1:]
        indices[at:at + n] = ix if place is None else place[ix]
        data[at:at + n] = dt
        at += n
    return indptr, indices, data


def bounce(T0: np.ndarray, albedo: np.ndarray, indptr: np.ndarray, indices: np.ndarray, data: np.ndarray,
           bounces: int | None = None, tolerance: float | None = None,
           order: np.ndarray | None = None) -> tuple[NDArray[np.float32], int]:
    """Sum of bounces per channel: (V, C, 3) float32 and the bounces applied.

    T0 (V, C) float64 direct transfer, albedo (V, 3), the bounce operator B (V x V) in
    CSR form (indptr (V+1,), indices, data float32). Either a fixed number of
    ``bounces`` (tolerance None) or, with ``tolerance``, until a bounce adds at most that
    fraction of the largest accumulated coefficient, per channel (at most
    :data:`prt.settings.MAX_BOUNCES`). ``order`` (V,): the vertices in the order the
    bounces visit them (:func:`locality_order`), the operator's columns being places in
    it (:func:`assemble` with the same order); None is vertex order. The result is the
    same bit for bit either way, in vertex order.

    The three channels are bounced together (one pass over the operator per bounce;
    a float64 total and two float32 bounce buffers, (V, 3C) each); with a tolerance
    each channel stops accumulating at its own convergence, exactly as if it were
    bounced alone (channels never mix)."""
    V, C = T0.shape
    order = np.arange(V, dtype=np.int64) if order is None else np.asarray(order, np.int64)
    rho = np.ascontiguousarray(np.asarray(albedo, dtype=np.float64)[order])
    total = np.empty((V, 3 * C))
    lit = np.empty((V, 3 * C), dtype=np.float32)
    _bounce_init_kernel(np.ascontiguousarray(np.asarray(T0)[order]), rho, total, lit)
    done = _iterate(indptr, indices, data, total, lit, rho, bounces, tolerance, order)
    out = np.empty((V, C, 3), np.float32)
    out[order] = total.reshape(V, C, 3)
    return out, done


def bounce_given(T0: np.ndarray, albedo: np.ndarray, indptr: np.ndarray, indices: np.ndarray,
                 data: np.ndarray, known: np.ndarray, bounces: int | None = None,
                 tolerance: float | None = None,
                 order: np.ndarray | None = None) -> tuple[NDArray[np.float32], int]:
    """Sum of bounces at the last n vertices of a mesh whose first ``start`` vertices'
    transfer is already known: (n, C, 3) float32 and the bounces applied.

    T0 (n, C) float64 direct transfer of vertices start..start+n-1, albedo (V, 3) of all
    V = start + n vertices, their bounce-operator rows (CSR: indptr (n+1,), indices in
    0..V-1, data float32), ``known`` (start, C, 3) the (converged) transfer of vertices
    0..start-1. Solves T = T0 + B (rho T) restricted to the new vertices with the known
    ones held fixed: their gathered light is one sparse product, then the new-to-new
    part of B is bounced as :func:`bounce` does (to ``tolerance``, or ``bounces`` times;
    with a fixed count the light gathered from the known vertices already carries their
    own bounces, so it is exact only for converged transfer, the default). ``order``
    (n,): the new vertices (0..n-1) in the order their bounces visit them
    (:func:`locality_order` of their positions; None is vertex order), the same bits
    either way.
    """
    n, C = T0.shape
    start = known.shape[0]
    rho = np.ascontiguousarray(albedo, dtype=np.float64)
    total = np.repeat(np.asarray(T0, np.float64)[:, :, None], 3, axis=2)
    row = np.repeat(np.arange(n), np.diff(indptr))
    old = indices < start
    if bounces != 0 and np.any(old):
        j = indices[old]
        gathered = (data[old].astype(np.float64)[:, None, None] * rho[j][:, None, :]
                    * np.asarray(known[j], np.float64))
        np.add.at(total, row[old], gathered)
    keep = ~old
    sub_indptr = np.concatenate([[0], np.cumsum(np.bincount(row[keep], minlength=n))])
    order = np.arange(n, dtype=np.int64) if order is None else np.asarray(order, np.int64)
    sub_indices = _places(order)[indices[keep] - start]  # columns as places (:func:`assemble`)
    sub_data = np.ascontiguousarray(data[keep])
    rho_new = np.ascontiguousarray(rho[start:][order])
    lit = (rho_new[:, None, :] * total[order]).reshape(n, 3 * C).astype(np.float32)
    total = np.ascontiguousarray(total[order].reshape(n, 3 * C))
    done = _iterate(sub_indptr.astype(np.int64), sub_indices, sub_data, total, lit, rho_new,
                    bounces, tolerance, order)
    out = np.empty((n, C, 3), np.float32)
    out[order] = total.reshape(n, C, 3)
    return out, done


def _iterate(indptr, indices, data, total, lit, rho, bounces, tolerance, order):
    """Apply the operator to ``lit`` (V, 3C) float32 until converged or ``bounces``
    times, accumulating into ``total`` (V, 3C) float64 in place (buffers and rho in
    ``order``, :func:`_bounce_kernel`); the bounces applied."""
    V = total.shape[0]
    nxt = np.empty_like(lit)
    peak = np.empty((V, 2, 3))
    active = np.ones(3, dtype=np.bool_)
    done = np.zeros(3, dtype=np.int64)  # bounces applied per channel
    b = 0
    while np.any(active) and (tolerance is not None or b < bounces):
        _bounce_kernel(indptr, indices, data, lit, rho, active, total, nxt, peak, order)
        lit, nxt = nxt, lit
        b += 1
        done[active] = b
        if tolerance is None:
            continue
        cur_max, total_max = peak.max(axis=0)
        for c in range(3):
            if not active[c]:
                continue
            if cur_max[c] <= tolerance * max(total_max[c], 1e-300):
                active[c] = False
            elif b >= MAX_BOUNCES:
                log.warning("interreflection did not reach tolerance %g in %d bounces "
                            "(channel %d)", tolerance, MAX_BOUNCES, c)
                active[c] = False
    return int(done.max())
