"""The face-limit vertex transfer (``vertex_transfer = "face_limit"``,
prt.geometry.fans): its weights in closed form (a pyramid apex, a ridge, a split edge, a
crease), a flat mesh where it changes nothing (bit for bit, every mode), the unoccluded
DC term of a vertex on a dihedral ridge in closed form (shadowed, and interreflected
through the share that sees the vertex itself), prt against the reference tracer's own
average over a small circle about each vertex, determinism, resume and refinement."""

import dataclasses
import math
from types import SimpleNamespace

import numpy as np
import pytest
import trimesh
from support import interrupt_after, poly_sky, project, scene_mesh, sphere_on_ground
from support.reference_tracer import ReferenceTracer

from prt.errors import ParamError
from prt.geometry import mesh as meshmod
from prt.geometry import refine as surgery
from prt.geometry.fans import Fans
from prt.kinds import registry
from prt.settings import Refinement, TransferSettings
from prt.shading.shade import shade
from prt.transfer import refine as refinement
from prt.transfer.compute import compute
from prt.transfer.executor import ThreadExecutor
from prt.transfer.plan import Plan, mesh_arrays

BETA = math.radians(30.0)  # the ridge's faces tilt this far from its vertices' normal


def _st(mode="shadowed", vt="face_limit", **kw):
    base = dict(order=3, mode=mode, samples=1024, seed=3, vertex_transfer=vt)
    return TransferSettings(**{**base, **kw})


def _ridge(n=8, beta=BETA, double_sided=False):
    """A convex roof: two strips of n x 1 quads meeting at a ridge along x at z = 0,
    sloping down at ``beta`` on either side; every vertex's normal is +z (smooth
    shading of the ridge as one surface). Returns the mesh and the ridge's middle
    vertex (its faces: two on each side, corner angles pi / 2 each)."""
    xs = np.linspace(-1.0, 1.0, n + 1)
    w = 0.5
    rows = [(-w * math.cos(beta), -w * math.sin(beta)), (0.0, 0.0),
            (w * math.cos(beta), -w * math.sin(beta))]
    P = np.array([[x, y, z] for y, z in rows for x in xs])
    F = []
    for j in range(2):
        for i in range(n):
            a, b = j * (n + 1) + i, j * (n + 1) + i + 1
            c, d = a + n + 1, b + n + 1
            F += [[a, b, d], [a, d, c]]
    F = np.array(F)
    mesh = scene_mesh([(P, F, (0.8, 0.8, 0.8), double_sided)])
    V = P.shape[0]
    mesh.normals[:V] = [0.0, 0.0, 1.0]
    mesh.normals[V:] = [0.0, 0.0, -1.0]  # the twin layer, if any
    return mesh, (n + 1) + n // 2


def test_fan_weights_in_closed_form():
    # a square pyramid's apex: four faces, equal corner angles, normals at 40 degrees
    # from +z towards +x, +y, -x, -y
    h = math.tan(math.radians(40.0))
    P = np.array([[0, 0, h], [1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0]], float)
    F = np.array([[0, 1, 2], [0, 2, 3], [0, 3, 4], [0, 4, 1]])
    up = np.tile([0.0, 0.0, 1.0], (len(P), 1))
    fans = Fans.of(P, F, up)
    apex = slice(fans.ptr[0], fans.ptr[1])
    assert np.allclose(fans.weight[apex], 0.25)
    # face (0, 1, 2) has normal (h, h, 1) (unnormalised), the others (+-h, +-h, 1):
    # d . n > 0 iff h (sx dx + sy dy) + dz > 0, counted by hand for each direction
    d = np.array([[0, 0, 1], [1, 0, -0.5 * h], [1, 0.6, -1.2 * h], [1, 0.4, 0.8 * h],
                  [0.3, 0, -1]], float)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    np.testing.assert_allclose(fans.weights(d, 0, 1), [1.0, 0.5, 0.25, 0.75, 0.0],
                               atol=1e-15)
    # the shortcut (rays near the normal skip the loop) changes no weight
    many = np.random.default_rng(2).normal(size=(4096, 3)).astype(np.float32)
    many[:, 2] = np.abs(many[:, 2])
    many /= np.linalg.norm(many, axis=1, keepdims=True)
    assert 0.0 < fans.cutoff[0] < 1.0
    slow = dataclasses.replace(fans, cutoff=np.full_like(fans.cutoff, 2.0))
    fast_w = fans.weights(many, 0, 1)
    assert np.array_equal(fast_w, slow.weights(many, 0, 1))
    assert 0.1 < np.mean(fast_w == 1.0) < 0.9  # both paths are taken
    # a flat fan of unequal corner angles: every upward direction has weight 1 exactly
    flat = np.array([[0, 0, 0], [1, 0, 0], [0.2, 1, 0], [-1, 0.1, 0], [0.1, -1, 0]], float)
    ff = Fans.of(flat, F, up)
    up = np.random.default_rng(0).normal(size=(64, 3))
    up[:, 2] = np.abs(up[:, 2]) + 1e-3
    assert np.all(ff.weights(up, 0, 1) == 1.0)
    assert np.isclose(ff.weight[ff.ptr[0]:ff.ptr[1]].sum(), 1.0)
    assert not np.allclose(ff.weight[ff.ptr[0]:ff.ptr[1]], 0.25)  # corner angles, not counts


