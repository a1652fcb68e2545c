"""Zonal kernels (prt.sh.zonal): Funk–Hecke eigenvalues against closed forms and independent quadrature."""

import math

import numpy as np
import pytest
from support import gauss_sphere, random_dirs

from prt import sh
from prt.errors import PrtError
from prt.sh import zonal


def _quad_eigen(g, l, lo=-1.0, hi=1.0):
    integrate = pytest.importorskip("scipy.integrate")
    special = pytest.importorskip("scipy.special")
    val, _ = integrate.quad(lambda t: g(t) * special.eval_legendre(l, t), lo, hi,
                            epsabs=1e-14, epsrel=1e-13, limit=200)
    return 2 * math.pi * val


def test_clamped_cosine_closed_form():
    A = zonal.clamped_cosine(9)
    np.testing.assert_allclose(A[:3], [math.pi, 2 * math.pi / 3, math.pi / 4], rtol=1e-15)
    assert A[3] == A[5] == A[7] == 0.0
    np.testing.assert_allclose(A[4], -math.pi / 24, rtol=1e-15)
    for l in range(9):
        np.testing.assert_allclose(A[l], _quad_eigen(lambda t: t, l, 0.0, 1.0), atol=1e-12)


def test_disc_matches_quadrature_and_solid_angle():
    a = 0.2
    lam = zonal.disc(12, a)
    assert abs(lam[0] - 2 * math.pi * (1 - math.cos(a))) < 1e-15
    for l in range(12):
        np.testing.assert_allclose(lam[l], _quad_eigen(lambda t: 1.0, l, math.cos(a), 1.0),
                                   atol=1e-12)
    with pytest.raises(PrtError):
        zonal.disc(3, 0.0)


def test_directional_is_the_zonal_function(rng):
    """Sum_lm lam_l y_lm(d) y_lm(w) reproduces a band-limited g(w . d)."""
    n = 6

    def g(t):  # degree 5 polynomial: bands 0..5 exactly
        return 1.0 + t + 3.0 * t**2 - t**5

    lam = zonal.eigenvalues(g, n)
    d = random_dirs(rng, 1)[0]
    w = random_dirs(rng, 100)
    c = zonal.directional(lam, d)
    np.testing.assert_allclose(sh.evaluate(w, n) @ c, g(w @ d), atol=1e-12)
    # and a direct projection by exact quadrature gives the same coefficients
    q, wq = gauss_sphere(n + 3, 2 * n + 6)
    proj = sh.evaluate(q, n).T @ (wq * g(q @ d))
    np.testing.assert_allclose(c, proj, atol=1e-12)
    assert zonal.directional(lam, np.stack([d, d])).shape == (2, n * n)
