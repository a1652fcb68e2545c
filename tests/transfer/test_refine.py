"""Adaptive refinement (prt.transfer.refine): it refines where the transfer changes and
nowhere else, never refines a constant transfer, computes only the new vertices (the old
ones bit for bit unchanged, the new ones as a full computation on the refined mesh), is
deterministic for a seed whatever the executor, resumes from its round checkpoints, and
measures edges through the kind registry."""

import numpy as np
import pytest
from support import interrupt_after, scene_mesh

from prt.errors import ParamError
from prt.geometry import mesh as meshmod
from prt.kinds import registry
from prt.kinds.vector import VectorKind
from prt.settings import Refinement, TransferSettings
from prt.transfer import refine as refinement
from prt.transfer.compute import compute
from prt.transfer.executor import ThreadExecutor

FOOT = np.array([0.0, 0.0, 0.0])  # the point of the plane under the occluder
HEIGHT = 0.15


@pytest.fixture(scope="module")
def plane_and_occluder():
    """A 2 x 2 plane (16 x 16 quads, 0.125 apart) under a small flat square (0.1 wide,
    facing up) at height 0.15: a point-like occluder whose own transfer is constant
    (its vertices see the whole sky)."""
    gv, gf = meshmod.ground_plane([0.0, 0.0, 0.0], [2.0, 2.0], 16)
    qv, qf = meshmod.ground_plane(FOOT + [0.0, HEIGHT, 0.0], [0.1, 0.1], 1)
    return scene_mesh([(gv, gf, (0.5, 0.5, 0.5), False), (qv, qf, (0.5, 0.5, 0.5), False)])


def _settings(mode="shadowed", n=900, tol=0.03, **kw):
    return TransferSettings(order=3, mode=mode, samples=256, seed=5,
                            refine=Refinement(n, tol), **kw)


def test_a_plane_under_a_point_like_occluder_refines_around_the_shadow_only(
        plane_and_occluder):
    m = plane_and_occluder
    V = m.positions.shape[0]
    r = refinement.refine(m, _settings(n=700), threads=2)
    assert r.rounds >= 3 and r.vertices_after > 600
    new = slice(V, None)
    assert np.all(r.mesh.object_id[new] == 0)  # the occluder's transfer is constant
    dist = np.linalg.norm((r.mesh.positions[new] - FOOT)[:, [0, 2]], axis=1)
    # the occluder hides more than the tolerance of the sky only within about its
    # height of its foot: the new vertices are there (the farthest is a midpoint of the
    # first round, on an edge from a vertex near the foot), none in the rest of the
    # plane, 95% of which lies further than 0.4 from the foot
    assert dist.max() < 0.4
    assert np.median(dist) < HEIGHT
    # repeated rounds went well below the 0.125 grid near the foot
    edges, _, geo, change, _ = refinement.edge_changes(r.mesh, r.result.coeffs, "scalar")
    length = np.linalg.norm(np.diff(r.mesh.positions[edges], axis=1)[:, 0], axis=1)
    assert length.min() < 0.125 / 8
    assert r.largest_change == pytest.approx(change.max())
    assert r.summary().startswith(f"refined {V} -> {r.vertices_after} vertices in "
                                  f"{r.rounds} rounds, largest remaining edge change ")


@pytest.mark.parametrize("mode", ["unshadowed", "shadowed", "interreflected"])
def test_a_constant_transfer_never_refines(mode):
    """A lone plane sees the whole sky from every vertex: its transfer is exactly the
    closed form of its one normal (the shadowed estimator's control variate is exact
    there), constant over the mesh, and no edge changes at all."""
    gv, gf = meshmod.ground_plane([0.0, 0.0, 0.0], [2.0, 2.0], 8)
    m = scene_mesh([(gv, gf, (0.5, 0.5, 0.5), False)])
    r = refinement.refine(m, _settings(mode, n=10_000, tol=1e-9), threads=2)
    assert r.rounds == 0 and r.vertices_after == m.positions.shape[0]
    assert r.largest_change == 0.0
    ref = compute(m, _settings(mode), threads=2)
    assert r.result.coeffs.tobytes() == ref.coeffs.tobytes()


