"""The CPCA fit (prt.compress.cpca): the error never rises and is the one stored, bases
are orthonormal, each cluster's error is its discarded eigenvalues (Eckart-Young, against
numpy.linalg.svd), planted affine subspaces are found exactly, determinism, bad input."""

import numpy as np
import pytest

from prt.compress import cpca
from prt.errors import PrtError


def planted(rng, K=4, N=2, D=12, per=40, noise=0.0, spread=20.0):
    """K clusters (well separated at the default ``spread``), each in its own
    N-dimensional affine subspace."""
    rows = []
    for _ in range(K):
        centre = spread * rng.normal(size=D)
        basis = np.linalg.qr(rng.normal(size=(D, N)))[0].T
        rows.append(centre + rng.normal(size=(per, N)) @ basis
                    + noise * rng.normal(size=(per, D)))
    X = np.concatenate(rows)
    return X[rng.permutation(len(X))]


def reconstruction(f):
    return f.means[f.cluster] + np.einsum("vn,vnd->vd", f.weights, f.bases[f.cluster])


def test_error_never_rises_and_is_the_reconstruction_error(rng):
    X = planted(rng, K=6, N=3, D=16, per=30, noise=0.5, spread=1.0)
    f = cpca.fit(X, 5, 2, seed=3, rtol=0.0, max_iterations=40)
    h = np.array(f.history)
    assert len(h) >= 5  # it really iterates
    assert np.all(np.diff(h) <= 1e-12 * h[0])
    assert h[-1] < 0.95 * h[0]  # and the iteration pays
    assert f.error == pytest.approx(((X - reconstruction(f)) ** 2).sum(), rel=1e-10)
    assert h[-1] == pytest.approx(f.error, rel=1e-9)


def test_bases_are_orthonormal_and_each_cluster_keeps_its_leading_components(rng):
    X = planted(rng, K=3, N=4, D=10, per=25, noise=0.5)
    f = cpca.fit(X, 3, 3, seed=1)
    total = 0.0
    for k in range(3):
        B = f.bases[k]
        np.testing.assert_allclose(B @ B.T, np.eye(3), atol=1e-12)
        rows = X[f.cluster == k]
        s = np.linalg.svd(rows - rows.mean(axis=0), compute_uv=False)
        err = ((rows - reconstruction(f)[f.cluster == k]) ** 2).sum()
        # Eckart-Young: the best rank-3 affine fit discards the other eigenvalues
        assert err == pytest.approx((s[3:] ** 2).sum(), rel=1e-9)
        np.testing.assert_allclose(f.means[k], rows.mean(axis=0), atol=1e-12)
        total += err
    assert f.error == pytest.approx(total, rel=1e-10)


def test_one_cluster_is_pca(rng):
    X = rng.normal(size=(50, 8)) * np.arange(1, 9)
    f = cpca.fit(X, 1, 5)
    s = np.linalg.svd(X - X.mean(axis=0), compute_uv=False)
    assert f.error == pytest.approx((s[5:] ** 2).sum(), rel=1e-10)
    assert cpca.fit(X, 1, 8).error < 1e-24 * (X ** 2).sum()  # N = D: lossless


def test_planted_subspaces_are_found_exactly(rng):
    X = planted(rng, K=5, N=2, D=9, per=30)
    f = cpca.fit(X, 5, 2, seed=0)
    assert f.error < 1e-24 * (X ** 2).sum()
    assert sorted(np.bincount(f.cluster)) == [30] * 5


def test_same_seed_same_fit_and_empty_clusters_are_refilled(rng):
    X = planted(rng, K=3, N=2, D=6, per=20, noise=0.3)
    a, b = cpca.fit(X, 4, 1, seed=7), cpca.fit(X, 4, 1, seed=7)
    for name in ("means", "bases", "cluster", "weights"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert a.error == b.error
    # duplicated rows: every cluster still gets rows, and the error is 0 with K = V
    dup = np.repeat(X[:3], 4, axis=0)
    f = cpca.fit(dup, 12, 0)
    assert np.bincount(f.cluster, minlength=12).min() >= 1
    assert f.error < 1e-20


@pytest.mark.parametrize("K, N, match", [(0, 1, "clusters must be an integer >= 1"),
                                         (11, 1, "clusters must be at most the 10"),
                                         (2, 5, r"components must be an integer in \[0, 4\]"),
                                         (2, -1, r"components must be an integer in \[0, 4\]"),
                                         (2.5, 1, "clusters must be an integer")])
def test_bad_parameters_are_one_line_errors(K, N, match, rng):
    with pytest.raises(PrtError, match=match) as e:
        cpca.fit(rng.normal(size=(10, 4)), K, N)
    assert "\n" not in str(e.value)


def test_nan_rows_are_refused(rng):
    X = rng.normal(size=(10, 4))
    X[3, 2] = np.nan
    with pytest.raises(PrtError, match="NaN or Inf"):
        cpca.fit(X, 2, 1)
