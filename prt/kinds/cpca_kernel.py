"""The per-vertex kernels of the compressed (CPCA) kinds (:mod:`prt.kinds.cpca`): each
output row's values from its cluster's per-frame products and its weights.

The vector kinds (:func:`shade3`) read the weights in :class:`Tiles` (made once per load
by ``pack``; never stored, so files are unchanged): the vertices are taken in windows of
:data:`WINDOW` consecutive rows; within a window they are sorted by cluster (stable) and
each cluster's run is padded with zero weights to a multiple of :data:`TILE` rows, so
that every tile of TILE rows belongs to one cluster. A tile stores its cluster, its rows'
output indices (``dest``, -1 for padding) and its weights transposed, (N, TILE) float32
(float16 weights decoded once at load). A frame then broadcasts the tile's cluster
products and does, per component n, one multiply-add per output over TILE contiguous
lanes (TILE = 32 float32 is four AVX2 registers per output), and writes each row's
outputs either through ``dest`` (vertex order: a scatter, which the window keeps within
2^15 rows whatever the vertex order) or in *slot order*: row t TILE + j of the output
holds tile t's lane j (``Tiles.slot`` maps each vertex to its slot). A renderer reads
slot order (:attr:`prt.shading.shade.PackedTransfer.slot_of`: its faces renumbered
once, its albedo permuted once), so its frames stream albedo and radiance sequentially:
at 1M vertices that is 1.5-2x as fast as the scatter, which took more than half of
the kernel's time (README, *Compressed transfer*).

Variable rate (``prt compress --error``) runs each tile to its cluster's own rank n_k,
so fewer stored weights are also less work.

The glossy transferred radiance (:func:`combine`: E = 3C outputs per row, or C per
channel row of ``--share-channels``, whose rows are tiled by (cluster, channel)) reads
the same tiles: per tile, :data:`OUTPUTS` outputs at a time are accumulated over its
TILE lanes (OUTPUTS x TILE float32 in registers across the components) and written to
their rows' places in the (G, C, 3) transferred radiance. Against rows in file order
with one float32 dot product of length N per output (the previous kernel, same run) this
measured 2.0-2.15x as fast for channel rows, which need no (3G, C) buffer and transpose
any more, and 1.15-1.2x for rows of 3C. Its per-frame
products are float32 matrix products of the stacked means and components with the
lighting (:func:`matrix_products`). Against the uncompressed kernels: README,
*Compressed transfer*. The float32
rounding (about N 2^-24 relative to the terms) is four orders of magnitude below the
compression error (~1e-3 relative); the sums are reassociated
(:data:`prt._jit.pjit_reassoc`) so that they vectorise, and have no second form to agree
with bit for bit.
"""

import math
from dataclasses import dataclass

import numpy as np
from numba import prange
from numpy.typing import NDArray

from prt._jit import jit, pjit_reassoc

#: Rows per tile: the contiguous lanes of the multiply-adds (four AVX2 registers of
#: float32 per output). In development 16 and 8 let the compiler spill the accumulators
#: to memory; 64 doubles the per-cluster padding.
TILE = 32

#: Consecutive rows sorted by cluster together: the reach of the output scatter (2^15
#: vertices of float32 albedo and radiance: 768 KiB, within L2).
WINDOW = 1 << 15

#: Tiles per parallel task of :func:`shade3` and :func:`combine`.
_TASK = 32

#: Outputs per tile that :func:`combine` accumulates at once (4 x TILE float32; the
#: kernel is written for 4). In development 2 measured within the noise of 4 (up to 8%
#: faster on one thread, the same on two), 1 half as fast, 16-lane tiles no faster.
OUTPUTS = 4



@dataclass(frozen=True, eq=False)
class Tiles:
    """The weights of R rows in the kernel's layout (module docstring).

    Attributes
    ----------
    cluster : (T,) int32, the cluster of each tile
    dest : (T, TILE) int32, each lane's row in [0, R), -1 for padding (only after a
        tile's rows)
    weights : (T, N, TILE) float32, zero for padding
    slot : (R,) int32, each row's slot t TILE + j (its tile t and lane j): the inverse
        of ``dest``; the slot order has T TILE rows, padding included
    """

    cluster: np.ndarray
    dest: np.ndarray
    weights: np.ndarray
    slot: np.ndarray

    @property
    def nbytes(self) -> int:
        """Bytes a frame reads: every tile's cluster, output indices and weights."""
        return int(self.cluster.nbytes + self.dest.nbytes + self.weights.nbytes)