@pytest.mark.parametrize("mode", ["shadowed", "interreflected"])
def test_only_new_vertices_are_computed_old_ones_unchanged(plane_and_occluder, mode):
    m = plane_and_occluder
    V = m.positions.shape[0]
    st = _settings(mode, n=500)
    rounds = []
    r = refinement.refine(m, st, threads=2, on_round=lambda k, a, b: rounds.append(a))
    first = compute(m, st, threads=2)
    assert r.result.coeffs[:V].tobytes() == first.coeffs.tobytes()
    full = compute(r.mesh, st, threads=2)  # everything on the refined mesh
    new = r.result.coeffs[V:]
    last = rounds[-1]  # the first vertex of the last round
    if mode == "shadowed":
        # a vertex's rays depend only on its index, position, normal and its faces (the
        # ray offsets): the last round's vertices see what a full computation on the
        # refined mesh sees, the same bits; earlier ones were offset within larger faces,
        # which moves a few of their rays across a shadow edge (Monte Carlo noise)
        assert r.result.coeffs[last:].tobytes() == full.coeffs[last:].tobytes()
        same = np.all(new == full.coeffs[V:], axis=1)
        assert same.mean() > 0.9
        np.testing.assert_allclose(new, full.coeffs[V:], atol=0.02 * np.abs(new).max())
    else:
        # new vertices gather from the old vertices' stored (first-pass) transfer, the
        # full recompute from the refined old vertices: equal up to that difference
        np.testing.assert_allclose(new, full.coeffs[V:], atol=0.02 * np.abs(new).max())
    assert r.result.rays == r.vertices_after * 256


def test_interreflection_at_new_vertices_gathers_from_the_whole_refined_mesh():
    """Under a double-sided, bright square the plane receives bounced light: the new
    vertices get it (from old and new vertices alike) as a full computation does."""
    gv, gf = meshmod.ground_plane([0.0, 0.0, 0.0], [2.0, 2.0], 16)
    qv, qf = meshmod.ground_plane([0.0, HEIGHT, 0.0], [0.3, 0.3], 2)
    m = scene_mesh([(gv, gf, (0.9, 0.6, 0.3), False), (qv, qf, (0.9, 0.9, 0.9), True)])
    st = _settings("interreflected", n=700)
    r = refinement.refine(m, st, threads=2)
    V = m.positions.shape[0]
    full = compute(r.mesh, st, threads=2)
    direct = compute(r.mesh, st.override(mode="shadowed"), threads=2).coeffs
    new = r.result.coeffs[V:]
    bounced = new[:, 0] - direct[V:, :1]  # the DC term's bounced light, per channel
    assert bounced.max() > 0.02  # there is interreflection to get right
    np.testing.assert_allclose(new, full.coeffs[V:], atol=0.02 * np.abs(new).max())
    # channels differ by the plane's own colour (0.9, 0.6, 0.3) in what it bounces
    assert np.all(bounced[:, 0] >= bounced[:, 2])


def test_bounce_given_solves_the_fixed_point_at_the_new_vertices(rng):
    """With the old vertices held at the converged solution, the new vertices' solution
    is the converged solution's (the restricted fixed point is the same equation)."""
    from prt.transfer import bounce as bouncer

    V, C, start = 300, 4, 220
    T0 = rng.random((V, C))
    albedo = rng.uniform(0.3, 0.9, (V, 3))
    nnz = rng.integers(0, 8, V)
    indptr = np.concatenate([[0], np.cumsum(nnz)])
    indices = rng.integers(0, V, indptr[-1]).astype(np.int32)
    data = (rng.random(indptr[-1]) / 8).astype(np.float32)  # row sums < 1: converges
    full, _ = bouncer.bounce(T0, albedo, indptr, indices, data, tolerance=1e-9)
    sub_ptr = indptr[start:] - indptr[start]
    lo = indptr[start]
    got, _ = bouncer.bounce_given(T0[start:], albedo, sub_ptr, indices[lo:], data[lo:],
                                  full[:start], tolerance=1e-9)
    np.testing.assert_allclose(got, full[start:], rtol=2e-6, atol=1e-6)


