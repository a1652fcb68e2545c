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

The glossy transferred radiance (:func:`combine`, 3C outputs per row) keeps the rows in
file order: each output one float32 dot product of length N, which measured 1.7x faster
there than the tiles (whose scattered writes of 3C values per row outweigh the broadcast
products). Against the uncompressed kernels: README, *Compressed transfer*. The float32
rounding (about N 2^-24 relative to the terms) is four orders of magnitude below the
compression error (~1e-3 relative); the sums are reassociated
(:data:`prt._jit.pjit_reassoc`) so that they vectorise, and have no second form to agree
with bit for bit.
"""

import math
from dataclasses import dataclass

import numpy as np
from numba import prange

from prt._jit import jit, pjit_reassoc

#: Rows per tile: the contiguous lanes of the multiply-adds (four AVX2 registers of
#: float32 per output). In development 16 and 8 let the compiler spill the accumulators
#: to memory; 64 doubles the per-cluster padding.
TILE = 32

#: Consecutive rows sorted by cluster together: the reach of the output scatter (2^15
#: vertices of float32 albedo and radiance: 768 KiB, within L2).
WINDOW = 1 << 15

#: Tiles per parallel task of :func:`shade3`.
_TASK = 32

#: Rows per parallel task of :func:`combine`.
_ROWS_PER_TASK = 1024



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


def frame_products(P: np.ndarray, K: int, N: int) -> tuple[np.ndarray, np.ndarray]:
    """The glossy kernel's layout of the per-frame products P (K (N + 1), E), each
    cluster's mean's then its components': (P0 (K, E), PN (K, E, N)) float32."""
    P = np.asarray(P).reshape(K, N + 1, -1)
    return (np.ascontiguousarray(P[:, 0], np.float32),
            np.ascontiguousarray(P[:, 1:].transpose(0, 2, 1), np.float32))


@pjit_reassoc
def combine(cluster: np.ndarray, W: np.ndarray, P0: np.ndarray, PN: np.ndarray,
            out: np.ndarray) -> int:
    """out[r, e] = P0[k, e] + sum_n W[r, n] PN[k, e, n], k = cluster[r], in float32: the
    glossy transferred radiance (E = 3C outputs per row, or C per channel row).

    Rows in file order, each output one contiguous float32 dot product of length N over
    the row's weights (vectorised by reassociation). For E = 75 this measured 1.7x faster
    (one thread, same run) than the vector kinds' tiles (:func:`shade3`'s layout), whose
    scattered writes of E values per row outweigh the broadcast products here.

    cluster (R,) int32; W (R, N) float32, C-contiguous (decoded from float16 once by
    ``pack``); P0 (K, E), PN (K, E, N) float32 (:func:`frame_products`); out (R, E)
    float32. Returns the count of rows with a non-finite result.
    """
    R, N, E = W.shape[0], W.shape[1], P0.shape[1]
    n_blocks = (R + _ROWS_PER_TASK - 1) // _ROWS_PER_TASK
    bad = np.zeros(n_blocks, np.int64)
    for blk in prange(n_blocks):
        for r in range(blk * _ROWS_PER_TASK, min(R, (blk + 1) * _ROWS_PER_TASK)):
            k = cluster[r]
            ok = True
            for e in range(E):
                y = P0[k, e]
                for n in range(N):
                    y += W[r, n] * PN[k, e, n]
                out[r, e] = y
                ok = ok and finite(y)
            if not ok:
                bad[blk] += 1
    return bad.sum()
