"""The radiance metric of CPCA (``prt compress --metric radiance``, the default): the
BRDF's band energies in closed form for a diffuse material, and the fit of glossy
matrices in the metric they define: bases orthonormal in it, each cluster's error in it
the SVD tail of its weighted rows (Eckart-Young), each metric's single-cluster fit the
best in its own norm, vector transfer fitted plainly either way, bad metric refused."""

import math

import numpy as np
import pytest
from support import unit_sphere
from support.cpca import glossy, smooth_transfer

from prt.compress.transfer import MIN_BAND_WEIGHT, compress, radiance_scale
from prt.errors import ParamError
from prt.kinds.cpca import symmetric_rows
from prt.kinds.glossy import brdf_band_energy
from prt.sh import zonal


def test_band_energy_of_a_diffuse_material_is_the_clamped_cosines():
    """b = rho / pi a(n): sum_m a_lm^2 = A_l^2 (2l + 1) / (4 pi) (Funk-Hecke), whatever
    the view, so beta_l = mean_c rho_c^2 / pi^2 A_l^2 / (4 pi)."""
    rho = np.array([[0.2, 0.5, 0.8]])
    beta = brdf_band_energy(rho, np.zeros((1, 3)), np.array([10.0]), 6)
    A = zonal.clamped_cosine(6)
    want = (rho ** 2).mean() / math.pi ** 2 * A ** 2 / (4 * math.pi)
    np.testing.assert_allclose(beta, want, rtol=1e-9, atol=1e-15)
    assert beta[3] == pytest.approx(0.0, abs=1e-15) and beta[5] == pytest.approx(0.0, abs=1e-15)


def test_band_energy_is_the_mean_over_vertices_and_grows_with_the_lobe():
    d, s = np.full((1, 3), 0.2), np.full((1, 3), 0.5)
    sharp = brdf_band_energy(d, s, [64.0], 5)
    broad = brdf_band_energy(d, s, [4.0], 5)
    mixed = brdf_band_energy(np.repeat(d, 3, 0), np.repeat(s, 3, 0), [64.0, 4.0, 4.0], 5)
    np.testing.assert_allclose(mixed, (sharp + 2 * broad) / 3, rtol=1e-12)
    # a sharper lobe keeps more of its energy in the high bands
    assert (sharp / sharp[0])[4] > 2 * (broad / broad[0])[4]
    assert np.array_equal(brdf_band_energy(np.zeros((0, 3)), np.zeros((0, 3)), [], 3),
                          np.zeros(3))


def test_radiance_scale_layouts():
    beta = np.array([4.0, 1.0, 0.0])  # band 2 unreached: the floor weight
    w = np.array([2.0, 1, 1, 1] + [2.0 * MIN_BAND_WEIGHT] * 5)  # sqrt(beta) per coefficient
    C = 9
    rows = radiance_scale(beta, C, "rows").reshape(C, C)  # (i, j): output i's weight
    np.testing.assert_allclose(rows, np.repeat(w[:, None], C, 1))
    ch = radiance_scale(beta, C, "channels").reshape(C, C, 3)
    np.testing.assert_allclose(ch, np.repeat(rows[:, :, None], 3, 2))
    tri = radiance_scale(beta, C, "triangle")
    i, j = np.triu_indices(C)
    np.testing.assert_allclose(tri, np.sqrt((w[i] ** 2 + w[j] ** 2) / 2))
    # the triangle's metric is the full matrix's: sum_ij w_i^2 M_ij^2 for symmetric M
    M = np.random.default_rng(1).normal(size=(C, C))
    M = M + M.T
    assert ((tri * symmetric_rows(M[None])[0]) ** 2).sum() == pytest.approx(
        ((w[:, None] * M) ** 2).sum(), rel=1e-12)


def _cases(rng):
    """(name, transfer, kind, share_channels, layout): shared-channel rows, per-channel
    rows of (i, j, c) and symmetric upper triangles."""
    P, _ = unit_sphere(2)
    T3 = glossy(P, 3, 3, rng)
    T3.matrix = (T3.matrix + 0.05 * rng.normal(size=T3.matrix.shape)).astype(np.float32)
    T1 = glossy(P, 3, 1, rng)
    T1.matrix = (0.5 * (T1.matrix + T1.matrix.transpose(0, 2, 1))).astype(np.float32)
    return [("shared", T3, "glossy_channel", True, "rows"),
            ("channels", T3, "glossy_channel", False, "channels"),
            ("triangle", T1, "glossy", False, "triangle")]