def test_deterministic_whatever_the_executor(plane_and_occluder):
    st = _settings(n=600)
    a = refinement.refine(plane_and_occluder, st, threads=1)
    b = refinement.refine(plane_and_occluder, st, executor=ThreadExecutor(2),
                          chunk_rays=None)
    assert a.result.coeffs.tobytes() == b.result.coeffs.tobytes()
    assert a.mesh.faces.tobytes() == b.mesh.faces.tobytes()
    assert a.mesh.positions.tobytes() == b.mesh.positions.tobytes()


def test_resume_after_an_interruption_gives_the_same_bytes(plane_and_occluder, tmp_path):
    st = _settings(n=700)
    want = refinement.refine(plane_and_occluder, st, threads=2)
    ck = tmp_path / "ck"
    rounds = []
    with pytest.raises(KeyboardInterrupt):
        # chunks of 2**12 rays: round 0 has 19 chunks, so this stops inside round 1
        refinement.refine(plane_and_occluder, st, threads=1, checkpoint=ck,
                          chunk_rays=4096, progress=interrupt_after(22),
                          on_round=lambda k, a, b: rounds.append(k))
    assert (ck / "rounds" / "round_000.npz").is_file()
    got = refinement.refine(plane_and_occluder, st, threads=2, checkpoint=ck,
                            chunk_rays=4096, resume=True)
    # the chunk size does not enter the transfer: the same bytes as a run without chunks
    assert got.result.coeffs.tobytes() == want.result.coeffs.tobytes()
    assert got.mesh.faces.tobytes() == want.mesh.faces.tobytes()
    assert got.result.rays < want.result.rays  # round 0 was not cast again
    assert not ck.exists()


def test_glossy_refinement_resumes_to_the_same_bytes(plane_and_occluder, tmp_path):
    m = _glossy(plane_and_occluder)
    st = _settings("interreflected", n=500, tol=0.05, bounces=1)
    want = refinement.refine(m, st, threads=2)
    ck = tmp_path / "ck"
    with pytest.raises(KeyboardInterrupt):
        refinement.refine(m, st, threads=1, checkpoint=ck, chunk_rays=4096,
                          progress=interrupt_after(22))
    assert (ck / "rounds" / "round_000.npz").is_file()
    got = refinement.refine(m, st, threads=2, checkpoint=ck, chunk_rays=4096, resume=True)
    for name in ("vector", "matrix", "rows", "normals", "specular", "exponent"):
        a, b = getattr(got.result.coeffs, name), getattr(want.result.coeffs, name)
        assert a.tobytes() == b.tobytes(), name
    assert np.array_equal(got.mesh.glossy, want.mesh.glossy)


def test_a_budget_not_above_the_mesh_is_a_param_error(plane_and_occluder):
    with pytest.raises(ParamError, match="refine max_vertices 100 must exceed the mesh's 293"):
        refinement.refine(plane_and_occluder, _settings(n=100))


def test_the_budget_is_never_exceeded(plane_and_occluder):
    r = refinement.refine(plane_and_occluder, _settings(n=400, tol=1e-6), threads=2)
    assert 390 <= r.vertices_after <= 400


def test_edges_are_measured_through_the_kind(plane_and_occluder, monkeypatch):
    """The measure is the kind's ``features``: a kind that sees only the DC term (as a
    new kind would override it) changes what is split; nothing branches on shapes."""

    class DCOnly(VectorKind):
        def features(self, coeffs):
            return np.asarray(coeffs, np.float64)[:, :1] * 10.0

    m = plane_and_occluder
    T = compute(m, _settings(), threads=2).coeffs
    kind = DCOnly("test-dc-only", 1)
    monkeypatch.setitem(registry._KINDS, kind.name, kind)
    _, _, _, mine, _ = refinement.edge_changes(m, T, kind.name)
    _, edges, _, base, _ = refinement.edge_changes(m, T, "scalar")
    dc = np.asarray(T, np.float64)[:, 0] * 10.0
    e, _, geo = refinement.edge_changes(m, T, kind.name)[:3]
    want = np.zeros_like(mine)
    np.maximum.at(want, geo, np.abs(dc[e[:, 0]] - dc[e[:, 1]]))
    np.testing.assert_array_equal(mine, want)
    assert not np.array_equal(mine, base)