def tiles(cluster: np.ndarray, weights: np.ndarray) -> Tiles:
    """The :class:`Tiles` of rows with clusters ``cluster`` (R,) int and weights ``weights``
    (R, N) float32 or float16 (decoded exactly to float32)."""
    cluster = np.asarray(cluster, np.int64)
    R, N = np.shape(weights)
    window = np.arange(R) // WINDOW
    key = window * (int(cluster.max()) + 1 if R else 1) + cluster  # (window, cluster)
    order = np.argsort(key, kind="stable")
    runs, first, counts = np.unique(key[order], return_index=True, return_counts=True)
    n_tiles = -(-counts // TILE)
    start = np.concatenate([[0], np.cumsum(n_tiles)[:-1]]) * TILE  # each run's first slot
    run = np.repeat(np.arange(runs.size), counts)  # of each sorted row
    slot = start[run] + np.arange(R) - first[run]
    T = int(n_tiles.sum())
    dest = np.full(T * TILE, -1, np.int32)
    dest[slot] = order
    W = np.zeros((T * TILE, N), np.float32)
    W[slot] = weights[order]
    per_run = cluster[order][first] if R else np.zeros(0, np.int64)
    slot_of = np.empty(R, np.int32)
    slot_of[order] = slot
    return Tiles(np.repeat(per_run, n_tiles).astype(np.int32), dest.reshape(T, TILE),
                 np.ascontiguousarray(W.reshape(T, TILE, N).transpose(0, 2, 1)), slot_of)


def vector_products(X: np.ndarray, L: np.ndarray, K: int, P0: np.ndarray,
                    PN: np.ndarray) -> None:
    """The vector kinds' per-frame products, divided by pi: with m = k (N + 1) + n,
    P0[k, c] = y[c, k (N + 1)] / pi and PN[k, n, c] = y[c, k (N + 1) + 1 + n] / pi,
    y[c, m] = sum_i X[l, i, m] L[i, c] in float64, l = c for per-channel rows (3 lanes), 0
    for scalar ones (1 lane).

    X (lanes, C, K (N + 1)) float64, the stacked means and components
    (:meth:`prt.kinds.cpca_rows.CpcaRows.vector_stack`); L (C, 3) float64; P0 (K, 3),
    PN (K, N, 3) float32. One batched matrix product (BLAS: 3x faster than a numba loop
    over the K (N + 1) rows, which did not vectorise), then :func:`_split`.
    """
    y = np.matmul(np.ascontiguousarray(L.T)[:, None, :], X)[:, 0]  # (3, M)
    _split(y, K, P0, PN)


@jit
def _split(y: np.ndarray, K: int, P0: np.ndarray, PN: np.ndarray) -> None:
    """P0, PN of :func:`vector_products` from its sums y (3, K (N + 1))."""
    N = y.shape[1] // K - 1
    inv_pi = 1.0 / math.pi
    for k in range(K):
        for c in range(3):
            P0[k, c] = y[c, k * (N + 1)] * inv_pi
            for n in range(N):
                PN[k, n, c] = y[c, k * (N + 1) + 1 + n] * inv_pi


@pjit_reassoc
def shade3(tc: np.ndarray, dest: np.ndarray, W: np.ndarray, ranks: np.ndarray,
           P0: np.ndarray, PN: np.ndarray, albedo: np.ndarray, out: np.ndarray) -> int:
    """out[v, c] = albedo[v, c] (P0[k, c] + sum_{n < ranks[k]} w[v, n] PN[k, n, c]): the
    vector kinds' :func:`combine` (E = 3, per = 1) times the albedo, the products already
    divided by pi (:func:`vector_products`), the three outputs' accumulators held across
    the components.

    With ``dest`` the tiles' (T, TILE) output rows, albedo and out are (V, 3) float32 in
    vertex order; with ``dest`` empty ((0, TILE)), they are (T TILE, 3) in slot order
    (row t TILE + j for tile t's lane j; padding rows get 0 when their albedo is 0).
    Returns the count of vertices with a non-finite result."""
    T = W.shape[0]
    slots = dest.shape[0] == 0
    n_tasks = (T + _TASK - 1) // _TASK
    bad = np.zeros(n_tasks, np.int64)
    for task in prange(n_tasks):
        acc = np.empty((3, TILE), np.float32)
        for t in range(task * _TASK, min(T, (task + 1) * _TASK)):
            k = tc[t]
            q0, q1, q2 = P0[k, 0], P0[k, 1], P0[k, 2]
            for j in range(TILE):
                acc[0, j] = q0
                acc[1, j] = q1
                acc[2, j] = q2
            for n in range(ranks[k]):
                p0, p1, p2 = PN[k, n, 0], PN[k, n, 1], PN[k, n, 2]
                for j in range(TILE):
                    w = W[t, n, j]
                    acc[0, j] += w * p0
                    acc[1, j] += w * p1
                    acc[2, j] += w * p2
            if slots:
                # contiguous rows: the sequential reads and writes of a frame's layout;
                # padding lanes have zero weights, so they count only if the products do
                s0 = t * TILE
                for j in range(TILE):
                    r = acc[0, j] * albedo[s0 + j, 0]
                    g = acc[1, j] * albedo[s0 + j, 1]
                    b = acc[2, j] * albedo[s0 + j, 2]
                    out[s0 + j, 0], out[s0 + j, 1], out[s0 + j, 2] = r, g, b
                    if not (finite(r) and finite(g) and finite(b)):
                        bad[task] += 1
                continue
            for j in range(TILE):
                v = dest[t, j]
                if v < 0:
                    break  # padding, only after the tile's rows
                r = acc[0, j] * albedo[v, 0]
                g = acc[1, j] * albedo[v, 1]
                b = acc[2, j] * albedo[v, 2]
                out[v, 0], out[v, 1], out[v, 2] = r, g, b
                if not (math.isfinite(r) and math.isfinite(g) and math.isfinite(b)):
                    bad[task] += 1
    return bad.sum()


@jit
def finite(x: float) -> bool:
    """math.isfinite(x), compiled without fastmath: inside a reassociating kernel the
    test of a reassociated sum was folded away (NaN and Inf weights went uncounted)."""
    return math.isfinite(x)


@pjit_reassoc
def matrix_products(S: np.ndarray, L: np.ndarray, out: np.ndarray) -> None:
    """The glossy per-frame products out[m, i, c] = sum_j M_m[i, j(, c)] L[j, c] of the
    stacked means and components M_m (C, C) or (C, C, 3), float32 dot products.

    S (lanes, M C, C) float32, lane c holding channel c of every matrix, rows (m, i),
    one lane when the three channels share the matrix (``pack`` of the compressed glossy
    kinds); L (C, 3) float64; out (M, C, 3) float32. A numba loop, not BLAS: OpenBLAS's
    threads, spinning after the product, took the cores from :func:`combine`'s right
    after it (a frame's M L went from 1.7 ms to 8 ms in development)."""
    R, C = S.shape[1], S.shape[2]
    lanes = S.shape[0]
    L32 = np.empty((3, C), np.float32)
    for j in range(C):
        for c in range(3):
            L32[c, j] = L[j, c]
    flat = out.reshape(R, 3)
    for r in prange(R):
        # the three channels' sums side by side over j (one load of a shared row per j):
        # 30% faster than three dot products in development
        y0, y1, y2 = np.float32(0.0), np.float32(0.0), np.float32(0.0)
        if lanes == 1:
            for j in range(C):
                s = S[0, r, j]
                y0 += s * L32[0, j]
                y1 += s * L32[1, j]
                y2 += s * L32[2, j]
        else:
            for j in range(C):
                y0 += S[0, r, j] * L32[0, j]
                y1 += S[1, r, j] * L32[1, j]
                y2 += S[2, r, j] * L32[2, j]
        flat[r, 0] = y0
        flat[r, 1] = y1
        flat[r, 2] = y2


def frame_products(P: np.ndarray, K: int, N: int, per: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """The layout :func:`combine` reads of the per-frame products P (K (N + 1), E per),
    each cluster's mean's then its components' (a product's E per values in (e, c)
    order, c the row of a vertex's ``per`` rows it serves): (P0 (K per, E),
    PN (K per, N, E)) float32, row k per + c for cluster k and channel row c."""
    P = np.asarray(P).reshape(K, N + 1, -1, per).transpose(0, 3, 1, 2)
    E = P.shape[3]
    return (np.ascontiguousarray(P[:, :, 0].reshape(K * per, E), np.float32),
            np.ascontiguousarray(P[:, :, 1:].reshape(K * per, N, E), np.float32))


def output_offsets(dest: np.ndarray, E: int, per: int = 1) -> NDArray[np.int64]:
    """(T, TILE) int64: each lane's first output in the flat (G E per) transferred
    radiance that :func:`combine` writes, from the tiles' rows ``dest`` (row r = per g + c
    starts at g E per + c), -1 for padding. Made once per load: a division per lane in
    the kernel cost it a third of its time."""
    g = dest // per
    return np.where(dest < 0, -1, g.astype(np.int64) * (E * per) + (dest - g * per))


@pjit_reassoc
def combine(tc: np.ndarray, lanes: np.ndarray, W: np.ndarray, ranks: np.ndarray,
            P0: np.ndarray, PN: np.ndarray, per: int, out: np.ndarray) -> int:
    """out[g E per + e per + c] = P0[q, e] + sum_{n < ranks[k]} w[r, n] PN[q, n, e] for
    row r = per g + c of cluster k, q = per k + c, in float32: the glossy transferred
    radiance (per = 1: a row's E = 3C outputs; per = 3: the three channel rows of
    ``--share-channels``, C outputs each, interleaved in the vertex's (C, 3)).

    tc (T,) int32, W (T, N, TILE) float32: the :class:`Tiles` of the rows with clusters
    per k + c (each tile one q); lanes (T, TILE) int64 their :func:`output_offsets`;
    ranks (K,) int32; P0 (K per, E), PN (K per, N, E) float32 (:func:`frame_products`);
    out (G E per,) float32. Returns the count of rows with a non-finite result (a row
    whose outputs sum beyond the float32 range counts too).
    """
    T, E = W.shape[0], P0.shape[1]
    n_tasks = (T + _TASK - 1) // _TASK
    bad = np.zeros(n_tasks, np.int64)
    for task in prange(n_tasks):
        acc = np.empty((OUTPUTS, TILE), np.float32)
        check = np.empty(TILE, np.float32)
        for t in range(task * _TASK, min(T, (task + 1) * _TASK)):
            q = tc[t]
            n_k = ranks[q // per]
            for j in range(TILE):
                check[j] = 0.0
            for e0 in range(0, E, OUTPUTS):
                # the last group repeats output E - 1 (written twice, the same value)
                e1, e2, e3 = min(e0 + 1, E - 1), min(e0 + 2, E - 1), min(e0 + 3, E - 1)
                a0, a1, a2, a3 = P0[q, e0], P0[q, e1], P0[q, e2], P0[q, e3]
                for j in range(TILE):
                    acc[0, j] = a0
                    acc[1, j] = a1
                    acc[2, j] = a2
                    acc[3, j] = a3
                for n in range(n_k):
                    p0, p1, p2, p3 = PN[q, n, e0], PN[q, n, e1], PN[q, n, e2], PN[q, n, e3]
                    for j in range(TILE):
                        w = W[t, n, j]
                        acc[0, j] += w * p0
                        acc[1, j] += w * p1
                        acc[2, j] += w * p2
                        acc[3, j] += w * p3
                for j in range(TILE):  # NaN and Inf survive the sum: one test per row
                    check[j] += acc[0, j] + acc[1, j] + acc[2, j] + acc[3, j]
                for j in range(TILE):
                    o = lanes[t, j]
                    if o < 0:
                        break  # padding, only after the tile's rows
                    out[o + e0 * per] = acc[0, j]
                    out[o + e1 * per] = acc[1, j]
                    out[o + e2 * per] = acc[2, j]
                    out[o + e3 * per] = acc[3, j]
            for j in range(TILE):
                if lanes[t, j] >= 0 and not finite(check[j]):
                    bad[task] += 1
    return bad.sum()
