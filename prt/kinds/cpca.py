"""Compressed transfer: clustered PCA (CPCA) of every other kind, shaded without
decompressing (kinds ``cpca_scalar``, ``cpca_channel``, ``cpca_glossy``,
``cpca_glossy_channel``; the fit is :mod:`prt.compress`).

Each vertex's transfer, flattened to a row x_v of D floats (D = C for ``scalar``, 3C for
``channel`` in (i, c) order; C*C or 3*C*C for a glossy matrix in (i, j[, c]) order), is
stored as x_v ~ m_k + sum_n w_v,n b_k,n: its cluster k = k(v), the cluster's mean m_k and
N components b_k,n (D,), orthonormal in the fit's metric, and its N weights w_v
(:class:`CpcaRows`).

Shading is linear in x, so a frame first applies the lighting L (C, 3) to each cluster's
mean and components, K (N + 1) products (dot products of length C per channel for vector
transfer, matrix-vector products for a glossy matrix), and then each vertex needs only

    y_v = P_k,0 + sum_n w_v,n P_k,n        (N multiply-adds per output)

for outputs y of E values: E = 3 (vector kinds: then L_o = rho / pi * y,
:func:`prt.kinds.cpca_kernel.shade3`) or 3C (glossy: the transferred radiance, fed to
the per-pixel path, :mod:`prt.render.glossy`; :func:`prt.kinds.cpca_kernel.combine`). The
per-cluster products are float64 sums (vector, rounded to float32) or float32 (glossy,
dot products), the per-vertex sums float32 over the weights, in cluster-sorted tiles
(:class:`prt.kinds.cpca_kernel.Tiles`). A compressed glossy transfer
(:class:`CpcaGlossy`) compresses the vector part of every vertex and the matrices of the
glossy vertices separately. The packed form (``pack``, once per load) is the plain one
with the stacked means and components in the layout of the per-frame products
(:meth:`CpcaRows.vector_stack` for vector transfer, float32 matrices by channel for
:func:`prt.kinds.cpca_kernel.matrix_products`) and the weights in the kernels' tiles
(:class:`prt.kinds.cpca_kernel.Tiles`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from prt.errors import PrtError
from prt.kinds.base import TransferKind
from prt.kinds.cpca_kernel import output_offsets
from prt.kinds.cpca_rows import PREFIX, CpcaRows, names
from prt.kinds.glossy import (
    GLOSSY,
    GLOSSY_CHANNEL,
    GlossyKind,
    GlossyTransfer,
    check_glossy_vertices,
)
from prt.kinds.registry import register
from prt.kinds.vector import CHANNEL, SCALAR, VectorKind

__all__ = ["CpcaGlossy", "CpcaRows", "compressed_kind", "full_matrices", "is_compressed",
           "symmetric_rows"]

def _triangle(C):
    """The (row, column) indices of the i <= j entries of a (C, C) matrix, row by row."""
    return np.triu_indices(C)


def symmetric_rows(M: np.ndarray) -> NDArray[np.float64]:
    """Rows (G, C (C + 1) / 2) float64 of symmetric matrices M (G, C, C): the i <= j
    entries, the off-diagonal ones times sqrt(2), so that a row's Euclidean norm is its
    matrix's Frobenius norm (a fit of the rows minimises the error of the full matrices,
    and its error is theirs). :func:`full_matrices` undoes it to float rounding."""
    M = np.asarray(M, np.float64)
    i, j = _triangle(M.shape[1])
    return M[:, i, j] * np.where(i == j, 1.0, math.sqrt(2.0))


def full_matrices(rows: np.ndarray) -> NDArray[np.float32]:
    """The symmetric (G, C, C) float32 matrices of rows (G, C (C + 1) / 2)
    (:func:`symmetric_rows`)."""
    C = (math.isqrt(8 * rows.shape[1] + 1) - 1) // 2
    i, j = _triangle(C)
    upper = np.asarray(rows, np.float64) * np.where(i == j, 1.0, math.sqrt(0.5))
    M = np.empty((rows.shape[0], C, C))
    M[:, i, j] = upper
    M[:, j, i] = upper
    return M.astype(np.float32)


def _shade_rows(rows, light, albedo, out, slots=False):
    return rows.shade(np.ascontiguousarray(light, np.float64),
                      np.ascontiguousarray(albedo, np.float32), out, slots)


class _Compressed:
    """What every compressed kind shares: the packed form is the plain one with its
    stacked means and components made once (``pack``), so it is its own plain form; and
    it cannot grow (refinement works on the source transfer, before compression)."""

    def unpack(self, data, n_vertices, n_coeffs):
        return data

    def concat(self, first, then):
        raise PrtError("compressed transfer cannot be grown: refine first, then compress")


class CpcaVectorKind(_Compressed, TransferKind):
    """CPCA of a vector kind (``vector_kind``): a :class:`CpcaRows`."""

    def __init__(self, vector_kind: VectorKind) -> None:
        self.vector_kind = vector_kind
        self.name = PREFIX + vector_kind.name
        self.shape_rule = f"CpcaRows of {vector_kind.name} {vector_kind.shape_rule}"
        self.members = names("cpca_")

    def matches(self, shape: tuple[int, ...]) -> bool:
        return False  # not a bare array: CpcaRows names its kind

    def plain_shape(self, n_vertices: int, n_coeffs: int) -> tuple[int, ...]:
        return self.vector_kind.plain_shape(n_vertices, n_coeffs)

    def bytes_per_vertex(self, n_coeffs: int, itemsize: int = 4) -> int:
        return self.vector_kind.bytes_per_vertex(n_coeffs, itemsize)  # an upper bound

    def check(self, coeffs: CpcaRows) -> tuple[int, int]:
        if not isinstance(coeffs, CpcaRows) or coeffs.base != self.vector_kind.name:
            raise PrtError(f"{self.name} transfer must be CpcaRows of "
                           f"{self.vector_kind.name}, got {type(coeffs).__name__}")
        V, D = coeffs.check(self.name)
        C = D // self.vector_kind.channels
        if C * self.vector_kind.channels != D or C < 1 or math.isqrt(C) ** 2 != C:
            raise PrtError(f"{self.name}: rows of {D} floats are not order**2 "
                           f"coefficients x {self.vector_kind.channels} channels")
        return V, C

    def pack(self, coeffs: CpcaRows) -> CpcaRows:
        """The stacked means and components in float64
        (:meth:`CpcaRows.vector_stack`) and the weights in the kernel's tiles
        (:class:`prt.kinds.cpca_kernel.Tiles`), once."""
        self.check(coeffs)
        if coeffs.stacked is not None:
            return coeffs
        return dataclasses.replace(coeffs, stacked=coeffs.vector_stack(),
                                   tiled=coeffs.frame_tiles())

    def decompress(self, coeffs: CpcaRows) -> NDArray[np.float32]:
        """The source kind's plain transfer (float32) reconstructed."""
        return coeffs.reconstruct().reshape(coeffs.shape)

    def shade(self, data: CpcaRows, n_vertices: int, light: np.ndarray, albedo: np.ndarray,
              out: np.ndarray, packed: bool, view: np.ndarray | None = None) -> int:
        return _shade_rows(data, light, albedo, out)

    def slot_order(self, data: CpcaRows) -> tuple[NDArray[np.int32], int]:
        """The tiles' slot order (:attr:`prt.kinds.cpca_kernel.Tiles.slot`): a frame
        writes each tile's rows contiguously, not scattered through the cluster sort."""
        t = data.frame_tiles()
        return t.slot, int(t.dest.size)

    def shade_slots(self, data: CpcaRows, light: np.ndarray, albedo: np.ndarray,
                    out: np.ndarray) -> int:
        return _shade_rows(data, light, albedo, out, slots=True)

    def features(self, coeffs: CpcaRows) -> NDArray[np.float64]:
        return self.vector_kind.features(self.decompress(coeffs))

    def to_members(self, coeffs: CpcaRows) -> dict[str, Any]:
        return coeffs.members("cpca_")

    def from_members(self, read: Callable[[str], Any]) -> CpcaRows:
        return CpcaRows.from_members(self.vector_kind.name, read, "cpca_")


