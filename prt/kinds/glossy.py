"""Glossy transfer: transfer matrices for the vertices of glossy objects, transfer vectors
for the rest (kinds ``glossy``: one shared by the three channels, shadowed and unshadowed
modes; ``glossy_channel``: per channel, interreflected mode).

A glossy vertex g with shading normal n and material (diffuse rho_d, specular rho_s,
exponent e; :mod:`prt.geometry.material`) stores M_g (C, C): its transferred incident
radiance has the SH coefficients L_T = M_g L (per channel for ``glossy_channel``,
(C, C, 3)). Its outgoing radiance toward the unit direction wo is exact for band-limited
L_T:

    L_o,c(wo) = sum_i L_T,i,c * (rho_d,c / pi * a_i(n) + rho_s,c * s_i(n, wo))

with a(n) the coefficients of max(0, n . w) and s(n, wo) those of the normalised Phong
lobe times the clamped cosine (:mod:`prt.sh.phong`). Every other vertex is diffuse:
L_o,c = rho_c / pi (T . L)_c, as for the vector kinds (:mod:`prt.kinds.vector`), whose
kernels shade the vector part.

The plain form is a :class:`GlossyTransfer`; it is also the packed form (the matrices are
streamed in storage order by :func:`_transferred_kernel`, rows of C contiguous floats).
Images are shaded per pixel (:mod:`prt.render.glossy`) from :meth:`GlossyKind.transferred`
and the per-vertex diffuse radiance :meth:`GlossyKind.shade_diffuse`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numba import prange
from numba.extending import overload
from numpy.typing import ArrayLike, DTypeLike, NDArray

from prt._jit import pjit
from prt.errors import PrtError
from prt.kinds.base import TransferKind
from prt.kinds.registry import infer, register
from prt.kinds.vector import CHANNEL, SCALAR, VectorKind
from prt.sh import phong
from prt.sh.layout import lm, order_of

__all__ = ["GLOSSY", "GLOSSY_CHANNEL", "GlossyKind", "GlossyTransfer"]


@dataclass(eq=False)
class GlossyTransfer:
    """Transfer of a scene with glossy objects.

    Attributes
    ----------
    vector : (V, C) or (V, C, 3) float32/float16, the diffuse transfer of every vertex
        (the vector kinds' plain form; used to shade the diffuse vertices)
    matrix : (G, C, C) or (G, C, C, 3) float32/float16, M[g, i, j(, c)]: coefficient i
        of the transferred radiance per unit coefficient j of the source lighting
    rows : (V,) int32, each vertex's row in ``matrix``, -1 for a diffuse vertex
    normals : (G, 3) float32, the shading normals of the glossy vertices (world frame)
    specular : (G, 3) float32, linear RGB specular reflectance
    exponent : (G,) float32, Phong exponent
    packed : bool, whether ``matrix`` is in the packed layout (:meth:`GlossyKind.pack`:
        float32, transposed to (G, C_j, C_i) or (G, C_j, 3, C_i)); plain (False) is the
        file's form
    """

    vector: np.ndarray
    matrix: np.ndarray
    rows: np.ndarray
    normals: np.ndarray
    specular: np.ndarray
    exponent: np.ndarray
    packed: bool = False

    @property
    def kind(self) -> str:
        """The kind's registry name, from the vector part's shape."""
        return GLOSSY.name if np.ndim(self.vector) == 2 else GLOSSY_CHANNEL.name

    @property
    def shape(self) -> tuple[int, ...]:
        """The vector part's shape (the transfer's V and C)."""
        return np.shape(self.vector)

    @property
    def dtype(self) -> np.dtype:
        return self.matrix.dtype

    @property
    def nbytes(self) -> int:
        return int(self.vector.nbytes + self.matrix.nbytes)

    @property
    def glossy_rows(self) -> NDArray[np.intp]:
        """(G,) int64, the vertex of each matrix row."""
        return np.flatnonzero(self.rows >= 0)

    def astype(self, dtype: DTypeLike) -> GlossyTransfer:
        """The same (plain) transfer with ``vector`` and ``matrix`` stored as ``dtype``."""
        assert not self.packed, "cast the plain form"
        return GlossyTransfer(self.vector.astype(dtype), self.matrix.astype(dtype),
                              self.rows, self.normals, self.specular, self.exponent)


def elem(P: np.ndarray, g: int, j: int, c: int, i: int) -> Any:
    """``P[g, j, i]`` of packed matrices shared by the channels, ``P[g, j, c, i]`` of
    per-channel ones; chosen from the type in compiled code."""
    return P[g, j, i] if P.ndim == 3 else P[g, j, c, i]


@overload(elem)
def _elem_typed(P, g, j, c, i):
    if P.ndim == 3:
        return lambda P, g, j, c, i: P[g, j, i]
    return lambda P, g, j, c, i: P[g, j, c, i]


#: Matrix rows per parallel task of :func:`_transferred_kernel`.
_ROWS = 64


@pjit
def _transferred_kernel(P, L, out):
    """out[g, i, c] = sum_j M[g, i, j(, c)] L[j, c] from the packed (transposed) matrices
    P[g, j(, c), i]: for each input coefficient j a contiguous multiply-add over the C
    outputs i (it vectorises without reassociating a sum: j increases for every i). P
    float32, L (C, 3) float64, out (G, C, 3) float32; float64 sums. Returns the count of
    rows with a non-finite result."""
    G, C = P.shape[0], P.shape[1]
    n_blocks = (G + _ROWS - 1) // _ROWS
    bad = np.zeros(n_blocks, np.int64)
    for blk in prange(n_blocks):
        acc = np.empty((3, C))  # one allocation per block of rows, not per row
        for g in range(blk * _ROWS, min(G, (blk + 1) * _ROWS)):
            acc[:, :] = 0.0
            for j in range(C):
                for c in range(3):
                    w = L[j, c]
                    for i in range(C):
                        acc[c, i] += elem(P, g, j, c, i) * w
            ok = True
            for i in range(C):
                for c in range(3):
                    out[g, i, c] = acc[c, i]
                    ok = ok and math.isfinite(acc[c, i])
            if not ok:
                bad[blk] += 1
    return bad.sum()


def packed_matrices(M: np.ndarray) -> NDArray[np.float32]:
    """The streaming layout of matrices M (G, C, C[, 3]): float32 (G, C_j[, 3], C_i)
    (:func:`_transferred_kernel`; float16 is decoded once here: the multiply-adds, not
    the bytes, bound it)."""
    axes = (0, 2, 1) if M.ndim == 3 else (0, 2, 3, 1)
    return np.ascontiguousarray(M.transpose(axes), dtype=np.float32)


def apply_matrices(P: np.ndarray, light: np.ndarray, out: np.ndarray) -> int:
    """out (G, C, 3) float32 = M L for packed matrices P (:func:`packed_matrices`) and
    lighting (C, 3) float64, float64 sums; returns the count of non-finite rows."""
    return _transferred_kernel(P, light, out) if P.shape[0] else 0


def brdf_coefficients(normals: ArrayLike, view: ArrayLike, diffuse: ArrayLike, specular: ArrayLike,
                      exponent: ArrayLike, order: int) -> NDArray[np.float64]:
    """Per-row SH coefficients (N, C, 3) float64 of f(., wo) max(0, n . w) per channel:
    diffuse / pi * a(n) + specular * s(n, wo) (module docstring).

    normals, view (N, 3) unit; diffuse, specular (N, 3); exponent (N,).
    """
    n = np.asarray(normals, np.float64)
    out = (np.asarray(diffuse, np.float64)[:, None, :] / math.pi
           * phong.diffuse(n, order)[:, :, None])
    exponent = np.asarray(exponent, np.float64)
    for e in np.unique(exponent):
        at = np.flatnonzero(exponent == e)
        s = phong.specular(n[at], np.asarray(view, np.float64)[at], float(e), order)
        out[at] += np.asarray(specular, np.float64)[at][:, None, :] * s[:, :, None]
    return out


#: View angles of :func:`brdf_band_energy`: cos theta at the midpoints of this many equal
#: steps in (0, 1], i.e. view directions uniform in solid angle over the hemisphere.
BAND_ENERGY_ANGLES = 64


def brdf_band_energy(diffuse: ArrayLike, specular: ArrayLike, exponent: ArrayLike,
                     order: int) -> NDArray[np.float64]:
    """Per band l < order, the mean squared BRDF coefficient (1 / (2l + 1)) sum_m b_lm^2
    of :func:`brdf_coefficients`, averaged over the rows (vertices), the three channels
    and view directions uniform over the hemisphere about the normal.

    By the rotation invariance of each band this is the same for every normal, and it is
    what an error e in the transferred radiance L_T costs in outgoing radiance: averaged
    over views (and the frame about the normal), the squared error of sum_i e_i b_i is
    sum_i beta_l(i) e_i^2. diffuse, specular (G, 3); exponent (G,); returns (order,)
    float64 (zeros for G = 0).
    """
    materials = np.concatenate([np.asarray(diffuse, np.float64).reshape(-1, 3),
                                np.asarray(specular, np.float64).reshape(-1, 3),
                                np.asarray(exponent, np.float64).reshape(-1, 1)], axis=1)
    out = np.zeros(order)
    if not materials.shape[0]:
        return out
    unique, counts = np.unique(materials, axis=0, return_counts=True)  # a few materials
    A = BAND_ENERGY_ANGLES
    ct = (np.arange(A) + 0.5) / A
    view = np.stack([np.sqrt(1.0 - ct * ct), np.zeros(A), ct], axis=1)
    n = np.tile([0.0, 0.0, 1.0], (A, 1))
    band = lm(order)[0]
    for (d0, d1, d2, s0, s1, s2, e), count in zip(unique, counts, strict=True):
        b = brdf_coefficients(n, view, np.tile([d0, d1, d2], (A, 1)),
                              np.tile([s0, s1, s2], (A, 1)), np.full(A, e), order)
        sq = (b * b).mean(axis=(0, 2))  # (C,): over views and channels
        out += count * np.bincount(band, sq, order) / (2 * np.arange(order) + 1)
    return out / materials.shape[0]


class GlossyVertices(Protocol):
    """The per-vertex glossy attributes a glossy transfer carries, plain or compressed
    (:class:`GlossyTransfer`, :class:`prt.kinds.cpca.CpcaGlossy`)."""

    rows: np.ndarray
    normals: np.ndarray
    specular: np.ndarray
    exponent: np.ndarray


def check_glossy_vertices(coeffs: GlossyVertices, V: int, G: int) -> None:
    """Validate the glossy attributes of a transfer of V vertices and G glossy ones:
    ``rows`` (V,) int32 numbering them, finite ``normals`` (unit), ``specular`` (>= 0),
    ``exponent`` (>= 0). Raises PrtError."""
    rows = np.asarray(coeffs.rows)
    if rows.shape != (V,) or rows.dtype != np.int32:
        raise PrtError(f"glossy rows must be ({V},) int32, got {rows.dtype} {rows.shape}")
    at = rows[rows >= 0]
    if rows.min(initial=0) < -1 or not np.array_equal(at, np.arange(G)):
        raise PrtError(f"glossy rows must number the {G} glossy vertices 0..G-1 in "
                       "vertex order (-1 elsewhere)")
    for name, shape in (("normals", (G, 3)), ("specular", (G, 3)), ("exponent", (G,))):
        a = getattr(coeffs, name)
        if np.shape(a) != shape or not np.all(np.isfinite(a)):
            raise PrtError(f"glossy {name} must be finite {shape}, got {np.shape(a)}")
    if G and (np.abs(np.linalg.norm(coeffs.normals, axis=1) - 1).max() > 1e-3
              or coeffs.exponent.min() < 0 or coeffs.specular.min() < 0):
        raise PrtError("glossy normals must be unit, exponents and specular >= 0")


class GlossyKind(TransferKind):
    """Transfer matrices of glossy vertices and vectors of the rest: ``channels`` 1
    (kind ``glossy``) or 3 (``glossy_channel``)."""

    members = ("coeffs", "matrix", "glossy_rows", "glossy_normals", "specular", "exponent")
    view_dependent = True
    per_pixel = True

    def __init__(self, name: str, vector_kind: VectorKind) -> None:
        self.name = name
        self.vector_kind = vector_kind
        self.channels = vector_kind.channels
        self.shape_rule = (f"GlossyTransfer(vector {vector_kind.shape_rule}, matrix "
                           f"{'(G, C, C)' if self.channels == 1 else '(G, C, C, 3)'})")

    def matches(self, shape: tuple[int, ...]) -> bool:
        return False  # not a bare array: GlossyTransfer names its kind

    def bytes_per_vertex(self, n_coeffs: int, itemsize: int = 4) -> int:
        # an upper bound: every vertex glossy (a vector and a matrix)
        return self.channels * n_coeffs * (1 + n_coeffs) * itemsize

    def sample_bytes(self, n_coeffs: int) -> int:
        # per glossy sample: its BRDF coefficients (C, 3) float32 while the weights are
        # folded, and up to three (pixel, vertex) weights (C, 3) float32 (prt.render.glossy)
        return 4 * 12 * n_coeffs

    def plain_shape(self, n_vertices: int, n_coeffs: int) -> tuple[int, ...]:
        return self.vector_kind.plain_shape(n_vertices, n_coeffs)

    def check(self, coeffs: Any) -> tuple[int, int]:
        if not isinstance(coeffs, GlossyTransfer):
            raise PrtError(f"{self.name} transfer must be a GlossyTransfer, got "
                           f"{type(coeffs).__name__}")
        coeffs = self.unpack(coeffs, 0, 0)
        V, C = self.vector_kind.check(coeffs.vector)
        M = coeffs.matrix
        want = (C, C) if self.channels == 1 else (C, C, 3)
        if (not isinstance(M, np.ndarray) or M.dtype not in (np.float32, np.float16)
                or M.shape[1:] != want):
            raise PrtError(f"{self.name} matrices must be float32/float16 (G, "
                           f"{', '.join(map(str, want))}), got "
                           f"{getattr(M, 'dtype', None)} {np.shape(M)}")
        G = M.shape[0]
        check_glossy_vertices(coeffs, V, G)
        return V, C

    def pack(self, coeffs: Any) -> Any:
        """The streaming layout: each matrix transposed so that one input coefficient's
        C outputs are contiguous (:func:`_transferred_kernel`), float32 (float16 matrices
        are decoded once here: the multiply-adds, not the bytes, bound them)."""
        if coeffs.packed:
            return coeffs
        self.check(coeffs)
        return GlossyTransfer(self.vector_kind.pack(coeffs.vector),
                              packed_matrices(coeffs.matrix),
                              np.ascontiguousarray(coeffs.rows),
                              np.ascontiguousarray(coeffs.normals, np.float32),
                              np.ascontiguousarray(coeffs.specular, np.float32),
                              np.ascontiguousarray(coeffs.exponent, np.float32), True)

    def unpack(self, data: Any, n_vertices: int, n_coeffs: int) -> Any:
        if not data.packed:
            return data
        axes = (0, 2, 1) if self.channels == 1 else (0, 3, 1, 2)
        G, C = data.matrix.shape[:2]
        vector = self.vector_kind.unpack(data.vector, data.rows.shape[0], C)
        return GlossyTransfer(vector, np.ascontiguousarray(data.matrix.transpose(axes)),
                              data.rows, data.normals, data.specular, data.exponent)

    def transferred(self, data: Any, light: np.ndarray, out: np.ndarray | None = None) -> NDArray[np.float32]:
        """Transferred incident radiance of the glossy vertices, (G, C, 3) float32, for
        lighting (C, 3); PrtError when a result is not finite. ``data`` in either form
        (the plain one is packed first: pack once, :func:`prt.shading.shade.prepare`)."""
        data = self.pack(data)
        light = np.ascontiguousarray(light, np.float64)
        G, C = data.matrix.shape[:2]
        out = np.empty((G, C, 3), np.float32) if out is None else out
        if apply_matrices(data.matrix, light, out):
            raise PrtError("glossy transfer produced NaN/Inf: the transfer matrices contain "
                           "NaN or Inf (corrupt transfer file?)")
        return out

    def shade_diffuse(self, data: Any, n_vertices: int, light: np.ndarray, albedo: np.ndarray,
                      out: np.ndarray) -> int:
        """out (V, 3): diffuse vertices' radiance, 0 at glossy ones (their light is
        view-dependent), by the vector kind's kernel on either form. Returns the count
        of non-finite results."""
        bad = self.vector_kind.shade(data.vector, n_vertices, light, albedo, out, data.packed)
        out[data.glossy_rows] = 0.0
        return bad

    def shade(self, data: Any, n_vertices: int, light: np.ndarray, albedo: np.ndarray, out: np.ndarray,
              packed: bool, view: np.ndarray | None = None) -> int:
        bad = self.shade_diffuse(data, n_vertices, light, albedo, out)
        g = data.glossy_rows
        if g.size:
            assert view is not None  # a view-dependent kind: the caller gives it
            order = order_of(light.shape[0])
            coef = brdf_coefficients(data.normals, view[g], albedo[g], data.specular,
                                     data.exponent, order)
            LT = self.transferred(data, light)
            out[g] = np.einsum("gic,gic->gc", LT.astype(np.float64), coef)
            bad += int(np.count_nonzero(~np.isfinite(out[g]).all(axis=1)))
        return bad

    def diffuse_part(self, coeffs: Any) -> tuple[str, Any]:
        """The vector part (every vertex's diffuse transfer vector, glossy ones
        included: their transfer of light off their diffuse lobe), of its own kind
        (``scalar`` or ``channel``, or their compressed form)."""
        return infer(coeffs.vector).name, coeffs.vector

    def features(self, coeffs: Any) -> NDArray[np.float64]:
        """The vector part's features (every vertex), then for glossy vertices the
        flattened matrices over their largest DC-to-DC entry (the Frobenius norm of a
        difference bounds the change of transferred radiance for any unit lighting),
        zeros for diffuse ones: an edge joins two vertices of one object, so it compares
        like with like."""
        coeffs = self.unpack(coeffs, 0, 0)
        vec = self.vector_kind.features(coeffs.vector)
        M = coeffs.matrix.astype(np.float64).reshape(coeffs.matrix.shape[0], -1)
        lanes = M.shape[1] // coeffs.matrix.shape[1] ** 2
        dc = np.max(np.abs(M[:, :lanes]), initial=0.0)
        out = np.zeros((vec.shape[0], vec.shape[1] + M.shape[1]))
        out[:, :vec.shape[1]] = vec
        out[coeffs.glossy_rows, vec.shape[1]:] = M / (dc if dc > 0 else 1.0)
        return out

    def concat(self, first: GlossyTransfer, then: GlossyTransfer) -> GlossyTransfer:
        first, then = self.unpack(first, 0, 0), self.unpack(then, 0, 0)
        G = first.matrix.shape[0]
        rows = np.where(then.rows >= 0, then.rows + G, -1).astype(np.int32)
        dt = first.matrix.dtype
        return GlossyTransfer(
            self.vector_kind.concat(first.vector, then.vector),
            np.concatenate([first.matrix, then.matrix.astype(dt)]),
            np.concatenate([first.rows, rows]),
            np.concatenate([first.normals, then.normals]),
            np.concatenate([first.specular, then.specular]),
            np.concatenate([first.exponent, then.exponent]))

    def to_members(self, coeffs: Any) -> dict[str, Any]:
        return {"coeffs": coeffs.vector, "matrix": coeffs.matrix, "glossy_rows": coeffs.rows,
                "glossy_normals": coeffs.normals, "specular": coeffs.specular,
                "exponent": coeffs.exponent}

    def from_members(self, read: Callable[[str], Any]) -> Any:
        return GlossyTransfer(read("coeffs"), read("matrix"), read("glossy_rows"),
                              read("glossy_normals"), read("specular"), read("exponent"))


GLOSSY = register(GlossyKind("glossy", SCALAR))
GLOSSY_CHANNEL = register(GlossyKind("glossy_channel", CHANNEL))
