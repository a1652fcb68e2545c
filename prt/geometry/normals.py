"""Vertex normals: smooth angle-weighted normals, and crease splitting that keeps hard
edges hard.

Smooth normals are angle-weighted (Thürmer & Wüthrich 1998): unlike area weighting they
do not depend on how a flat region is triangulated. :func:`crease_normals` keeps hard
edges hard: a vertex on an edge sharper than the crease angle (a cube's corner, a box
standing on a floor) is split into one vertex per side, each with the normal of its own
side, as a renderer with flat faces would shade it.

Arrays: vertices (V, 3) float64, faces (F, 3) int64 counter-clockwise seen from outside,
normals (V, 3) unit.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from prt._jit import jit
from prt.errors import PrtError
from prt.geometry.mesh import diagonal, face_areas, import_trimesh


def vertex_normals(vertices: ArrayLike, faces: ArrayLike, weighting: str = "angle") -> NDArray[np.float64]:
    """Smooth unit vertex normals.

    Parameters
    ----------
    vertices : (V, 3) float64
    faces : (F, 3) int, counter-clockwise seen from the side the normals point to.
    weighting : "angle" (default; each face weighted by its corner angle at the
        vertex) or "area" (by face area).

    Returns
    -------
    (V, 3) float64 unit vectors. A vertex whose weighted sum cancels (two opposite faces
    of a zero-thickness sheet) takes the normal of its largest adjacent face.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    area, cr = face_areas(v, f)
    with np.errstate(invalid="ignore", divide="ignore"):
        fn = cr / np.where(area > 0, 2.0 * area, 1.0)[:, None]
    if weighting == "angle":
        w = _corner_angles(v, f)
    elif weighting == "area":
        w = np.repeat(area[:, None], 3, axis=1)
    else:
        raise PrtError(f"weighting must be 'angle' or 'area', got {weighting!r}")
    acc = np.zeros_like(v)
    for k in range(3):
        np.add.at(acc, f[:, k], fn * w[:, k:k + 1])
    norm = np.linalg.norm(acc, axis=1)
    weak = norm <= 1e-12 * np.maximum(1.0, np.max(norm, initial=0.0))
    if weak.any():  # fall back to the largest adjacent face's normal
        pick = np.zeros((v.shape[0], 3))
        o = np.argsort(area, kind="stable")  # ascending: the largest face is written last
        for k in range(3):
            pick[f[o, k]] = fn[o]
        acc[weak] = pick[weak]
        norm = np.linalg.norm(acc, axis=1)
    return acc / np.where(norm > 0, norm, 1.0)[:, None]


#: Default crease angle in degrees: adjacent faces whose normals differ by more are not
#: smoothed together. 60 keeps a cube's 90-degree edges hard while the dihedral angles
#: of scanned surfaces (the bunny, the armadillo: a few degrees between neighbours) and
#: of tessellated curved patches (the teapot) stay far below it.
CREASE_ANGLE = 60.0


@jit
def _find(parent, x):
    while parent[x] != x:
        parent[x] = parent[parent[x]]  # path halving
        x = parent[x]
    return x


@jit
def _union_smooth_corners(faces, pairs, edges, smooth, parent):
    """Union-find over corners (flat index face*3 + k): across every smooth edge shared
    by faces g and h, the corners of g and h at each of the edge's two vertices join."""
    for e in range(pairs.shape[0]):
        if not smooth[e]:
            continue
        g = pairs[e, 0]
        h = pairs[e, 1]
        for t in range(2):
            p = edges[e, t]
            cg = -1
            ch = -1
            for k in range(3):
                if faces[g, k] == p:
                    cg = g * 3 + k
                if faces[h, k] == p:
                    ch = h * 3 + k
            if cg >= 0 and ch >= 0:
                a = _find(parent, cg)
                b = _find(parent, ch)
                if a != b:
                    parent[max(a, b)] = min(a, b)


