"""prt.geometry.sampling: warp triplets (round trips, pdf normalisation, chi-square
against the pdf), the Fibonacci lattice's stratification, frames, and the per-vertex
sets' determinism and decorrelation."""

import math

import numpy as np
import pytest
from support import gauss_sphere
from support.chisquare import cell_probabilities, chi_square, zphi_histogram

from prt.errors import PrtError
from prt.geometry import sampling

WARPS = [
    (sampling.square_to_uniform_sphere, sampling.uniform_sphere_to_square,
     sampling.uniform_sphere_pdf, -1.0),
    (sampling.square_to_uniform_hemisphere, sampling.uniform_hemisphere_to_square,
     sampling.uniform_hemisphere_pdf, 0.0),
    (sampling.square_to_cosine_hemisphere, sampling.cosine_hemisphere_to_square,
     sampling.cosine_hemisphere_pdf, 0.0),
]
IDS = ["uniform_sphere", "uniform_hemisphere", "cosine_hemisphere"]


@pytest.mark.parametrize(("fwd", "inv", "pdf", "zmin"), WARPS, ids=IDS)
def test_round_trip_and_unit_length(fwd, inv, pdf, zmin, rng):
    # keep away from the poles / seam where u2 is undefined or wraps
    u = 0.001 + 0.998 * rng.random((2000, 2))
    d = fwd(u)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-14)
    assert np.all(d[:, 2] >= zmin)
    # the inverse loses ~sqrt(eps) near z = 1 for u1 ~ 1 - z^2; 1e-9 is ample
    np.testing.assert_allclose(inv(d), u, atol=1e-9)


@pytest.mark.parametrize(("fwd", "inv", "pdf", "zmin"), WARPS, ids=IDS)
def test_pdf_integrates_to_one(fwd, inv, pdf, zmin):
    d, w = gauss_sphere(64, 128)
    # the hemisphere pdfs have a kink at z = 0, so the Gauss rule is not exact there;
    # 64 nodes in cos(theta) leave an error ~1e-3 at the discontinuity
    assert abs(np.sum(pdf(d) * w) - 1.0) < 2e-3


@pytest.mark.parametrize(("fwd", "inv", "pdf", "zmin"), WARPS, ids=IDS)
def test_chi_square_against_the_pdf(fwd, inv, pdf, zmin, rng):
    """Mitsuba-style chi-square test: iid samples, an odd-sized (z, phi) histogram,
    expected counts from the exact cell integrals of the pdf, cells with small
    expectation pooled; reject at the 1% level (Bonferroni over the 3 warps)."""
    name = IDS[[w[0] for w in WARPS].index(fwd)]
    n = 200_000
    d = fwd(rng.random((n, 2)))
    n_z, n_phi = 13, 25
    z_edges = np.linspace(zmin, 1.0, n_z + 1)
    hist = zphi_histogram(d, z_edges, n_phi)
    expected = n * cell_probabilities(name, z_edges, n_phi)
    np.testing.assert_allclose(expected.sum(), n, rtol=1e-12)
    chi2, dof, p = chi_square(hist, expected, pool_below=5)
    assert p > 0.01 / 3, f"chi2 = {chi2:.1f} for {dof} dof, p = {p:.2g}"


def test_chi_square_detects_a_wrong_pdf(rng):
    """The test above can fail: uniform-hemisphere samples judged against the cosine
    pdf are rejected with overwhelming confidence."""
    n = 200_000
    d = sampling.square_to_uniform_hemisphere(rng.random((n, 2)))
    z_edges = np.linspace(0.0, 1.0, 14)
    hist, _ = np.histogram(d[:, 2], bins=z_edges)
    expected = n * cell_probabilities("cosine", z_edges, 1)[:, 0]
    assert chi_square(hist, expected)[2] < 1e-10


def test_fibonacci_lattice_is_stratified():
    for n, shift in [(1, (0, 0)), (64, (0.0, 0.0)), (257, (0.3, 0.71))]:
        u = sampling.fibonacci_lattice(n, shift)
        assert u.shape == (n, 2) and np.all((u >= 0) & (u < 1))
        # exactly one point in each of the n strata of u1, whatever the shift
        counts = np.bincount(np.floor(u[:, 0] * n).astype(int), minlength=n)
        assert np.all(counts == 1)
        # and in each of the n strata of u2 at most 3 (three-distance theorem: the
        # gaps of {k / phi} take at most three values, the largest < 2.62 / n)
        counts2 = np.bincount(np.floor(u[:, 1] * n).astype(int), minlength=n)
        assert counts2.max() <= 3


def test_spherical_fibonacci_integrates_low_degree_polynomials():
    # a nearly uniform set: the mean of z^2 is 1/3 up to O(1/n)
    d = sampling.spherical_fibonacci(4096)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-14)
    assert abs(np.mean(d[:, 2] ** 2) - 1 / 3) < 1e-3
    assert np.all(np.abs(d.mean(axis=0)) < 1e-3)


