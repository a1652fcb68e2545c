"""The fan of faces around each vertex, and the face-limit weight of a direction.

A per-pixel renderer shades a point inside a flat face with the normal interpolated
there; that point is shadowed by its own face for the directions between its normal's
hemisphere and the face's plane. Rays cast from the vertex itself pass outside the
faces, so the transfer of the point (the vertex) is brighter than the limit of the
surface just inside each adjacent face (measured on the bunny: ~0.9%, 5 sigma). The
*face-limit* transfer of a vertex is the average of those limits, weighted by each
face's corner angle at the vertex (the limit of the average over a small circle around
the vertex on the surface):

    T(v) = integral of V(w) max(n . w, 0) W(w) y(w) dw,
    W(w) = sum over faces f around v of alpha_f [w . n_f > 0] / sum of alpha_f,

alpha_f the corner angle of f at v, n_f its geometric (winding) normal. A direction
above every face plane has W = 1 (a vertex in a flat region is unchanged); the share
1 - W of a direction sees the point's own face next to the point.

The fan is by vertex *index*: a crease-split vertex sees only the faces of its own
smooth side, a twin vertex only the twin faces (whose winding normals are negated), and
a vertex that refinement put on an edge sees the sub-faces around it, whose corner
angles add up to pi on each side of the edge: the two faces sharing the edge, equal
weights. Refinement keeps every face plane and every corner sum, so the weight of an
existing vertex does not change when its faces are split.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from prt._jit import jit

#: Version of the face-limit weighting: a Dask worker whose prt weighs rays otherwise (or
#: not at all) must not compute chunks for this client (:func:`prt.transfer.tasks.identity`).
FANS_VERSION = 1

#: A face whose winding normal is shorter than this fraction of its longest edge squared
#: has no plane to speak of (a sliver): it is left out of the fan.
_DEGENERATE = 1e-12


@dataclass(frozen=True, eq=False)
class Fans:
    """The faces around each vertex, CSR by vertex.

    Attributes
    ----------
    ptr : (V + 1,) int64, vertex v's faces are entries ptr[v]..ptr[v+1]-1
    normal : (E, 3) float64, each entry's unit geometric face normal
    weight : (E,) float64, its corner angle over the vertex's angle sum (a vertex's
        weights sum to 1)
    face : (E,) int64, the face of each entry (index into the faces given)
    slot : (E,) int64, the vertex's corner (0, 1, 2) in that face
    normals : (V, 3) float64, the vertex normals
    cutoff : (V,) float64, a ray d with d . n > cutoff is above every face plane of its
        vertex (W = 1 without the loop over the fan): sin of the largest angle between
        n and a face normal, plus a margin; above 1 when some face is more than a right
        angle from n (every ray then loops)
    """

    ptr: np.ndarray
    normal: np.ndarray
    weight: np.ndarray
    face: np.ndarray
    slot: np.ndarray
    normals: np.ndarray
    cutoff: np.ndarray

    @classmethod
    def of(cls, positions: np.ndarray, faces: np.ndarray, normals: np.ndarray) -> Fans:
        """The fans of a mesh: positions (V, 3) float64, faces (F, 3) int (all of
        them, twin faces included), unit vertex normals (V, 3)."""
        P = np.asarray(positions, dtype=np.float64)
        F = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
        V = P.shape[0]
        tri = P[F]  # (F, 3, 3)
        cr = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        length = np.linalg.norm(cr, axis=1)
        edge2 = np.max(np.sum((tri - np.roll(tri, 1, axis=1)) ** 2, axis=2), axis=1)
        ok = length > _DEGENERATE * edge2
        unit = cr / np.where(ok, length, 1.0)[:, None]
        angle = np.empty((F.shape[0], 3))
        for k in range(3):
            a = tri[:, (k + 1) % 3] - tri[:, k]
            b = tri[:, (k + 2) % 3] - tri[:, k]
            # atan2 of |a x b| and a . b: accurate at every angle (arccos is not near 0, pi)
            angle[:, k] = np.arctan2(np.linalg.norm(np.cross(a, b), axis=1),
                                     np.sum(a * b, axis=1))
        face = np.repeat(np.arange(F.shape[0]), 3)[np.repeat(ok, 3)]
        slot = np.tile(np.arange(3), F.shape[0])[np.repeat(ok, 3)]
        vert = F[face, slot]
        order = np.argsort(vert, kind="stable")  # by vertex, faces in index order
        face, slot, vert = face[order], slot[order], vert[order]
        alpha = angle[face, slot]
        total = np.bincount(vert, weights=alpha, minlength=V)
        ptr = np.concatenate([[0], np.cumsum(np.bincount(vert, minlength=V))]).astype(np.int64)
        weight = alpha / np.where(total > 0, total, 1.0)[vert]
        N = np.ascontiguousarray(normals, dtype=np.float64)
        cos = np.sum(N[vert] * unit[face], axis=1)  # cos of each face normal's angle to n
        least = np.ones(V)
        np.minimum.at(least, vert, cos)
        # d . n > sin(gamma) puts d within 90 - gamma degrees of n: above a plane whose
        # normal is gamma from n. The margin covers rounding of d (float32) and n.
        cutoff = np.where(least > 0.0, np.sqrt(np.maximum(1.0 - least * least, 0.0)) + 1e-6,
                          2.0)
        return cls(ptr, np.ascontiguousarray(unit[face]), weight, face, slot, N, cutoff)

    def weights(self, directions: np.ndarray, lo: int, hi: int) -> NDArray[np.float64]:
        """W(w) (module docstring) of the rays of vertices lo..hi-1: ``directions``
        ((hi-lo) S, 3), vertex-major (any order within a vertex); (hi-lo) S float64."""
        out = np.empty(directions.shape[0])
        _weights_kernel(np.ascontiguousarray(directions), lo, hi, self.ptr, self.normal,
                        self.weight, self.normals, self.cutoff, out)
        return out


@jit
def _weights_kernel(D, lo, hi, ptr, normal, weight, N, cutoff, out):
    """out[b S + k] = sum over vertex (lo + b)'s fan of weight [D . normal > 0]; 1 for a
    vertex without faces (nothing to be shadowed by) and, without the loop, for a ray
    within the cone that is above every face plane (``cutoff``: most rays, since they
    are cosine-distributed about the normal)."""
    B = hi - lo
    S = D.shape[0] // B if B else 0
    for b in range(B):
        v = lo + b
        for k in range(S):
            r = b * S + k
            if ptr[v + 1] == ptr[v]:
                out[r] = 1.0
                continue
            x, y, z = np.float64(D[r, 0]), np.float64(D[r, 1]), np.float64(D[r, 2])
            if x * N[v, 0] + y * N[v, 1] + z * N[v, 2] > cutoff[v]:
                out[r] = 1.0
                continue
            s = 0.0
            for e in range(ptr[v], ptr[v + 1]):
                if x * normal[e, 0] + y * normal[e, 1] + z * normal[e, 2] > 0.0:
                    s += weight[e]
            # a direction above every face plane gets exactly 1, not a rounded sum
            out[r] = 1.0 if s >= 1.0 - 1e-12 else s
