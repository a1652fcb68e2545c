"""The glossy precompute's machinery: the Gaunt identity the matrices rest on, their
symmetry and closed-form limits, determinism over threads, resume, the file round trip
and the order warning."""

import logging
import math
from types import SimpleNamespace

import numpy as np
import pytest
from support import interrupt_after, random_dirs, unit_sphere

from prt.geometry import mesh as meshmod
from prt.geometry import normals as normalmod
from prt.io import transferfile
from prt.settings import TransferSettings
from prt.sh import gaunt
from prt.sh.basis import evaluate
from prt.transfer import compute as transfer


def glossy_mesh(exponent=12.0):
    """A glossy unit sphere resting on a diffuse ground (so it is shadowed from below)."""
    sv, sf = unit_sphere(2)
    sv = sv * 0.5 + [0.0, 0.5, 0.0]
    gv, gf = meshmod.ground_plane([0.0, 0.0, 0.0], [3.0, 3.0], 8)
    P = np.vstack([sv, gv])
    F = np.vstack([sf, gf + len(sv)]).astype(np.int64)
    N = np.vstack([normalmod.vertex_normals(sv, sf), normalmod.vertex_normals(gv, gf)])
    glossy = np.arange(len(P)) < len(sv)
    return SimpleNamespace(
        positions=P, normals=N, faces=F, albedo=np.full((len(P), 3), 0.5, np.float32),
        double_sided=np.zeros(len(F), bool), glossy=glossy,
        specular=np.where(glossy[:, None], [0.4, 0.4, 0.4], 0.0), exponent=np.where(glossy, exponent, 0.0),
        names=["ball", "ground"], object_id=(~glossy).astype(np.int32))


@pytest.mark.parametrize("order", [2, 3, 5])
def test_gaunt_contraction_is_the_pointwise_product(order, rng):
    """sum_k G_ijk V_k equals (1/S) sum_s y_i y_j V for the same samples, whatever V."""
    d = random_dirs(rng, 3000)
    V = (d[:, 1] > 0.2) * (1.0 + d[:, 0])
    Y = evaluate(d, gaunt.product_order(order))
    vis = (4 * math.pi / len(d)) * (V @ Y)
    y = Y[:, :order * order]
    M = (4 * math.pi / len(d)) * (y * V[:, None]).T @ y
    np.testing.assert_allclose(gaunt.contract(vis[None], order)[0], M, atol=1e-12)


def test_gaunt_coefficients_obey_the_selection_rules():
    i, j, k, g = gaunt.gaunt(4)
    band = np.floor(np.sqrt(np.stack([i, j, k]))).astype(int)
    assert np.all((band.sum(axis=0) % 2) == 0)  # parity
    assert np.all(band[2] <= band[0] + band[1]) and np.all(band[2] >= abs(band[0] - band[1]))
    # G_ii0 = 1 / sqrt(4 pi): orthonormality
    diag = (i == j) & (k == 0)
    np.testing.assert_allclose(g[diag], 1 / math.sqrt(4 * math.pi), rtol=1e-12)
    assert diag.sum() == 16


@pytest.mark.parametrize("vt", ["face_limit", "point"])
def test_matrices_are_symmetric_and_bounded_by_the_identity(vt):
    mesh = glossy_mesh()
    res = transfer.compute(mesh, TransferSettings(order=3, mode="shadowed", samples=256,
                                                  vertex_transfer=vt))
    M = res.coeffs.matrix.astype(np.float64)
    assert res.kind == "glossy" and M.shape == (mesh.glossy.sum(), 9, 9)
    np.testing.assert_array_equal(M, np.swapaxes(M, 1, 2))
    eig = np.linalg.eigvalsh(M)
    # M = integral of V y y^T with 0 <= V <= 1 (the face limit's V = free * W too):
    # between 0 and I, up to the sampling error
    assert eig.min() > -0.05 and eig.max() < 1.05
    # the top of the sphere sees the whole sky: M = I exactly (the control variate) for
    # the vertex point; the face limit loses the slivers its own faces hide (M < I)
    top = int(np.argmax(mesh.positions[mesh.glossy, 1]))
    if vt == "point":
        np.testing.assert_allclose(M[top], np.eye(9), atol=1e-6)
    else:
        assert 0.9 < M[top, 0, 0] < 1.0 - 1e-3
    # unshadowed is the identity
    un = transfer.compute(mesh, TransferSettings(order=3, mode="unshadowed"))
    np.testing.assert_array_equal(un.coeffs.matrix, np.broadcast_to(np.eye(9), M.shape))