def test_a_vertex_made_on_an_edge_weighs_the_two_faces_equally_and_old_ones_keep_theirs():
    mesh, mid = _ridge()
    before = Fans.of(mesh.positions, mesh.faces, mesh.normals)
    edges, _, geo = surgery.mesh_edges(mesh.positions, mesh.faces)
    # split the ridge edges on both sides of the middle vertex and one slope edge
    pick = np.zeros(int(geo.max()) + 1, bool)
    on_ridge = np.all(np.abs(mesh.positions[edges][:, :, 2]) < 1e-12, axis=1)
    touches = np.any(edges == mid, axis=1)
    pick[geo[on_ridge & touches]] = True
    refined, _ = surgery.split_edges(mesh, pick[geo])
    after = Fans.of(refined.positions, refined.faces, refined.normals)
    V = mesh.positions.shape[0]
    n1 = np.array([0.0, math.sin(BETA), math.cos(BETA)])
    for v in range(V, refined.positions.shape[0]):
        e = slice(after.ptr[v], after.ptr[v + 1])
        side = after.normal[e] @ n1 > 0.999  # the faces in the plane of one slope
        assert 0 < side.sum() < after.ptr[v + 1] - after.ptr[v]
        assert np.isclose(after.weight[e][side].sum(), 0.5)
    # the middle vertex: its faces were split, its weight per plane is unchanged
    d = np.random.default_rng(1).normal(size=(256, 3))
    d[:, 2] = np.abs(d[:, 2])
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    np.testing.assert_allclose(after.weights(d, mid, mid + 1), before.weights(d, mid, mid + 1),
                               atol=1e-12)


def test_a_crease_split_vertex_sees_only_its_own_side():
    # an L: a floor and a wall sharing an edge, built with separate vertices (a crease)
    fv, ff = meshmod.ground_plane([0.0, 0.0, 0.0], [2.0, 2.0], 2)
    wall = np.c_[fv[:, 0], fv[:, 2] + 1.0, np.full(len(fv), -1.0)]  # y in 0..2 at z = -1
    mesh = scene_mesh([(fv, ff, (0.5,) * 3, False), (wall, ff[:, ::-1], (0.5,) * 3, False)])
    fans = Fans.of(mesh.positions, mesh.faces, mesh.normals)
    # floor vertices see only floor faces (normal +y), wall vertices only wall faces
    for v in range(mesh.positions.shape[0]):
        e = slice(fans.ptr[v], fans.ptr[v + 1])
        ny = np.abs(fans.normal[e] @ [0, 1, 0])
        assert np.all(ny > 0.999) if v < len(fv) else np.all(ny < 1e-9)


