"""Edge splitting (prt.geometry.refine): watertight (no T-junctions) across creases and
twin layers, area and surface unchanged, interpolated normals, old vertices untouched."""

import numpy as np
import pytest
import trimesh
from support.scenes import scene_mesh

from prt.errors import PrtError
from prt.geometry import normals, refine, world
from prt.geometry.mesh import face_areas


def _box_mesh(double_sided):
    """A cube with hard (crease-split) edges: every corner is three vertices."""
    box = trimesh.creation.box()
    v, f, n, _ = normals.crease_normals(box.vertices, box.faces, 60.0)
    return world.with_twins(world.SceneMesh(
        positions=v, normals=n, faces=f, albedo=np.full(v.shape, 0.5, np.float32),
        object_id=np.zeros(len(v), np.int32), double_sided=np.full(len(f), double_sided),
        names=["box"]))


def _geometric_edge_use(mesh):
    """How many faces use each geometric edge (by position)."""
    pid = refine.position_ids(mesh.positions)
    pf = pid[mesh.faces]
    e = np.sort(np.stack([pf, np.roll(pf, -1, axis=1)], axis=2).reshape(-1, 2), axis=1)
    _, count = np.unique(e, axis=0, return_counts=True)
    return count


def _area(mesh):
    return face_areas(mesh.positions, mesh.faces)[0].sum()


@pytest.mark.parametrize("double_sided", [False, True])
def test_random_splits_of_a_creased_box_stay_watertight_with_the_same_area(double_sided):
    m = _box_mesh(double_sided)
    per_edge = 4 if double_sided else 2  # faces on a closed edge: 2 per layer
    rng = np.random.default_rng(1)
    area = _area(m)
    for _ in range(4):
        edges, _, _ = refine.mesh_edges(m.positions, m.faces)
        V = m.positions.shape[0]
        m2, parents = refine.split_edges(m, rng.random(len(edges)) < 0.3)
        # a T-junction would leave a geometric edge with fewer faces than a closed one
        assert set(_geometric_edge_use(m2)) == {per_edge}
        assert _area(m2) == pytest.approx(area, rel=1e-14)
        # old vertices untouched and in order, new ones at the midpoints of their edges
        assert np.array_equal(m2.positions[:V], m.positions)
        assert np.array_equal(m2.normals[:V], m.normals)
        assert np.allclose(m2.positions[V:], m.positions[parents].mean(axis=1))
        assert m2.twins.n_traced * (2 if double_sided else 1) == len(m2.faces)
        m = m2
    assert m.positions.shape[0] > 200


def test_a_crease_edge_is_split_on_both_sides_each_with_its_own_normal():
    m = _box_mesh(False)
    edges, _, geo = refine.mesh_edges(m.positions, m.faces)
    # pick one index edge along a cube edge (its two faces' normals differ)
    P, N = m.positions, m.normals
    along = [k for k, (a, b) in enumerate(edges)
             if np.count_nonzero(geo == geo[k]) == 2 and np.dot(N[a], N[b]) > 0.99]
    pick = np.zeros(len(edges), bool)
    pick[along[0]] = True
    m2, parents = refine.split_edges(m, pick)
    assert parents.shape == (2, 2)  # both index copies of the geometric edge
    new = m2.positions[len(P):]
    assert np.array_equal(new[0], new[1])  # bit-identical positions: watertight
    n = m2.normals[len(P):]
    assert np.dot(n[0], n[1]) == pytest.approx(0.0, abs=1e-12)  # the two faces' sides
    assert set(_geometric_edge_use(m2)) == {2}


def test_a_new_vertex_gets_the_interpolated_renormalised_normal_not_a_recomputed_one():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 0, -1], [1, 0, -1]], float)
    f = np.array([[0, 1, 2], [2, 1, 3]])
    m = scene_mesh([(v, f, (0.5, 0.5, 0.5), False)])
    m.normals = np.array([[0, 1, 0], [1, 1, 0], [0, 1, 1], [0, 1, 0]], float)
    m.normals /= np.linalg.norm(m.normals, axis=1, keepdims=True)
    edges, _, _ = refine.mesh_edges(m.positions, m.faces)
    k = int(np.flatnonzero((edges == [0, 1]).all(axis=1))[0])
    pick = np.zeros(len(edges), bool)
    pick[k] = True
    m2, parents = refine.split_edges(m, pick)
    want = (m.normals[0] + m.normals[1]) / np.linalg.norm(m.normals[0] + m.normals[1])
    assert np.allclose(m2.normals[4], want, atol=1e-15)
    # a recomputed normal of the flat plane would be +Y
    assert np.dot(m2.normals[4], [0, 1, 0]) < 0.93
    assert np.allclose(m2.positions[4], [0.5, 0, 0])
    assert len(m2.faces) == 3  # the split face becomes two, its neighbour is untouched


def test_two_split_edges_cut_the_quad_along_its_shorter_diagonal():
    v = np.array([[0, 0, 0], [4, 0, 0], [0, 0, -1]], float)
    m = scene_mesh([(v, np.array([[0, 1, 2]]), (0.5, 0.5, 0.5), False)])
    edges, _, _ = refine.mesh_edges(m.positions, m.faces)
    pick = np.array([tuple(e) in {(0, 1), (1, 2)} for e in edges])
    m2, _ = refine.split_edges(m, pick)
    assert len(m2.faces) == 3 and _area(m2) == pytest.approx(_area(m), rel=1e-15)
    P = m2.positions
    # the quad (v0, m01, m12, v2): diagonal m01-v2 (length ~2.2) beats v0-m12 (~2.06)?
    d1 = np.linalg.norm(P[0] - P[4])
    d2 = np.linalg.norm(P[3] - P[2])
    uses = {tuple(sorted(map(int, e))) for f in m2.faces for e in ((f[0], f[1]), (f[1], f[2]),
                                                                     (f[2], f[0]))}
    short = (0, 4) if d1 < d2 else (2, 3)
    assert short in uses
    assert (2, 3) not in uses if short == (0, 4) else (0, 4) not in uses


def test_twin_faces_are_paired_after_splitting():
    m = _box_mesh(True)
    edges, _, _ = refine.mesh_edges(m.positions, m.faces)
    m2, _ = refine.split_edges(m, np.arange(len(edges)) % 3 == 0)
    tw = m2.twins.face_twin
    n = m2.twins.n_traced
    assert np.all(tw[:n] >= n)
    # a twin covers the same triangle (the reversed winding, up to a rotation of its
    # corners) over vertices with negated normals
    P, N = m2.positions, m2.normals
    for f in range(n):
        a, b = m2.faces[f], m2.faces[tw[f]][::-1]
        turn = [k for k in range(3) if np.array_equal(P[a], P[np.roll(b, k)])]
        assert len(turn) == 1
        assert np.array_equal(N[a], -N[np.roll(b, turn[0])])


def test_a_wrong_flag_array_is_an_error():
    m = _box_mesh(False)
    with pytest.raises(PrtError, match="one flag per edge"):
        refine.split_edges(m, np.zeros(3, bool))