@pytest.mark.parametrize("mode", ["shadowed", "interreflected"])
def test_threads_and_resume_give_the_same_matrices(mode, tmp_path):
    mesh = glossy_mesh()
    st = TransferSettings(order=3, mode=mode, samples=64, seed=5,
                          **({"bounces": 2} if mode == "interreflected" else {}))
    one = transfer.compute(mesh, st, threads=1, chunk_rays=2048).coeffs
    ck = tmp_path / "ck"
    with pytest.raises(KeyboardInterrupt):
        transfer.compute(mesh, st, threads=2, checkpoint=ck, chunk_rays=2048,
                         progress=interrupt_after(3))
    two = transfer.compute(mesh, st, threads=2, checkpoint=ck, resume=True,
                           chunk_rays=2048).coeffs
    for name in ("vector", "matrix", "rows", "normals", "specular", "exponent"):
        np.testing.assert_array_equal(getattr(one, name), getattr(two, name))
    assert not ck.exists()


def test_glossy_file_round_trip(tmp_path):
    mesh = glossy_mesh()
    st = TransferSettings(order=3, mode="interreflected", samples=32, bounces=1)
    res = transfer.compute(mesh, st)
    data = transferfile.TransferData.from_result(mesh, res, "0" * 64)
    transferfile.save(tmp_path / "g.npz", data)
    back = transferfile.load(tmp_path / "g.npz")
    assert back.kind == "glossy_channel"
    np.testing.assert_array_equal(back.coeffs.matrix, res.coeffs.matrix)
    np.testing.assert_array_equal(back.coeffs.rows, res.coeffs.rows)
    half = transferfile.TransferData.from_result(mesh, res, "0" * 64,
                                                 coeffs=res.coeffs.astype(np.float16))
    transferfile.save(tmp_path / "h.npz", half)
    assert transferfile.load(tmp_path / "h.npz").coeffs.matrix.dtype == np.float16
    # a matrix member of the wrong shape is a corrupt file, one line
    with np.load(tmp_path / "g.npz") as z:
        members = {k: z[k] for k in z.files}
    members["matrix"] = members["matrix"][:, :4]
    np.savez(tmp_path / "bad.npz", **members)
    with pytest.raises(Exception, match=r"bad\.npz: corrupt transfer file.*matrices must be"):
        transferfile.load(tmp_path / "bad.npz")


def test_a_sharp_exponent_warns_with_the_order_that_holds_it(caplog):
    with caplog.at_level(logging.WARNING, logger="prt"):
        transfer.compute(glossy_mesh(exponent=40.0), TransferSettings(order=3,
                                                                      mode="unshadowed"))
    msg = " ".join(r.getMessage() for r in caplog.records)
    assert "exponent 40 (ball) is too sharp for order 3" in msg and "order 14 keeps 99%" in msg
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="prt"):
        transfer.compute(glossy_mesh(exponent=1.0), TransferSettings(order=3,
                                                                     mode="unshadowed"))
    assert not caplog.records


@pytest.mark.parametrize(("member", "damage"), [
    ("vis", lambda a: np.where(np.arange(a.size).reshape(a.shape) == 3, np.nan, a)),
    ("hface", lambda a: a + 10 ** 6),
    ("hptr", lambda a: a[::-1].copy()),
    ("hdir", lambda a: a[:-1]),
])
def test_a_damaged_glossy_chunk_is_recomputed(member, damage, tmp_path):
    mesh = glossy_mesh()
    st = TransferSettings(order=3, mode="interreflected", samples=32, seed=2, bounces=1)
    want = transfer.compute(mesh, st, chunk_rays=2048).coeffs
    ck = tmp_path / "ck"
    with pytest.raises(KeyboardInterrupt):
        transfer.compute(mesh, st, checkpoint=ck, chunk_rays=2048,
                         progress=interrupt_after(4))
    hurt = 0
    for f in sorted(ck.glob("chunk_*.npz")):
        with np.load(f) as z:
            members = {k: z[k] for k in z.files}
        if member in members and members[member].size > 1:
            members[member] = damage(members[member])
            np.savez(f, **members)
            hurt += 1
    assert hurt
    got = transfer.compute(mesh, st, checkpoint=ck, resume=True, chunk_rays=2048).coeffs
    np.testing.assert_array_equal(got.matrix, want.matrix)
    np.testing.assert_array_equal(got.vector, want.vector)