@pytest.mark.parametrize("glossy", [False, True])
@pytest.mark.parametrize("mode", ["shadowed", "interreflected"])
def test_a_flat_mesh_is_unchanged_bit_for_bit(mode, glossy):
    # every face plane of a vertex is its tangent plane: W = 1 on every ray, for every
    # kind (scalar, coloured, and the glossy matrices of the ground's vertices)
    gv, gf = meshmod.ground_plane([0.0, 0.0, 0.0], [2.0, 2.0], 8)
    qv, qf = meshmod.ground_plane([0.0, 0.3, 0.0], [0.4, 0.4], 2)
    mesh = scene_mesh([(gv, gf, (0.6, 0.5, 0.4), False), (qv, qf[:, ::-1], (0.9,) * 3, True)])
    if glossy:
        shiny = np.arange(mesh.positions.shape[0]) < len(gv)
        mesh = SimpleNamespace(**{**vars(mesh), "glossy": shiny,
                                  "specular": np.where(shiny[:, None], [0.3, 0.3, 0.3], 0.0),
                                  "exponent": np.where(shiny, 8.0, 0.0)})
    a = compute(mesh, _st(mode, "point", samples=256), threads=1)
    b = compute(mesh, _st(mode, "face_limit", samples=256), threads=1)
    ka, kb = (registry.get(r.kind).to_members(r.coeffs) for r in (a, b))
    assert sorted(ka) == sorted(kb)
    for k in ka:
        assert ka[k].tobytes() == kb[k].tobytes(), k
    T = np.asarray(getattr(a.coeffs, "vector", a.coeffs))
    assert np.ptp(T[:, 0]) > 0.1  # the square does cast a shadow


def _dc(res, v):
    c = np.asarray(res.coeffs)
    return c[v, 0] if c.ndim == 2 else c[v, 0, :]


def test_the_dc_term_on_a_dihedral_ridge_follows_in_closed_form():
    # unoccluded convex ridge, vertex normal +z, faces tilted by beta: the directions
    # between the hemisphere and a face's plane form a wedge of integral (pi/2)(1 - cos b)
    # of cos over it, each weighed 1/2, so T_00 = sqrt(pi) (1 + cos b) / 4 (the point:
    # sqrt(pi) / 2)
    mesh, mid = _ridge()
    want = math.sqrt(math.pi) * (1 + math.cos(BETA)) / 4
    point = _dc(compute(mesh, _st(vt="point", samples=4096), threads=1), mid)
    face = _dc(compute(mesh, _st(samples=4096), threads=1), mid)
    assert point == pytest.approx(math.sqrt(math.pi) / 2, rel=1e-6)  # the closed form
    assert face == pytest.approx(want, rel=2e-3)
    assert abs(face - point) > 30 * 2e-3 * want  # a 3.3% change, not noise
    # interreflected: the share s = (1 - cos b) / 2 of the cosine sees the vertex
    # itself, so T = T_0 + s rho T: T_00 = T_0 / (1 - rho s), per channel
    rho = 0.8
    s = (1 - math.cos(BETA)) / 2
    inter = _dc(compute(mesh, _st("interreflected", samples=4096), threads=1), mid)
    np.testing.assert_allclose(inter, want / (1 - rho * s), rtol=3e-3)
    pinter = _dc(compute(mesh, _st("interreflected", "point", samples=4096), threads=1), mid)
    np.testing.assert_allclose(pinter, math.sqrt(math.pi) / 2, rtol=1e-6)  # sees no face
    # glossy (shadowed): the visibility is 1 but for the two wedges (solid angle 2 beta
    # each, weighed 1/2): M_00,00 = (4 pi - 2 beta) y_00^2 = 1 - beta / (2 pi); the
    # point's 1
    V = mesh.positions.shape[0]
    shiny = SimpleNamespace(**{**vars(mesh), "glossy": np.ones(V, bool),
                               "specular": np.full((V, 3), 0.3), "exponent": np.full(V, 8.0)})
    for vt, want_m in (("face_limit", 1 - BETA / (2 * math.pi)), ("point", 1.0)):
        g = compute(shiny, _st(vt=vt, samples=4096), threads=1).coeffs
        m00 = g.matrix[g.rows[mid], 0, 0]
        assert m00 == pytest.approx(want_m, rel=1e-3 if vt == "face_limit" else 1e-6), vt
    # glossy interreflected: the wedges (solid angle 2 beta in all) see the vertex itself,
    # whose converged diffuse T_00 is the interreflected closed form above: M_00,00 gains
    # y_00 (rho / pi) T_00 2 beta
    g = compute(shiny, _st("interreflected", samples=4096), threads=1).coeffs
    t00 = want / (1 - rho * s)
    np.testing.assert_allclose(g.vector[mid, 0], t00, rtol=1e-2)
    gain = 1 / (2 * math.sqrt(math.pi)) * (rho / math.pi) * t00 * 2 * BETA
    np.testing.assert_allclose(g.matrix[g.rows[mid], 0, 0], 1 - BETA / (2 * math.pi) + gain,
                               rtol=2e-3)


