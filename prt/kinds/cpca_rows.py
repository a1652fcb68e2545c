"""The stored form of CPCA-compressed rows (:class:`CpcaRows`): cluster means, per-cluster
orthonormal components, per-vertex cluster and weights, and how a transfer file holds them
(layout version :data:`LAYOUT`). The compressed kinds that shade them are
:mod:`prt.kinds.cpca`."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from prt.errors import PrtError
from prt.kinds.cpca_kernel import (
    Tiles,
    combine,
    frame_products,
    matrix_products,
    output_offsets,
    shade3,
    tiles,
    vector_products,
)
from prt.kinds.vector import CHANNEL

__all__ = ["LAYOUT", "PREFIX", "READS", "CpcaRows", "index_dtype", "names"]

#: The prefix of a compressed kind's name, before its source kind's.
PREFIX = "cpca_"

#: The version of the CPCA members' layout in a transfer file (1: the first, bases and
#: weights padded, no ranks, no layout member; 2: :class:`CpcaRows`, ranks and unpadded
#: bases and weights; 3: as 2, and the means and bases may be float16, and a per-channel
#: glossy kind's matrices may be stored one row per channel with a basis shared by the
#: channels, :class:`prt.kinds.cpca.CpcaGlossy`; 4: as 3, and the vertices' cluster
#: indices stored in the narrowest unsigned type that holds K - 1, :func:`index_dtype`).
#: Files are written as :data:`LAYOUT`; loading reads :data:`READS` and refuses any other.
LAYOUT = 4

#: The layout versions loading reads (a layout-2 file is a layout-3 one with float32
#: means and bases and one matrix row per glossy vertex; layouts 2 and 3 store the
#: cluster indices as int32).
READS = (2, 3, 4)


def index_dtype(K: int) -> np.dtype:
    """The stored type of cluster indices in [0, K): uint8 up to K = 256, then uint16,
    then uint32 (a quarter of int32's bytes for the usual K <= 256: 13% of a bunny file
    at K = 128, N = 8 in float16)."""
    for t in (np.uint8, np.uint16):
        if K <= np.iinfo(t).max + 1:
            return np.dtype(t)
    return np.dtype(np.uint32)


@dataclass(eq=False)
class CpcaRows:
    """CPCA of V rows of D floats (the compressed form of a vector kind).

    Attributes
    ----------
    base : str, the source kind (``scalar`` or ``channel`` for vector transfer; the
        glossy kind's name for matrices)
    means : (K, D) float32 or float16, cluster means
    bases : (K, N, D) of the means' type, components per cluster, orthonormal in the
        fit's metric (plainly, or for glossy matrices fitted in the radiance metric
        after scaling by :func:`prt.compress.transfer.radiance_scale`; float16:
        orthonormal to its rounding, ~1e-3; the stored error is that of the rounded form)
    cluster : (V,) int32 in [0, K)
    weights : (V, N) float32 or float16
    error : float, total squared reconstruction error sum_v |x_v - x~_v|^2 of the stored
        (rounded) form
    energy : float, sum_v |x_v|^2 of the source rows (error / energy is the relative
        squared error)
    ranks : (K,) int32, n_k <= N, the components cluster k uses (variable rate,
        ``prt compress --error``); its basis rows and its vertices' weights past n_k are
        zero. None (all N, fixed rate) is made into that array.

    In a file the bases and weights are stored without those zeros (:meth:`members`):
    bases (sum_k n_k, D), weights (sum_v n_k(v),), cluster by cluster and vertex by
    vertex, under the layout version :data:`LAYOUT`.
    """

    base: str
    means: np.ndarray
    bases: np.ndarray
    cluster: np.ndarray
    weights: np.ndarray
    error: float
    energy: float
    #: None (fixed rate) is made into the full array by __post_init__
    ranks: np.ndarray = None  # type: ignore[assignment]
    #: the per-frame form of the means and components (:meth:`vector_stack` for vector
    #: rows, the glossy kind's form of :meth:`stack` for matrix rows), made once by the
    #: kind's ``pack``; None in the plain form (then made per call)
    stacked: np.ndarray | None = None
    #: the weights as the kernels read them (:class:`prt.kinds.cpca_kernel.Tiles`:
    #: sorted by cluster, or for the channel rows of ``--share-channels`` by (cluster,
    #: channel), float32, decoded from float16 once), made by ``pack``; None in the
    #: plain form (then made per call)
    tiled: Tiles | None = None
    #: for matrix rows, the tiles' lanes' places in the transferred radiance
    #: (:func:`prt.kinds.cpca_kernel.output_offsets`), made by ``pack``; None in the
    #: plain form (then made per call)
    offsets: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.ranks is None and np.ndim(self.bases) == 3:
            self.ranks = np.full(np.shape(self.bases)[0], np.shape(self.bases)[1], np.int32)

    @property
    def kind(self) -> str:
        return PREFIX + self.base

    @property
    def clusters(self) -> int:
        return int(self.means.shape[0])

    @property
    def components(self) -> int:
        return int(self.bases.shape[1])

    @property
    def shape(self) -> tuple[int, ...]:
        """The source kind's plain shape (V, C[, 3])."""
        lanes = 3 if self.base == CHANNEL.name else 1
        C = self.means.shape[1] // lanes
        return (self.cluster.shape[0], C) + ((3,) if lanes == 3 else ())

    @property
    def dtype(self) -> np.dtype:
        return self.weights.dtype

    @property
    def variable(self) -> bool:
        """Whether clusters use different numbers of components (variable rate)."""
        return self.clusters > 0 and bool(np.any(self.ranks != self.components))

    @property
    def stored_weights(self) -> int:
        """sum_v n_k(v): the weights a file stores."""
        return int(self.ranks[self.cluster].sum()) if self.cluster.size else 0

    @property
    def nbytes(self) -> int:
        """Bytes stored in a file (without the zero padding of variable rate; the
        per-frame form made by ``pack`` is not counted)."""
        D = self.means.shape[1]
        return (int(self.means.nbytes) + int(self.ranks.sum()) * D * self.bases.itemsize
                + self.cluster.size * index_dtype(self.clusters).itemsize
                + int(self.ranks.nbytes)
                + self.stored_weights * self.weights.dtype.itemsize)

    @property
    def relative_error(self) -> float:
        """sqrt(error / energy): the relative RMS reconstruction error (0 for 0 rows)."""
        return math.sqrt(self.error / self.energy) if self.energy > 0 else 0.0

    def reconstruct(self) -> NDArray[np.float32]:
        """(V, D) float32 rows m_k + w_v B_k."""
        W = self.weights.astype(np.float64)
        out = self.means.astype(np.float64)[self.cluster]
        for k in range(self.clusters):
            at = self.cluster == k
            out[at] += W[at] @ self.bases[k].astype(np.float64)
        return out.astype(np.float32)

    def check(self, what: str) -> tuple[int, int]:
        """Validate shapes, types and ranges; returns (V, D)."""
        K = self.means.shape[0] if np.ndim(self.means) == 2 else 0
        D = np.shape(self.means)[-1] if np.ndim(self.means) == 2 else 0
        V = np.shape(self.cluster)[0] if np.ndim(self.cluster) == 1 else -1
        N = np.shape(self.bases)[1] if np.ndim(self.bases) == 3 else -1
        ok = (K >= 1 and V >= 0 and 0 <= N <= D
              and self.means.dtype in (np.float32, np.float16)
              and np.shape(self.bases) == (K, N, D) and self.bases.dtype == self.means.dtype
              and self.cluster.dtype == np.int32 and np.shape(self.weights) == (V, N)
              and self.weights.dtype in (np.float32, np.float16)
              and np.shape(self.ranks) == (K,) and self.ranks.dtype == np.int32
              and (K == 0 or 0 <= self.ranks.min() <= self.ranks.max() <= N))
        if not ok:
            raise PrtError(f"{what}: CPCA arrays must be means (K, D) float32/float16, "
                           "bases (K, N, D) of that type, cluster (V,) int32, weights (V, N) "
                           "float32/float16, ranks (K,) int32 in [0, N]; got means "
                           f"{np.shape(self.means)}, bases "
                           f"{np.shape(self.bases)}, cluster {np.shape(self.cluster)}, "
                           f"weights {np.shape(self.weights)}")
        if V and (self.cluster.min() < 0 or self.cluster.max() >= K):
            raise PrtError(f"{what}: CPCA cluster indices outside [0, {K})")
        return V, D

    def members(self, prefix: str) -> dict[str, np.ndarray | np.generic]:
        """The transfer-file members (:func:`names`) of these rows: bases and weights
        without their zero padding (class docstring)."""
        N = self.components
        used = np.arange(N)[None, :] < self.ranks[:, None]  # (K, N)
        return {f"{prefix}layout": np.int64(LAYOUT), f"{prefix}means": self.means,
                f"{prefix}bases": self.bases[used], f"{prefix}ranks": self.ranks,
                f"{prefix}cluster": self.cluster.astype(index_dtype(self.clusters)),
                f"{prefix}weights": self.weights[used[self.cluster]],
                f"{prefix}clusters": np.int64(self.clusters),
                f"{prefix}components": np.int64(N),
                f"{prefix}error": np.array([self.error, self.energy])}

    @classmethod
    def from_members(cls, base: str, read: Callable[[str], np.ndarray],
                     prefix: str) -> CpcaRows:
        """The rows a file stores (:meth:`members`), padded again; PrtError when the
        layout version, the counts or the array sizes disagree."""
        layout = int(read(f"{prefix}layout"))
        if layout not in READS:
            raise PrtError(f"CPCA layout version {layout}, but this prt reads versions "
                           f"{', '.join(map(str, READS))}: re-run prt compress on the "
                           "uncompressed file")
        err = np.asarray(read(f"{prefix}error"), np.float64).reshape(-1)
        means, ranks, cluster = (read(f"{prefix}{n}") for n in ("means", "ranks", "cluster"))
        bases, weights = read(f"{prefix}bases"), read(f"{prefix}weights")
        K, N = int(read(f"{prefix}clusters")), int(read(f"{prefix}components"))
        ok = (np.ndim(means) == 2 and len(means) == K and np.shape(ranks) == (K,)
              and ranks.dtype == np.int32 and np.ndim(cluster) == 1
              and (layout > 2 or means.dtype == bases.dtype == np.float32)
              and cluster.dtype == (index_dtype(K) if layout > 3 else np.int32)
              and np.ndim(bases) == 2
              and np.shape(bases)[1] == np.shape(means)[1] and np.ndim(weights) == 1
              and err.size == 2)
        ok = ok and K >= 1 and 0 <= ranks.min() <= ranks.max() <= N and (
            cluster.size == 0 or 0 <= cluster.min() <= cluster.max() < K)
        if not ok or len(bases) != ranks.sum() or len(weights) != ranks[cluster].sum():
            raise PrtError(f"CPCA arrays disagree with K = {K}, N = {N} and the ranks "
                           "(corrupt transfer file?)")
        used = np.arange(N)[None, :] < ranks[:, None]
        full_bases = np.zeros((K, N, means.shape[1]), bases.dtype)
        full_bases[used] = bases
        full_weights = np.zeros((cluster.size, N), weights.dtype)
        full_weights[used[cluster]] = weights
        cluster = cluster.astype(np.int32)  # the kernels' index type
        return cls(base, means, full_bases, cluster, full_weights, float(err[0]),
                   float(err[1]), ranks)

    def stack(self) -> NDArray[np.float32]:
        """(K (N + 1), D) float32: each cluster's mean then its components, in order
        (float16 means and bases decoded)."""
        K, N, D = self.bases.shape
        return np.concatenate([self.means[:, None, :], self.bases], axis=1,
                              dtype=np.float32).reshape(K * (N + 1), D)

    def vector_stack(self) -> NDArray[np.float64]:
        """(lanes, C, K (N + 1)) float64: :meth:`stack` of vector rows (lanes 3 for
        ``channel``, 1 for ``scalar``) as :func:`prt.kinds.cpca_kernel.vector_products`
        reads it: per lane a (C, K (N + 1)) matrix."""
        C = self.shape[1]
        X = self.stack().astype(np.float64)
        return np.ascontiguousarray(X.reshape(X.shape[0], C, -1).transpose(2, 1, 0))

    def frame_tiles(self, per: int = 1) -> Tiles:
        """The weights as the kernels read them (:attr:`tiled`, else made now). With
        ``per`` > 1 the rows are each vertex's ``per`` channel rows (row per g + c), tiled
        by (cluster, channel) q = per k + c, as :func:`prt.kinds.cpca_kernel.combine`
        reads them."""
        if self.tiled is not None:
            return self.tiled
        cluster = self.cluster.astype(np.int64)
        if per > 1:
            cluster = cluster * per + np.arange(cluster.size) % per
        return tiles(cluster, self.weights)

    def combine(self, S: np.ndarray, light: np.ndarray, out: np.ndarray, per: int = 1) -> int:
        """out (G, C, 3) float32, the transferred radiance of matrix rows: the products
        of the stacked means and components S (:func:`prt.kinds.cpca_kernel.matrix_products`)
        with the lighting L (C, 3) float64, then for each of a vertex's ``per`` rows
        (R = per G; 3 for the channel rows of ``--share-channels``, which take their
        channel of their cluster's (C, 3) products) P_k,0 + sum_n w_r,n P_k,n in float32
        (:func:`prt.kinds.cpca_kernel.combine`). Returns the count of rows with a
        non-finite result."""
        if not out.shape[0]:
            return 0
        K, N = self.clusters, self.components
        C = light.shape[0]
        products = np.empty((K * (N + 1), C, 3), np.float32)
        matrix_products(S, light, products)
        t = self.frame_tiles(per)
        lanes = self.offsets if self.offsets is not None else output_offsets(t.dest, 3 * C // per, per)
        return int(combine(t.cluster, lanes, t.weights, self.ranks,
                           *frame_products(products, K, N, per), per, out.reshape(-1)))

    def shade(self, light: np.ndarray, albedo: np.ndarray, out: np.ndarray,
              slots: bool = False) -> int:
        """out (V, 3) float32 = albedo / pi times the transfer (vector rows) applied to
        the lighting L (C, 3) float64: the K (N + 1) products
        (:func:`prt.kinds.cpca_kernel.vector_products`, from :attr:`stacked` when packed),
        then N multiply-adds per channel per vertex
        (:func:`prt.kinds.cpca_kernel.shade3`). albedo (V, 3) float32, C-contiguous.
        With ``slots``, albedo and out are (S, 3) in the tiles' slot order instead
        (:attr:`prt.kinds.cpca_kernel.Tiles.slot`, S = T TILE).
        Returns the count of vertices with a non-finite result."""
        K, N = self.clusters, self.components
        if not out.shape[0]:
            return 0
        X = self.stacked if self.stacked is not None else self.vector_stack()
        P0, PN = np.empty((K, 3), np.float32), np.empty((K, N, 3), np.float32)
        vector_products(X, light, K, P0, PN)
        t = self.frame_tiles()
        dest = t.dest[:0] if slots else t.dest
        return int(shade3(t.cluster, dest, t.weights, self.ranks, P0, PN, albedo, out))


def names(prefix: str) -> tuple:
    """The transfer-file members of a :class:`CpcaRows` under ``prefix``: the layout
    version, means, bases, ranks, cluster, weights, the counts K (clusters) and N
    (components), and error [error, energy]."""
    return tuple(prefix + n for n in ("layout", "means", "bases", "ranks", "cluster",
                                      "weights", "clusters", "components", "error"))
