"""prt.geometry.raycast: occlusion and closest hits against analytic answers, threads, tfar,
barycentrics, and input validation."""

import numpy as np
import pytest
import trimesh

from prt.errors import PrtError
from prt.geometry.raycast import RayScene

# Embree's hit distance is float32 arithmetic on float32 inputs: a few ulps of the
# coordinates' magnitude (here ~3), i.e. ~1e-6 absolute; 1e-5 leaves a margin.
T_TOL = 1e-5


@pytest.fixture(scope="module")
def quad():
    """The unit square [0,1]^2 at z = 0, two triangles, normal +z."""
    v = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0.0]])
    f = np.array([[0, 1, 2], [0, 2, 3]])
    return v, f, RayScene(v, f)


def test_intersect_plane_distance_and_barycentrics(quad, rng):
    v, f, rs = quad
    n = 5000
    target = np.c_[rng.random((n, 2)), np.zeros(n)]
    origin = target + np.c_[rng.normal(size=(n, 2)) * 0.3, 0.5 + rng.random(n)]
    d = target - origin
    dist = np.linalg.norm(d, axis=1)
    d /= dist[:, None]
    h = rs.intersect(origin, d)
    assert h.prim.dtype == np.int32 and h.t.dtype == np.float32
    assert np.all(h.prim >= 0)
    np.testing.assert_allclose(h.t, dist, atol=T_TOL)
    # hit point = (1-u-v) p0 + u p1 + v p2 of faces[prim]
    tri = v[f[h.prim]]
    p = ((1 - h.u - h.v)[:, None] * tri[:, 0] + h.u[:, None] * tri[:, 1]
         + h.v[:, None] * tri[:, 2])
    np.testing.assert_allclose(p, target, atol=T_TOL)


def test_misses_and_occluded(quad):
    _, _, rs = quad
    o = np.array([[0.5, 0.5, 1.0], [0.5, 0.5, 1.0], [3.0, 3.0, 1.0], [0.5, 0.5, -1.0]])
    d = np.array([[0, 0, -1.0], [0, 0, 1.0], [0, 0, -1.0], [0, 0, 1.0]])
    h = rs.intersect(o, d)
    assert h.prim.tolist()[1:3] == [-1, -1] and h.prim[0] >= 0 and h.prim[3] >= 0
    assert np.isinf(h.t[1]) and np.isinf(h.t[2])
    # single-sidedness is not Embree's business: the back of the quad blocks too
    assert rs.occluded(o, d).tolist() == [True, False, False, True]
    # tfar: the plane is 1 away; a segment of length 0.9 is free, 1.1 blocked
    assert rs.occluded(o[:1], d[:1], tfar=0.9).tolist() == [False]
    assert rs.occluded(o[:1], d[:1], tfar=1.1).tolist() == [True]
    assert rs.occluded(o, d, tfar=np.array([0.5, 9, 9, 1.5])).tolist() == \
        [False, False, False, True]


def test_sphere_occlusion_matches_geometry(rng):
    s = trimesh.creation.icosphere(4)
    rs = RayScene(s.vertices, s.faces)
    n = 200_000  # several pieces: exercises the thread pool
    o = np.tile([0.0, 0.0, -3.0], (n, 1))
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    occ = rs.occluded(o, d)
    # a ray from distance 3 hits the unit sphere iff its angle to the centre is below
    # asin(1/3); the inscribed polyhedron (inradius ~0.9995) shifts the edge slightly,
    # so only rays clear of the boundary band are checked
    cosang = d[:, 2]
    c_edge = np.cos(np.arcsin(1 / 3))
    sure_hit = cosang > np.cos(np.arcsin(0.99 / 3))
    sure_miss = cosang < np.cos(np.arcsin(1.01 / 3))
    assert np.all(occ[sure_hit]) and not np.any(occ[sure_miss & (cosang < c_edge)])
    # serial and threaded agree exactly
    assert np.array_equal(occ, rs.occluded(o, d, parallel=False))
    h1, h2 = rs.intersect(o, d), rs.intersect(o, d, parallel=False)
    assert np.array_equal(h1.prim, h2.prim) and np.array_equal(h1.t, h2.t)
    # closest hit of the central ray: t = 2 up to the polyhedron's inradius (the
    # icosphere has a vertex near the pole) and float32 rounding
    h = rs.intersect(o[:1], np.array([[0, 0, 1.0]]))
    assert 2.0 - T_TOL <= h.t[0] <= 2.0 + 1e-3
    rs.close()


def test_bad_input(quad):
    _, _, rs = quad
    with pytest.raises(PrtError, match="shape"):
        rs.occluded(np.zeros((3, 3)), np.zeros((2, 3)))
    with pytest.raises(PrtError, match="NaN"):
        rs.intersect(np.full((1, 3), np.nan), np.ones((1, 3)))
    with pytest.raises(PrtError, match="tfar"):
        rs.occluded(np.zeros((1, 3)), np.ones((1, 3)), tfar=-1.0)
    with pytest.raises(PrtError, match="faces"):
        RayScene(np.zeros((3, 3)), np.array([[0, 1, 5]]))
    with pytest.raises(PrtError, match="NaN"):
        RayScene(np.full((3, 3), np.nan), np.array([[0, 1, 2]]))


def test_copy_hits_kernel_matches_python():
    from prt.geometry.raycast import _copy_hits_kernel

    p = np.array([3, -1, 0, -1], np.int32)
    ru = np.array([0.1, 7.0, 0.3, -2.0], np.float32)
    rv = np.array([0.2, 8.0, 0.4, 5.0], np.float32)
    rt = np.array([1.5, 1e30, 2.5, 3.0], np.float32)
    outs = []
    for k in (_copy_hits_kernel, _copy_hits_kernel.py_func):
        o = (np.empty(4, np.int32), np.empty(4, np.float32), np.empty(4, np.float32),
             np.empty(4, np.float32))
        k(p, ru, rv, rt, *o)
        outs.append(o)
    for a, b in zip(*outs, strict=True):
        np.testing.assert_array_equal(a, b)
    prim, u, v, t = outs[0]
    assert prim.tolist() == [3, -1, 0, -1] and u.tolist() == [ru[0], 0, ru[2], 0]
    assert v.tolist() == [rv[0], 0, rv[2], 0] and t[0] == rt[0] and np.isinf(t[[1, 3]]).all()