@pytest.fixture(scope="module")
def coarse():
    """A coarse icosphere (42 vertices: faces 16-19 degrees off the vertex normals) on a
    ground grid, and probe vertices on the sphere from the contact to the top."""
    mesh, n_sphere = sphere_on_ground(1, 16, np.array([0.9, 0.5, 0.2]),
                                      np.array([0.3, 0.8, 0.6]))
    h = mesh.positions[:n_sphere, 1]
    probe = np.argsort(h)[[4, 12, 20, 28, 36, 41]]
    return mesh, probe


def test_face_limit_matches_the_tracers_circle_average(coarse):
    mesh, probe = coarse
    order = 3
    L = project(poly_sky, order)
    tracer = ReferenceTracer(mesh.positions, mesh.faces, mesh.albedo[mesh.faces[:, 0]])
    ring, ring_se = tracer.ring_radiance(probe, mesh.normals, mesh.albedo[probe], poly_sky,
                                         60000, 0, seed=4, with_error=True)
    at_point, point_se = tracer.radiance(mesh.positions[probe], mesh.normals[probe],
                                         mesh.albedo[probe], poly_sky, 60000, 0, seed=5,
                                         with_error=True)
    face = shade(compute(mesh, _st(samples=4096), threads=2).coeffs, L, mesh.albedo)[probe]
    point = shade(compute(mesh, _st(vt="point", samples=4096), threads=2).coeffs, L,
                  mesh.albedo)[probe]
    # each prt definition agrees with the tracer's evaluation of the same thing, within
    # the tracer's noise (4 sigma) and prt's (stratified 4096 rays: well under 0.3%)
    np.testing.assert_array_less(np.abs(face - ring), 4 * ring_se + 3e-3 * ring)
    np.testing.assert_array_less(np.abs(point - at_point), 4 * point_se + 3e-3 * at_point)
    # and the two definitions differ by far more than that on this coarse sphere
    rel = (point - face) / face
    assert np.all(rel > 0.02) and np.all(np.abs(point - ring) > 5 * ring_se)


def test_deterministic_whatever_the_threads_and_resumable(coarse, tmp_path):
    mesh, _ = coarse
    st = _st("interreflected", samples=128)
    one = compute(mesh, st, threads=1).coeffs
    two = compute(mesh, st, executor=ThreadExecutor(2)).coeffs
    assert one.tobytes() == two.tobytes()
    ck = tmp_path / "ck"
    with pytest.raises(KeyboardInterrupt):
        compute(mesh, st, threads=1, checkpoint=ck, chunk_rays=128 * 8,
                progress=interrupt_after(3))
    resumed = compute(mesh, st, threads=1, checkpoint=ck, resume=True, chunk_rays=128 * 8)
    assert resumed.coeffs.tobytes() == one.tobytes()
    assert resumed.rays < mesh.positions.shape[0] * 128
    # a point job's chunks are another job's: the key names the definition
    a = Plan.make(mesh_arrays(mesh), st).key
    b = Plan.make(mesh_arrays(mesh), st.override(vertex_transfer="point")).key
    assert a != b and "vertex_transfer" not in b