def _rows(T, share, layout):
    M = np.asarray(T.matrix, np.float64)
    if layout == "triangle":
        return symmetric_rows(M)
    if share:
        return M.transpose(0, 3, 1, 2).reshape(-1, M.shape[1] ** 2)
    return M.reshape(M.shape[0], -1)


def _scale(T, albedo, C, layout):
    diffuse = np.asarray(albedo, np.float64)[np.flatnonzero(T.rows >= 0)]
    return radiance_scale(brdf_band_energy(diffuse, T.specular, T.exponent, 3), C, layout)


@pytest.mark.parametrize("case", range(3))
def test_radiance_fit_is_eckart_young_in_its_metric(case, rng):
    """Per cluster: the stored components times the scale are orthonormal, and the
    weighted error of the stored rows is the SVD tail of the weighted centred rows."""
    name, T, kind, share, layout = _cases(rng)[case]
    albedo = np.full((T.rows.size, 3), 0.3)
    N = 3
    m = compress(T, kind, 4, N, seed=1, share_channels=share, albedo=albedo).matrix
    s = _scale(T, albedo, 9, layout)
    assert s.min() < 0.9 * s.max()  # a real weighting
    X = _rows(T, share, layout) * s
    R = m.reconstruct().astype(np.float64) * s
    for k in range(m.clusters):
        at = m.cluster == k
        B = m.bases[k].astype(np.float64) * s
        np.testing.assert_allclose(B @ B.T, np.eye(N), atol=1e-5)
        tail = np.linalg.svd(X[at] - X[at].mean(axis=0), compute_uv=False)[N:]
        assert ((X[at] - R[at]) ** 2).sum() == pytest.approx((tail ** 2).sum(), rel=1e-3)
    # the stored error stays the plain one of the stored rows
    plain = ((_rows(T, share, layout) - m.reconstruct()) ** 2).sum()
    assert m.error == pytest.approx(plain, rel=1e-4)


def _two_factors(T, rng, layout):
    """T's matrices plus two random factors: a strong one on output band 0 (row i = 0)
    and a weaker but wider one on output band 2 (rows 4..8), mirrored for symmetric
    matrices: the plain norm ranks the second first, the radiance norm the first."""
    G, C = T.matrix.shape[:2]
    A, B = np.zeros((C, C)), np.zeros((C, C))
    A[0] = rng.normal(size=C)
    B[4:] = rng.normal(size=(5, C))
    if layout == "triangle":
        A, B = A + A.T, B + B.T
    f = rng.normal(size=(G, 2))
    add = f[:, :1, None] * A + 0.6 * f[:, 1:, None] * B
    T.matrix = (T.matrix + (add if T.matrix.ndim == 3 else add[..., None])).astype(np.float32)
    return T


@pytest.mark.parametrize("case", range(3))
def test_each_metric_is_best_in_its_own_norm(case, rng):
    """One cluster (no clustering: each fit is the exact optimum of its norm), one
    component: the radiance fit has the lower weighted error, the transfer fit the
    lower plain one."""
    name, T, kind, share, layout = _cases(rng)[case]
    T = _two_factors(T, rng, layout)
    albedo = np.full((T.rows.size, 3), 0.3)
    s = _scale(T, albedo, 9, layout)
    X = _rows(T, share, layout)
    err = {}
    for metric in ("radiance", "transfer"):
        m = compress(T, kind, 1, 1, share_channels=share, albedo=albedo,
                     metric=metric).matrix
        d = X - m.reconstruct()
        err[metric] = ((d * s) ** 2).sum(), (d ** 2).sum()
    assert err["radiance"][0] < 0.9 * err["transfer"][0]
    assert err["transfer"][1] < 0.9 * err["radiance"][1]


def test_vector_rows_are_fitted_plainly_and_a_bad_metric_is_refused(rng):
    P, _ = unit_sphere(2)
    T = smooth_transfer(P, 3, 3, rng)
    a, b = (compress(T, "channel", 4, 3, seed=2, metric=m) for m in ("radiance", "transfer"))
    assert np.array_equal(a.bases, b.bases) and np.array_equal(a.weights, b.weights)
    with pytest.raises(ParamError, match="metric"):
        compress(T, "channel", 4, 3, metric="lighting")
