"""Compressed symmetric glossy matrices stored as their upper triangles, per-channel
glossy matrices with one basis shared by the channels
(``share_channels``: a row of C*C floats per channel), and float16 cluster means and
components (``basis="float16"``, file layout 3 and later): shading compressed equals shading the
reconstruction, each cluster's error is the SVD tail of its stored rows (Eckart-Young),
one cluster per row is exact, files round-trip, and layout-2 files still load."""

import numpy as np
import pytest
from support import unit_sphere
from support.cpca import CAM, assert_glossy_shades_as_reconstruction, glossy, light, sample

from prt.compress.transfer import compress, compress_data
from prt.errors import ParamError, PrtError
from prt.io import transferfile
from prt.kinds import registry
from prt.kinds.cpca import full_matrices, symmetric_rows
from prt.kinds.cpca_rows import LAYOUT
from prt.render.renderer import Renderer
from prt.shading.shade import shade


def coloured_glossy(P, order, rng, every=2):
    """Per-channel matrices whose channels differ by more than a scale (as interreflected
    ones do: the bounced light is coloured)."""
    T = glossy(P, order, 3, rng, every)
    G, C = T.matrix.shape[:2]
    T.matrix = (T.matrix + 0.05 * rng.normal(size=(G, C, C, 3))).astype(np.float32)
    return T


def rows_of(T):
    """(3 G, C*C) float64: the rows (g, c) a shared-channel fit sees."""
    M = np.asarray(T.matrix, np.float64)
    return M.transpose(0, 3, 1, 2).reshape(-1, M.shape[1] * M.shape[2])


@pytest.mark.parametrize("basis", ["float32", "float16"])
def test_shared_channels_shade_as_their_reconstruction(basis, rng):
    P, F = unit_sphere(2)
    T = coloured_glossy(P, 3, rng)
    G, C = T.matrix.shape[:2]
    c = compress(T, "glossy_channel", 6, 4, seed=3, basis=basis, share_channels=True)
    m = c.matrix
    assert c.rows_per_vertex == 3 and m.means.shape == (6, C * C)
    assert m.cluster.shape == (3 * G,) and m.means.dtype == m.bases.dtype == basis
    # every stored array counted: means, bases, ranks, cluster indices (uint8: K = 6),
    # weights
    item = np.dtype(basis).itemsize
    assert m.nbytes == 6 * 5 * C * C * item + 6 * 4 + 3 * G * 1 + 3 * G * 4 * 4
    rec = registry.get(c.kind).decompress(c)
    # the unpack: row 3 g + c is channel c of matrix g
    np.testing.assert_array_equal(rec.matrix.transpose(0, 3, 1, 2).reshape(3 * G, -1),
                                  m.reconstruct())
    assert m.error == pytest.approx(float(((rows_of(T) - m.reconstruct()) ** 2).sum()),
                                    rel=1e-4)
    assert 0 < m.relative_error < 0.2
    assert_glossy_shades_as_reconstruction(c, P, F, light(3, rng), np.full((len(P), 3), 0.3))


def test_each_cluster_error_is_the_svd_tail_of_its_stored_rows(rng):
    P, _ = unit_sphere(2)
    T = coloured_glossy(P, 3, rng)
    X = rows_of(T)
    N = 3
    m = compress(T, "glossy_channel", 4, N, seed=1, share_channels=True,
                 metric="transfer").matrix
    R = m.reconstruct().astype(np.float64)
    for k in range(m.clusters):
        at = m.cluster == k
        Y = X[at] - X[at].mean(axis=0)
        s = np.linalg.svd(Y, compute_uv=False)
        B = m.bases[k].astype(np.float64)
        np.testing.assert_allclose(B @ B.T, np.eye(N), atol=1e-6)
        assert ((X[at] - R[at]) ** 2).sum() == pytest.approx((s[N:] ** 2).sum(), rel=1e-4)


def test_one_cluster_per_row_is_exact(rng):
    P, F = unit_sphere(1)
    T = coloured_glossy(P, 3, rng, every=4)  # 3 G = 33 rows, at most V = 42 clusters
    exact = compress(T, "glossy_channel", 3 * T.matrix.shape[0], 0, share_channels=True)
    assert exact.matrix.relative_error < 1e-6
    exact.vector = compress(T, "glossy_channel", 4, 27).vector  # all its components
    L, albedo = light(3, rng), np.full((len(P), 3), 0.3)
    want = Renderer(CAM, P, F, T, albedo, normals=P).frame(L)
    assert want.max() > 0.1
    np.testing.assert_allclose(Renderer(CAM, P, F, exact, albedo, normals=P).frame(L),
                               want, rtol=1e-5, atol=1e-6)