@dataclass(eq=False)
class CpcaGlossy:
    """Compressed glossy transfer: ``vector`` (CpcaRows of the vector kind, every
    vertex) and ``matrix`` (CpcaRows of the G glossy vertices' flattened matrices), with
    the glossy attributes of :class:`prt.kinds.glossy.GlossyTransfer` (rows, normals,
    specular, exponent)."""

    base: str
    vector: CpcaRows
    matrix: CpcaRows
    rows: np.ndarray
    normals: np.ndarray
    specular: np.ndarray
    exponent: np.ndarray
    packed = True  # the plain form is the streamed one

    @property
    def kind(self) -> str:
        return PREFIX + self.base

    @property
    def shape(self) -> tuple[int, ...]:
        return self.vector.shape

    @property
    def dtype(self) -> np.dtype:
        return self.matrix.dtype

    @property
    def nbytes(self) -> int:
        return self.vector.nbytes + self.matrix.nbytes

    @property
    def glossy_rows(self) -> NDArray[np.intp]:
        return np.flatnonzero(self.rows >= 0)

    @property
    def rows_per_vertex(self) -> int:
        """Matrix rows per glossy vertex: 1 (a row of C*C floats, or of 3*C*C in
        (i, j, c) order), or 3 for per-channel matrices stored one row of C*C per
        channel, (g, c) at row 3 g + c, with means and components shared by the channels
        (``prt compress --share-channels``)."""
        G = int(np.count_nonzero(self.rows >= 0))
        return self.matrix.cluster.shape[0] // G if G else 1