def test_choose_takes_the_largest_changes_first_within_the_budget():
    change = np.array([0.5, 0.9, 0.1, 0.9, 0.7])
    cost = np.array([1, 2, 1, 1, 1])
    # order: edge 1 (0.9, cost 2), edge 3 (0.9), edge 4 (0.7), edge 0 (0.5); 0.1 is under
    assert refinement.choose(change, cost, 0.2, 3).tolist() == [False, True, False, True,
                                                                 False]
    assert refinement.choose(change, cost, 0.2, 100).tolist() == [True, True, False, True,
                                                                   True]
    assert not refinement.choose(change, cost, 1.0, 100).any()


def _glossy(m):
    """``m`` with its plane (object 0) a glossy Phong surface."""
    g = scene_mesh([(m.positions, m.faces, (0.5, 0.5, 0.5), False)])
    g.object_id = m.object_id
    g.glossy = np.asarray(m.object_id) == 0
    g.specular = np.where(g.glossy[:, None], 0.4, 0.0).repeat(3, axis=1).astype(np.float32)
    g.exponent = np.where(g.glossy, 8.0, 0.0).astype(np.float32)
    return g


@pytest.mark.parametrize("mode", ["shadowed", "interreflected"])
def test_glossy_transfer_refines_around_the_shadow_and_keeps_old_matrices(
        plane_and_occluder, mode):
    m = _glossy(plane_and_occluder)
    V = m.positions.shape[0]
    st = _settings(mode, n=600, tol=0.05)
    r = refinement.refine(m, st, threads=2)
    T = r.result.coeffs
    kind = registry.get(r.result.kind)
    assert kind.name == ("glossy" if mode == "shadowed" else "glossy_channel")
    assert r.vertices_after > V and kind.check(T) == (r.vertices_after, 9)
    dist = np.linalg.norm((r.mesh.positions[V:] - FOOT)[:, [0, 2]], axis=1)
    assert np.median(dist) < 2 * HEIGHT  # the new vertices are around the shadow
    # the first pass's matrices are kept bit for bit; every new glossy vertex has one
    first = compute(m, st, threads=2).coeffs
    G0 = first.matrix.shape[0]
    assert T.matrix[:G0].tobytes() == first.matrix.tobytes()
    assert np.array_equal(T.rows >= 0, r.mesh.glossy)
    np.testing.assert_allclose(T.normals, r.mesh.normals[r.mesh.glossy], atol=1e-6)
    if mode == "shadowed":  # new rows agree with a full computation on the refined mesh
        full = compute(r.mesh, st, threads=2).coeffs
        np.testing.assert_allclose(T.matrix, full.matrix, atol=0.05)


def test_split_edges_carries_the_material_of_glossy_vertices():
    from prt.geometry import refine as surgery

    gv, gf = meshmod.ground_plane([0.0, 0.0, 0.0], [1.0, 1.0], 2)
    m = scene_mesh([(gv, gf, (0.5, 0.5, 0.5), False)])
    m.glossy = np.ones(len(gv), bool)
    m.specular = np.linspace(0, 1, 3 * len(gv)).reshape(-1, 3).astype(np.float32)
    m.exponent = np.full(len(gv), 40.0, np.float32)
    edges, _, _ = surgery.mesh_edges(m.positions, m.faces)
    r, parents = surgery.split_edges(m, np.ones(len(edges), bool))
    assert r.glossy.all() and np.all(r.exponent == 40.0)
    np.testing.assert_allclose(r.specular[len(gv):], m.specular[parents].mean(axis=1),
                               rtol=1e-6)