def test_layout_3_round_trips_and_layout_2_files_load(tmp_path, rng):
    P, F = unit_sphere(1)
    data = sample(coloured_glossy(P, 3, rng), "interreflected", 3, P, F, "glossy_channel")
    L = light(3, rng)
    view = P / np.linalg.norm(P, axis=1, keepdims=True)
    for options in ({"share_channels": True, "basis": "float16"}, {}):
        c = compress_data(data, 3, 2, weights="float16", **options)
        transferfile.save(tmp_path / "c.npz", c)
        r = transferfile.load(tmp_path / "c.npz")
        tk = registry.get(r.kind)
        members = tk.to_members(r.coeffs)
        assert int(members["cpca_layout"]) == LAYOUT == 4
        assert members["cpca_cluster"].dtype == np.uint8  # K = 3: the narrowest type
        for name, a in tk.to_members(c.coeffs).items():
            assert np.array_equal(a, members[name]), name
        np.testing.assert_array_equal(shade(r.coeffs, L, r.albedo, kind=r.kind, view=view),
                                      shade(c.coeffs, L, r.albedo, kind=c.kind, view=view))
    # the files earlier prt wrote (layout 2: float32 means and bases, a row per glossy
    # vertex; layouts 2 and 3: int32 cluster indices) load alike
    with np.load(tmp_path / "c.npz") as z:
        members = dict(z)
    for layout in (2, 3):
        for prefix in ("cpca_", "cpca_vector_"):
            members[prefix + "layout"] = np.int64(layout)
            members[prefix + "cluster"] = members[prefix + "cluster"].astype(np.int32)
        np.savez(tmp_path / "old.npz", **members)
        old = transferfile.load(tmp_path / "old.npz")
        assert old.coeffs.vector.cluster.dtype == np.int32
        np.testing.assert_array_equal(
            shade(old.coeffs, L, old.albedo, kind=old.kind, view=view),
            shade(c.coeffs, L, old.albedo, kind=c.kind, view=view))
    # layout 2 never had float16 means, layout 4 has no int32 clusters, and no layout
    # after 4 is known
    half = compress_data(data, 3, 2, basis="float16")
    transferfile.save(tmp_path / "h.npz", half)
    with np.load(tmp_path / "h.npz") as z:
        members = dict(z)
    wide = members["cpca_cluster"].astype(np.int32)
    for layout, cluster, match in ((2, wide, "disagree"), (4, wide, "disagree"),
                                   (5, members["cpca_cluster"], "layout version 5")):
        members["cpca_layout"] = np.int64(layout)
        members["cpca_cluster"] = cluster
        np.savez(tmp_path / "bad.npz", **members)
        with pytest.raises(PrtError, match=match) as e:
            transferfile.load(tmp_path / "bad.npz")
        assert "\n" not in str(e.value)


def test_bad_options_are_one_line_errors(rng):
    P, _ = unit_sphere(1)
    shared = glossy(P, 3, 1, rng)
    with pytest.raises(ParamError, match="share_channels.*glossy_channel"):
        compress(shared, "glossy", 2, 1, share_channels=True)
    with pytest.raises(ParamError, match="basis must be one of float32, float16"):
        compress(shared, "glossy", 2, 1, basis="float64")


def symmetric_glossy(P, order, rng):
    """Shared matrices that are exactly symmetric, as shadowed ones are."""
    T = glossy(P, order, 1, rng)
    T.matrix = (0.5 * (T.matrix + T.matrix.transpose(0, 2, 1))).astype(np.float32)
    assert np.array_equal(T.matrix, T.matrix.transpose(0, 2, 1))
    return T


def test_symmetric_storage_unpacks_exactly_and_is_an_isometry(rng):
    M = symmetric_glossy(unit_sphere(1)[0], 3, rng).matrix
    R = symmetric_rows(M)
    assert R.shape == (M.shape[0], 9 * 10 // 2)
    back = full_matrices(R)
    assert np.array_equal(back, back.transpose(0, 2, 1))
    np.testing.assert_allclose(back, M, rtol=2 ** -23, atol=1e-7)  # float32 rounding
    # the row norm is the Frobenius norm: a fit of the rows minimises the matrix error
    np.testing.assert_allclose((R ** 2).sum(axis=1),
                               (M.astype(np.float64) ** 2).sum(axis=(1, 2)), rtol=1e-12)


def test_symmetric_matrices_are_fitted_as_upper_triangles(tmp_path, rng):
    P, F = unit_sphere(2)
    T = symmetric_glossy(P, 3, rng)
    G, C = T.matrix.shape[:2]
    N = 3
    c = compress(T, "glossy", 5, N, seed=2, metric="transfer")
    m = c.matrix
    assert m.means.shape == (5, C * (C + 1) // 2) and c.rows_per_vertex == 1
    X = symmetric_rows(T.matrix)
    R = m.reconstruct().astype(np.float64)
    for k in range(m.clusters):  # Eckart-Young on the stored rows
        at = m.cluster == k
        s = np.linalg.svd(X[at] - X[at].mean(axis=0), compute_uv=False)
        assert ((X[at] - R[at]) ** 2).sum() == pytest.approx((s[N:] ** 2).sum(), rel=1e-4)
    rec = registry.get(c.kind).decompress(c)
    # the stored error is the full matrices' error
    assert m.error == pytest.approx(
        float(((rec.matrix.astype(np.float64) - T.matrix) ** 2).sum()), rel=1e-4)
    L, albedo = light(3, rng), np.full((len(P), 3), 0.3)
    assert_glossy_shades_as_reconstruction(c, P, F, L, albedo)
    # one cluster per matrix: the uncompressed image
    exact = compress(T, "glossy", G, 9)
    np.testing.assert_allclose(Renderer(CAM, P, F, exact, albedo, normals=P).frame(L),
                               Renderer(CAM, P, F, T, albedo, normals=P).frame(L),
                               rtol=1e-5, atol=1e-6)
    data = sample(T, "shadowed", 3, P, F, "glossy")
    transferfile.save(tmp_path / "s.npz", compress_data(data, 5, N, seed=2, metric="transfer"))
    r = transferfile.load(tmp_path / "s.npz")
    np.testing.assert_array_equal(r.coeffs.matrix.means, m.means)