class CpcaGlossyKind(_Compressed, GlossyKind):
    """CPCA of a glossy kind (``glossy_kind``): a :class:`CpcaGlossy`. Shading of the
    glossy vertices (:meth:`GlossyKind.shade`) is inherited: it calls
    :meth:`transferred` and :meth:`shade_diffuse`."""

    def __init__(self, glossy_kind: GlossyKind) -> None:
        super().__init__(PREFIX + glossy_kind.name, glossy_kind.vector_kind)
        self.glossy_kind = glossy_kind
        self.shape_rule = f"CpcaGlossy of {glossy_kind.name}"
        self.members = (names("cpca_vector_") + names("cpca_")
                        + ("glossy_rows", "glossy_normals", "specular", "exponent"))

    def check(self, coeffs: CpcaGlossy) -> tuple[int, int]:
        if not isinstance(coeffs, CpcaGlossy) or coeffs.base != self.glossy_kind.name:
            raise PrtError(f"{self.name} transfer must be a CpcaGlossy of "
                           f"{self.glossy_kind.name}, got {type(coeffs).__name__}")
        V, C = CPCA_KINDS[self.vector_kind.name].check(coeffs.vector)
        R, D = coeffs.matrix.check(self.name)
        if self.channels == 1 and D == C * (C + 1) // 2:  # the upper triangles
            D = C * C
        G = int(np.count_nonzero(np.asarray(coeffs.rows) >= 0)) if np.ndim(coeffs.rows) else -1
        shared = self.channels == 3 and D == C * C and G > 0 and R == 3 * G
        if D != C * C * self.channels and not shared:
            raise PrtError(f"{self.name}: matrix rows of {D} floats, expected "
                           f"{C * C * self.channels} (or {C * C}, three rows per glossy "
                           "vertex)")
        check_glossy_vertices(coeffs, V, R // 3 if shared else R)
        return V, C

    def decompress(self, coeffs: CpcaGlossy) -> GlossyTransfer:
        """The source kind's plain :class:`prt.kinds.glossy.GlossyTransfer` (float32)."""
        V, C = coeffs.shape[:2]
        M = coeffs.matrix.reconstruct()
        if self._symmetric(coeffs):
            M = full_matrices(M)
        if coeffs.rows_per_vertex == 3:  # rows (g, c): (G, 3, C, C) -> (G, C, C, 3)
            M = M.reshape(-1, 3, C, C).transpose(0, 2, 3, 1)
        want = (C, C) if self.channels == 1 else (C, C, 3)
        return GlossyTransfer(
            coeffs.vector.reconstruct().reshape(coeffs.vector.shape),
            np.ascontiguousarray(M).reshape((-1,) + want),
            coeffs.rows, coeffs.normals, coeffs.specular, coeffs.exponent)

    def pack(self, coeffs: CpcaGlossy) -> CpcaGlossy:
        """Both parts' stacked means and components in their per-frame form, once: the
        vector part's in float64, the matrices' as (lanes, K (N + 1) C, C) float32
        (:func:`prt.kinds.cpca_kernel.matrix_products`); and both parts' weights in
        tiles (:class:`prt.kinds.cpca_kernel.Tiles`)."""
        self.check(coeffs)
        if coeffs.matrix.stacked is not None:
            return coeffs
        per, C = coeffs.rows_per_vertex, coeffs.vector.shape[1]
        t = coeffs.matrix.frame_tiles(per)
        return dataclasses.replace(
            coeffs, vector=CPCA_KINDS[self.vector_kind.name].pack(coeffs.vector),
            matrix=dataclasses.replace(coeffs.matrix, stacked=self._packed_stack(coeffs),
                                       tiled=t,
                                       offsets=output_offsets(t.dest, 3 * C // per, per)))

    def _symmetric(self, coeffs):
        """Whether the matrix rows of ``coeffs`` are the upper triangles of symmetric
        matrices (C (C + 1) / 2 floats, :func:`symmetric_rows`; C = 1 is both forms)."""
        C, D = coeffs.vector.shape[1], coeffs.matrix.means.shape[1]
        return self.channels == 1 and D == C * (C + 1) // 2 and D != C * C

    def _packed_stack(self, coeffs):
        """The stacked means and components (lanes, K (N + 1) C, C) float32, rows (m, i)
        and columns j of each matrix, lane c its channel c (three lanes for rows of
        (i, j, c), one when the channels share a matrix)."""
        rows, C = coeffs.matrix, coeffs.vector.shape[1]
        X = rows.stack()
        if self._symmetric(coeffs):
            return full_matrices(X).reshape(1, -1, C)
        if X.shape[1] == C * C:  # one channel per row (glossy, or --share-channels)
            return np.ascontiguousarray(X.reshape(1, -1, C))
        return np.ascontiguousarray(X.reshape(-1, C, C, 3).transpose(3, 0, 1, 2)
                                    .reshape(3, -1, C))

    def transferred(self, data: CpcaGlossy, light: np.ndarray,
                    out: np.ndarray | None = None) -> NDArray[np.float32]:
        """(G, C, 3) float32 transferred radiance: each cluster's mean and components
        times the lighting (K (N + 1) matrix-vector products),
        then N multiply-adds per output for each glossy vertex
        (:meth:`prt.kinds.cpca_rows.CpcaRows.combine`)."""
        light = np.ascontiguousarray(light, np.float64)
        rows = data.matrix
        C, per = light.shape[0], data.rows_per_vertex
        G = rows.cluster.shape[0] // per
        out = np.empty((G, C, 3), np.float32) if out is None else out
        S = rows.stacked if rows.stacked is not None else self._packed_stack(data)
        if rows.combine(S, light, out, per):
            raise PrtError("compressed glossy transfer produced NaN/Inf (corrupt transfer "
                           "file?)")
        return out

    def shade_diffuse(self, data: CpcaGlossy, n_vertices: int, light: np.ndarray,
                      albedo: np.ndarray, out: np.ndarray) -> int:
        bad = _shade_rows(data.vector, light, albedo, out)
        out[data.glossy_rows] = 0.0
        return bad

    def features(self, coeffs: CpcaGlossy) -> NDArray[np.float64]:
        return self.glossy_kind.features(self.decompress(coeffs))

    def to_members(self, coeffs: CpcaGlossy) -> dict[str, Any]:
        return {**coeffs.vector.members("cpca_vector_"), **coeffs.matrix.members("cpca_"),
                "glossy_rows": coeffs.rows, "glossy_normals": coeffs.normals,
                "specular": coeffs.specular, "exponent": coeffs.exponent}

    def from_members(self, read: Callable[[str], Any]) -> CpcaGlossy:
        return CpcaGlossy(self.glossy_kind.name,
                          CpcaRows.from_members(self.vector_kind.name, read, "cpca_vector_"),
                          CpcaRows.from_members(self.glossy_kind.name, read, "cpca_"),
                          read("glossy_rows"), read("glossy_normals"), read("specular"),
                          read("exponent"))


#: The compressed kind of each source kind, by the source kind's name.
CPCA_KINDS: dict[str, TransferKind] = {k.name[len(PREFIX):]: k for k in (
    register(CpcaVectorKind(SCALAR)), register(CpcaVectorKind(CHANNEL)),
    register(CpcaGlossyKind(GLOSSY)), register(CpcaGlossyKind(GLOSSY_CHANNEL)))}


def is_compressed(name: str) -> bool:
    """Whether the kind called ``name`` is a compressed one."""
    return str(name).startswith(PREFIX)


def compressed_kind(name: str) -> TransferKind:
    """The compressed kind of the source kind ``name`` (PrtError for a compressed one)."""
    if is_compressed(name):
        raise PrtError(f"transfer is already compressed (kind {name}): compress the "
                       "uncompressed transfer file instead")
    if name not in CPCA_KINDS:
        raise PrtError(f"no compressed form of transfer kind {name!r}")
    return CPCA_KINDS[name]
