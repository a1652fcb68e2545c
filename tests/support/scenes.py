"""Small scenes the tests build in memory: welded scene meshes from parts, a sphere on a
ground, the integrating sphere, the exact unit sphere and its closed-form unshadowed transfer."""

import numpy as np
import trimesh

from prt.geometry import mesh as meshmod
from prt.geometry import normals
from prt.geometry.world import SceneMesh, with_twins
from prt.sh import zonal


def scene_mesh(parts):
    """A SceneMesh from (vertices, faces, albedo (3,), double_sided) parts, with the twin
    layer of the double-sided parts after all of them (as Scene.build makes it)."""
    P, N, F, A, ids, D = [], [], [], [], [], []
    offset = 0
    for k, (v, f, albedo, two) in enumerate(parts):
        P.append(np.asarray(v, float))
        N.append(normals.vertex_normals(v, f))
        F.append(np.asarray(f) + offset)
        A.append(np.broadcast_to(np.asarray(albedo, float), np.shape(v)))
        ids.append(np.full(len(v), k, dtype=np.int32))
        D.append(np.full(len(f), two, dtype=bool))
        offset += len(v)
    return with_twins(SceneMesh(np.concatenate(P), np.concatenate(N), np.concatenate(F),
                                np.concatenate(A).astype(np.float32), np.concatenate(ids),
                                np.concatenate(D), names=[str(k) for k in range(len(parts))]))


def ray_stress_mesh():
    """A closed icosphere, a box resting on it and a 4 x 4 grid floor: shared edges and
    vertices, faces of every orientation, coplanar neighbours."""
    s = trimesh.creation.icosphere(3)
    b = trimesh.creation.box((0.8, 0.8, 0.8))
    b.apply_translation((0.0, 0.0, 1.4))
    xs = np.linspace(-2, 2, 5)
    gv = np.array([[x, y, -1.0] for y in xs for x in xs])
    gf = np.array([[i + 5 * j, i + 1 + 5 * j, i + 6 + 5 * j] for j in range(4) for i in range(4)]
                  + [[i + 5 * j, i + 6 + 5 * j, i + 5 + 5 * j] for j in range(4) for i in range(4)])
    parts = [(s.vertices, s.faces), (b.vertices, b.faces), (gv, gf)]
    v, f, base = [], [], 0
    for pv, pf in parts:
        v.append(pv)
        f.append(np.asarray(pf) + base)
        base += len(pv)
    return np.vstack(v), np.vstack(f)


def sphere_on_ground(subdivisions, resolution, sphere_albedo, ground_albedo):
    """A radius-0.5 icosphere resting on a 4 x 4 ground grid at y = 0: a SimpleNamespace
    mesh (positions, normals, faces int64, albedo float32, double_sided) and the number
    of sphere vertices (they come first)."""
    from types import SimpleNamespace

    s = trimesh.creation.icosphere(subdivisions, radius=0.5)
    sv = s.vertices + [0.0, 0.5, 0.0]
    gv, gf = meshmod.ground_plane([0.0, 0.0, 0.0], [4.0, 4.0], resolution)
    P = np.vstack([sv, gv])
    F = np.vstack([s.faces, gf + len(sv)])
    N = np.vstack([normals.vertex_normals(sv, s.faces), normals.vertex_normals(gv, gf)])
    A = np.vstack([np.broadcast_to(sphere_albedo, sv.shape),
                   np.broadcast_to(ground_albedo, gv.shape)])
    mesh = SimpleNamespace(positions=P, normals=N, faces=F.astype(np.int64),
                           albedo=A.astype(np.float32), double_sided=np.zeros(len(F), bool))
    return mesh, len(sv)


def integrating_sphere(cut=0.8, subdivisions=3):
    """A unit icosphere with its faces flipped to face inward and the faces whose centroid
    has y > cut removed: (vertices, faces, the opening's fraction of the sphere's area,
    rim (V,) bool marking the vertices on the opening's edge)."""
    s = trimesh.creation.icosphere(subdivisions)
    f = s.faces[:, ::-1]
    area, _ = meshmod.face_areas(s.vertices, f)
    keep = s.vertices[f].mean(axis=1)[:, 1] < cut
    frac = area[~keep].sum() / area.sum()  # the opening's fraction of the sphere's area
    v, f, _ = meshmod.clean(s.vertices, f[keep])
    edges = np.sort(f[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    e, count = np.unique(edges, axis=0, return_counts=True)
    rim = np.zeros(len(v), bool)
    rim[e[count == 1].ravel()] = True
    return v, f, frac, rim


def unit_sphere(subdivisions):
    """An icosphere with its vertices exactly on the unit sphere: positions (V, 3) float64
    (also its exact normals) and faces (F, 3) int32, counter-clockwise seen from outside."""
    m = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)
    v = np.asarray(m.vertices, dtype=np.float64)
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    return v, np.asarray(m.faces, dtype=np.int32)


def unshadowed(normals, order=3):
    """The closed-form unshadowed transfer A_l y_lm(n) of each normal (V, order^2), float32
    (A_l the clamped-cosine eigenvalues): what precompute gives a convex object."""
    return zonal.directional(zonal.clamped_cosine(order), normals).astype(np.float32)
