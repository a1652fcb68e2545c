"""Where rays start: per-vertex origin offsets, the tangent nudge off seams, and the frame a
scene far from the origin is traced in.

Embree (through embreex) fixes tnear = 0 and works in float32, so a ray starting exactly
on the surface can re-hit its own triangles; every ray the precompute casts from a vertex
starts at p + eps (n + t) with eps from :func:`ray_offsets` (constants and their reasons
in :mod:`prt.constants`) and t from :func:`inward_directions`. The renderer traces its
camera rays in the same :func:`trace_origin` frame as the precompute.

Arrays: positions (V, 3) float64 world units, faces (F, 3) int, normals (V, 3) unit.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from prt._jit import jit
from prt.constants import (
    FLOAT32_EPS,
    RAY_OFFSET_EDGE_FACTOR,
    RAY_OFFSET_FACTOR,
    RAY_OFFSET_FLOOR_ULPS,
)
from prt.geometry.mesh import diagonal


@jit
def _longest_edge_kernel(P, F, edge):
    """edge[v] = max(edge[v], length of each edge of the faces F (F, 3) at v); P (V, 3).
    A maximum is exact in any order; lengths are sqrt((dx^2 + dy^2) + dz^2), as
    ``np.linalg.norm`` sums three terms."""
    for a, b in ((0, 1), (1, 2), (2, 0)):
        for f in range(F.shape[0]):
            i, j = F[f, a], F[f, b]
            dx = P[i, 0] - P[j, 0]
            dy = P[i, 1] - P[j, 1]
            dz = P[i, 2] - P[j, 2]
            length = np.sqrt(dx * dx + dy * dy + dz * dz)
            if length > edge[i] or np.isnan(length):  # NaN wins, as in np.maximum
                edge[i] = length
            if length > edge[j] or np.isnan(length):
                edge[j] = length


@jit
def _arms_kernel(P, F, acc, size):
    """acc[v] += centroid - P[v] and size[v] += |centroid - P[v]| over the faces at v, in
    the order of ``np.add.at`` over corner k = 0, 1, 2 and then faces (the sums are
    bit for bit those of the numpy formulation: centroid ((p0 + p1) + p2) / 3 as
    ``mean``, lengths as ``np.linalg.norm``)."""
    for k in range(3):
        for f in range(F.shape[0]):
            v = F[f, k]
            a, b, c = F[f, 0], F[f, 1], F[f, 2]
            ax = (P[a, 0] + P[b, 0] + P[c, 0]) / 3.0 - P[v, 0]
            ay = (P[a, 1] + P[b, 1] + P[c, 1]) / 3.0 - P[v, 1]
            az = (P[a, 2] + P[b, 2] + P[c, 2]) / 3.0 - P[v, 2]
            acc[v, 0] += ax
            acc[v, 1] += ay
            acc[v, 2] += az
            size[v] += np.sqrt(ax * ax + ay * ay + az * az)


def ray_offsets(positions: ArrayLike, faces: ArrayLike | None = None) -> NDArray[np.float64]:
    """Per-vertex origin offset eps (V,) in world units (see :mod:`prt.constants`).

    ``RAY_OFFSET_FACTOR`` times the scene diagonal, but (with ``faces``) at most
    ``RAY_OFFSET_EDGE_FACTOR`` times the vertex's longest incident edge, and at least
    ``RAY_OFFSET_FLOOR_ULPS`` float32 ulps of the vertex's largest coordinate.
    """
    P = np.asarray(positions, dtype=np.float64)
    floor = RAY_OFFSET_FLOOR_ULPS * FLOAT32_EPS * np.max(np.abs(P), axis=1)
    eps = np.full(P.shape[0], RAY_OFFSET_FACTOR * diagonal(P))
    if faces is not None:
        edge = np.zeros(P.shape[0])
        _longest_edge_kernel(P, np.asarray(faces, dtype=np.int64), edge)
        local = RAY_OFFSET_EDGE_FACTOR * edge
        eps = np.where(local > 0.0, np.minimum(eps, local), eps)  # a lone point: no edges
    return np.maximum(eps, floor)


def inward_directions(positions: ArrayLike, faces: ArrayLike, normals: ArrayLike) -> NDArray[np.float64]:
    """Per-vertex unit tangent (V, 3) pointing into the vertex's own faces (0 if none).

    The sum over incident faces of (centroid - vertex), minus its normal component. At a
    hard edge or a mesh boundary, where two surfaces meet (a Cornell-box wall on its
    floor, a box on the ground, a crease-split corner), ``p + eps n`` lies exactly in the
    plane of the other surface, on its triangles: Embree (tnear = 0) then reports a hit
    at t = 0 for every ray, and the vertex came out fully shadowed (black seams). Moving
    the origin a further ``eps`` into the vertex's own faces takes it off that plane, on
    the correct side of it; in the interior of a smooth surface the nudge is a harmless
    ``eps``-sized shift within the surface.
    """
    P = np.asarray(positions, dtype=np.float64)
    F = np.asarray(faces, dtype=np.int64)
    N = np.asarray(normals, dtype=np.float64)
    acc = np.zeros_like(P)
    size = np.zeros(P.shape[0])
    _arms_kernel(P, F, acc, size)
    acc -= np.sum(acc * N, axis=1, keepdims=True) * N
    norm = np.linalg.norm(acc, axis=1)
    # a full symmetric fan (the inside of a regular grid) sums to rounding noise: no
    # direction to normalise, no nudge
    keep = norm > 1e-6 * size
    return np.where(keep[:, None], acc / np.where(keep, norm, 1.0)[:, None], 0.0)


def trace_origin(positions: ArrayLike) -> NDArray[np.float64]:
    """The point (3,) float64 a scene is ray traced about: its bounding-box centre when
    that is far from the world origin, else the origin itself (zeros).

    Transfer (and a camera's view) is invariant under translation, but Embree works in
    float32, whose spacing grows with |p|: a scene whose centre is farther from the
    origin than its own diagonal (a building in map coordinates, an object translated by
    1e6) would need ray offsets of many float32 ulps of |p| (the floor in
    :func:`ray_offsets`), larger than its contact shadows or the whole scene. Such a
    scene is traced with ``positions - trace_origin(positions)``; scenes near the origin
    are traced bit for bit as they are.
    """
    P = np.asarray(positions, dtype=np.float64)
    centre = 0.5 * (P.min(axis=0) + P.max(axis=0))
    if np.linalg.norm(centre) > diagonal(P):
        return centre
    return np.zeros(3)


def ray_origins(positions: ArrayLike, faces: ArrayLike,
                normals: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Ray origins p + eps (n + t) (V, 3) float64 and the offsets eps (V,): off the surface
    and off any surface meeting it at an edge (:func:`ray_offsets`,
    :func:`inward_directions`)."""
    eps = ray_offsets(positions, faces)
    return np.asarray(positions) + eps[:, None] * inward_directions(positions, faces, normals), eps