def test_refinement_keeps_the_definition():
    mesh, mid = _ridge(4)
    V = mesh.positions.shape[0]
    st = _st(samples=256, refine=Refinement(2 * V, 1e-6))
    r = refinement.refine(mesh, st, threads=1)
    assert r.vertices_after > V
    first = compute(mesh, st, threads=1).coeffs
    assert r.result.coeffs[:V].tobytes() == first.tobytes()
    # every new vertex (normal +z, interpolated) lies on the ridge (two planes, weights
    # 1/2: the ridge's closed form, test above) or inside one slope (one plane, weight 1:
    # one wedge of the same size, weighed fully: the same closed form), never the
    # point's sqrt(pi) / 2
    dc = r.result.coeffs[V:, 0]
    ridge = np.abs(r.mesh.positions[V:, 2]) < 1e-12
    assert np.count_nonzero(~ridge) > 0
    want = math.sqrt(math.pi) * (1 + math.cos(BETA)) / 4
    np.testing.assert_allclose(dc, want, rtol=1e-2)


def test_an_unknown_definition_is_a_parameter_error():
    with pytest.raises(ParamError, match="vertex_transfer must be one of face_limit, point"):
        TransferSettings(vertex_transfer="corner")


def test_the_transfer_file_records_the_definition(tmp_path):
    from prt.io import transferfile

    mesh, _ = _ridge(2)
    names = []
    for vt in ("face_limit", "point"):
        res = compute(mesh, _st(vt=vt, samples=64), threads=1)
        path = tmp_path / f"{vt}.npz"
        transferfile.save(path, transferfile.TransferData.from_result(mesh, res, "h"))
        assert transferfile.load(path).vertex_transfer == vt
        names.append(set(np.load(path).files))
    # a point file has no new member: its bytes are those of files written before
    assert names[0] - names[1] == {"vertex_transfer"}


def test_white_furnace_of_a_convex_object():
    # constant radiance 1, albedo 1, a lone coarse icosphere: interreflected face-limit
    # transfer gives radiance 1 (the sliver a vertex's own faces hide sees the surface
    # itself, of radiance 1: T = T_0 / (1 - s) with the same sampled share s in both);
    # shadowed is darker by that share, the point sees the whole sky
    s = trimesh.creation.icosphere(1)
    m = scene_mesh([(s.vertices, s.faces, (1.0, 1.0, 1.0), False)])
    L = np.zeros((9, 3))
    L[0] = math.sqrt(4 * math.pi)
    inter = shade(compute(m, _st("interreflected", samples=256, tolerance=1e-7),
                          threads=1).coeffs, L, m.albedo)
    np.testing.assert_allclose(inter, 1.0, atol=1e-5)
    shadowed = shade(compute(m, _st(samples=256), threads=1).coeffs, L, m.albedo)
    assert np.all(shadowed < 0.995) and np.all(shadowed > 0.9)
    point = shade(compute(m, _st(vt="point", samples=256), threads=1).coeffs, L, m.albedo)
    np.testing.assert_allclose(point, 1.0, atol=1e-6)


def test_a_twin_layer_sees_its_own_faces_with_negated_normals():
    # a double-sided ridge: each twin vertex's fan is its original's, normals negated,
    # same weights (the twin faces' reversed winding), never the other layer's faces
    mesh, mid = _ridge(double_sided=True)
    V = mesh.positions.shape[0] // 2
    fans = Fans.of(mesh.positions, mesh.faces, mesh.normals)
    n_traced = mesh.twins.n_traced
    for v in (mid, 0, V - 1):
        twin = int(np.flatnonzero(np.all(mesh.positions[V:] == mesh.positions[v], axis=1))[0]) + V
        a, b = slice(fans.ptr[v], fans.ptr[v + 1]), slice(fans.ptr[twin], fans.ptr[twin + 1])
        assert np.all(fans.face[a] < n_traced) and np.all(fans.face[b] >= n_traced)
        np.testing.assert_allclose(np.sort(fans.weight[a]), np.sort(fans.weight[b]))
        key = lambda n: np.round(n, 12).tolist()  # noqa: E731
        assert sorted(map(key, fans.normal[a])) == sorted(map(key, -fans.normal[b]))