@pytest.mark.parametrize("n", [[0, 0, 1], [0, 0, -1], [1, 0, 0], [0.6, 0.0, -0.8],
                               [0.0, 1.0, 0.0], [0.36, 0.48, 0.8]])
def test_frame_is_a_rotation_taking_z_to_the_normal(n):
    for alpha in (0.0, 1.3):
        R = sampling.frame_from_normal(n, alpha)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-14)
        assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-14)
        np.testing.assert_allclose(R[:, 2], n, atol=1e-15)
    # alpha turns the tangent about n by alpha
    R0, R1 = sampling.frame_from_normal(n, 0.0), sampling.frame_from_normal(n, 1.3)
    assert float(R0[:, 0] @ R1[:, 0]) == pytest.approx(math.cos(1.3), abs=1e-14)


def test_frame_kernel_matches_python():
    R1, R2 = np.empty((3, 3)), np.empty((3, 3))
    sampling.frame_into(0.36, 0.48, 0.8, 0.7, R1)
    sampling.frame_into.py_func(0.36, 0.48, 0.8, 0.7, R2)
    np.testing.assert_allclose(R1, R2, rtol=0, atol=1e-15)


def test_vertex_random_is_counter_based_and_uniform():
    out = np.empty(4)
    sampling.vertex_random_into(7, 123, out)
    again = np.empty(4)
    sampling.vertex_random_into.py_func(7, 123, again)
    assert np.array_equal(out, again)
    vals = np.empty((20000, 2))
    for v in range(vals.shape[0]):
        sampling.vertex_random_into(7, v, vals[v])
    assert np.all((vals >= 0) & (vals < 1))
    # mean of n uniforms: sd 1 / sqrt(12 n) = 0.002; 5 sd
    assert np.all(np.abs(vals.mean(axis=0) - 0.5) < 0.01)
    # the two streams and neighbouring vertices are uncorrelated (sd of r ~ 1/sqrt(n))
    assert abs(np.corrcoef(vals[:, 0], vals[:, 1])[0, 1]) < 0.035
    assert abs(np.corrcoef(vals[:-1, 0], vals[1:, 0])[0, 1]) < 0.035


def test_vertex_directions_are_cosine_distributed_per_vertex_and_decorrelated():
    n = np.array([0.0, 1.0, 0.0])
    d0 = sampling.vertex_directions(n, 0, 64, seed=3)
    assert d0.shape == (64, 3)
    np.testing.assert_allclose(np.linalg.norm(d0, axis=1), 1.0, atol=1e-14)
    assert np.all(d0 @ n > 0)
    # deterministic
    assert np.array_equal(d0, sampling.vertex_directions(n, 0, 64, seed=3))
    # decorrelated: another vertex or another seed gets another set
    d1 = sampling.vertex_directions(n, 1, 64, seed=3)
    d2 = sampling.vertex_directions(n, 0, 64, seed=4)
    assert np.min(np.linalg.norm(d0[:, None] - d1[None], axis=2)) > 1e-6 or \
        not np.allclose(np.sort(d0, axis=0), np.sort(d1, axis=0))
    assert not np.allclose(d0, d2)
    # each set is stratified in projected solid angle: u1 = 1 - (n . w)^2 has one
    # point per stratum
    u1 = 1.0 - (d0 @ n) ** 2
    assert np.all(np.bincount(np.floor(u1 * 64).astype(int), minlength=64) == 1)


def test_pooled_vertex_sets_pass_chi_square():
    """Pooled over many vertices (each rotated by its own angle and using its own base
    lattice), the local-frame directions follow the cosine pdf."""
    S, V = 32, 2000
    n = np.array([0.0, 0.0, 1.0])
    d = np.concatenate([sampling.vertex_directions(n, v, S, seed=11) for v in range(V)])
    n_z, n_phi = 9, 15
    z_edges = np.linspace(0.0, 1.0, n_z + 1)
    hist = zphi_histogram(d, z_edges, n_phi)
    expected = d.shape[0] * cell_probabilities("cosine", z_edges, n_phi)
    # stratification makes the z marginal exact, so the statistic is, if anything, small
    assert chi_square(hist, expected)[2] > 0.001


def test_bad_input():
    with pytest.raises(PrtError, match="shape"):
        sampling.square_to_uniform_sphere(np.zeros((3, 3)))
    with pytest.raises(PrtError, match="NaN"):
        sampling.cosine_hemisphere_pdf(np.full((1, 3), np.nan))
    with pytest.raises(PrtError, match="positive integer"):
        sampling.fibonacci_lattice(0)
    with pytest.raises(PrtError, match="samples"):
        sampling.base_sets(-4, 2)
    with pytest.raises(PrtError, match="seed"):
        sampling.vertex_directions([0, 0, 1], 0, 8, seed=-1)
    with pytest.raises(PrtError, match="normal"):
        sampling.frame_from_normal([0, 0, 2])