def crease_normals(vertices: ArrayLike, faces: ArrayLike, crease_angle: float = CREASE_ANGLE
                   ) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.float64],
                              NDArray[np.int64]]:
    """Smooth normals that keep edges sharper than ``crease_angle`` hard.

    The faces around a vertex are joined across every edge whose dihedral angle is at
    most ``crease_angle``; each connected group of faces (a smoothing group) shares one
    angle-weighted normal, and a vertex with several groups is split into one vertex
    per group at the same position. A vertex needs two or more sharp edges through it
    (a feature line) to be split: an isolated sharp edge of a noisy scan leaves its
    ring connected and changes nothing.

    Parameters
    ----------
    vertices : (V, 3) float64
    faces : (F, 3) int, counter-clockwise seen from the front
    crease_angle : float, degrees in [0, 180]; 180 smooths everything
        (== :func:`vertex_normals`), 0 gives flat faces wherever faces meet at an angle.

    Returns
    -------
    vertices : (V', 3) float64, V' >= V (the original vertices first, in order)
    faces : (F, 3) int64, same faces over the split vertices
    normals : (V', 3) float64 unit
    source : (V',) int64, the original vertex of each output vertex
    """
    trimesh = import_trimesh()
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    a = float(crease_angle)
    if not (0.0 <= a <= 180.0):
        raise PrtError(f"crease_angle must be in [0, 180] degrees, got {crease_angle!r}")
    if a >= 180.0 or f.shape[0] == 0:
        return v, f, vertex_normals(v, f), np.arange(v.shape[0])
    # Angles do not change under translation and uniform scale, but trimesh's face
    # normals use absolute zero tolerances: at scale 1e-5 every face normal of a small
    # sphere came out zero and every edge "sharp". Measure the mesh at its own size.
    u = (v - v.min(axis=0)) / diagonal(v)
    m = trimesh.Trimesh(u, f, process=False, validate=False)
    pairs = np.ascontiguousarray(m.face_adjacency, dtype=np.int64)
    edges = np.ascontiguousarray(m.face_adjacency_edges, dtype=np.int64)
    # a small slack keeps an exact 90-degree edge hard at crease_angle = 90
    smooth = np.ascontiguousarray(m.face_adjacency_angles <= np.radians(a) - 1e-9)
    parent = np.arange(3 * f.shape[0], dtype=np.int64)
    _union_smooth_corners(f, pairs, edges, smooth, parent)
    root = parent.copy()
    for _ in range(64):  # finish path compression (a few passes suffice)
        nxt = root[root]
        if np.array_equal(nxt, root):
            break
        root = nxt
    # one output vertex per (vertex, group); the vertex's first group keeps its index
    flat = f.ravel()
    groups, inverse = np.unique(np.stack([flat, root], axis=1), axis=0, return_inverse=True)
    inverse = inverse.ravel()
    src = groups[:, 0]
    is_first = np.r_[True, src[1:] != src[:-1]]
    order = np.empty(groups.shape[0], dtype=np.int64)
    order[is_first] = src[is_first]
    n_extra = int(np.count_nonzero(~is_first))
    order[~is_first] = v.shape[0] + np.arange(n_extra)
    new_faces = order[inverse].reshape(-1, 3)
    source = np.concatenate([np.arange(v.shape[0]), src[~is_first]])
    new_v = v[source]
    normals = vertex_normals(new_v, new_faces)
    return new_v, new_faces, normals, source


def _corner_angles(v, f):
    """Interior angle (radians) of every triangle at each of its three corners, (F, 3)."""
    out = np.empty(f.shape, dtype=np.float64)
    for k in range(3):
        a = v[f[:, (k + 1) % 3]] - v[f[:, k]]
        b = v[f[:, (k + 2) % 3]] - v[f[:, k]]
        # atan2(|a x b|, a . b) is accurate for all angles, unlike acos of a dot product
        out[:, k] = np.arctan2(np.linalg.norm(np.cross(a, b), axis=1), np.sum(a * b, axis=1))
    return out
