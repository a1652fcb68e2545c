"""The SH basis (prt.sh.basis, prt.sh.layout) is proven, not assumed: orthonormality,
Laplace–Beltrami eigenvalues, harmonic polynomials, sign pins, independent
implementations, addition theorem."""

import math

import numpy as np
import pytest
from support import gauss_sphere, random_dirs
from support.sh_oracle import real_sh, real_sh_all

from prt import sh
from prt.errors import PrtError
from prt.sh import basis, layout

EPS = np.finfo(np.float64).eps

# The nine band 0-2 polynomials of CONVENTIONS.md (Ramamoorthi & Hanrahan 2001, three.js),
# with their constants rounded to 6 decimals as published.
def _published_bands_0_2(d):
    x, y, z = d.T
    return np.stack([
        0.282095 + 0 * x, 0.488603 * y, 0.488603 * z, 0.488603 * x,
        1.092548 * x * y, 1.092548 * y * z, 0.315392 * (3 * z * z - 1),
        1.092548 * x * z, 0.546274 * (x * x - y * y)], axis=1)


# Rounding to 6 decimals moves each constant by <= 5e-7; the polynomials they multiply
# are bounded by 2 on the sphere (3z^2 - 1), so 1e-6 is the published precision.
PUBLISHED_TOL = 1e-6


def test_oracle_matches_published_constants(rng):
    """Test the test oracle first: the independent formula reproduces CONVENTIONS.md."""
    d = random_dirs(rng, 500)
    np.testing.assert_allclose(real_sh_all(3, d), _published_bands_0_2(d), atol=PUBLISHED_TOL)


def test_signs_pinned_to_published_polynomials(rng):
    d = random_dirs(rng, 500)
    np.testing.assert_allclose(sh.evaluate(d, 3), _published_bands_0_2(d), atol=PUBLISHED_TOL)
    # and at the axes, where a flipped sign is unmistakable
    Y = sh.evaluate(np.eye(3), 2)
    c1 = math.sqrt(3.0 / (4.0 * math.pi))
    np.testing.assert_allclose(Y[:, 1:], [[0, 0, c1], [c1, 0, 0], [0, c1, 0]], atol=1e-15)


def test_matches_independent_formula(rng, sh_order):
    d = random_dirs(rng, 300)
    ref = real_sh_all(sh_order, d)
    got = sh.evaluate(d, sh_order)
    # the explicit-sum oracle loses ~l! digits of cancellation; the scale of band l is
    # sqrt((2l+1)/4pi), so compare per band with a tolerance growing like (2l+1)^2 eps
    l, _ = layout.lm(sh_order)
    tol = 1e3 * (2 * l + 1) ** 2 * EPS * np.maximum(1.0, np.abs(ref).max(axis=0))
    err = np.abs(got - ref).max(axis=0)
    assert np.all(err <= np.maximum(tol, 1e-11)), err.max()


def test_matches_scipy_below_l10(rng):
    special = pytest.importorskip("scipy.special")
    d = random_dirs(rng, 200)
    theta = np.arccos(np.clip(d[:, 2], -1, 1))
    phi = np.arctan2(d[:, 1], d[:, 0])
    got = sh.evaluate(d, 10)
    for l in range(10):
        for m in range(-l, l + 1):
            Yc = special.sph_harm_y(l, abs(m), theta, phi)  # complex, with (-1)^m
            cs = (-1.0) ** abs(m)  # undo the Condon-Shortley phase
            if m > 0:
                ref = math.sqrt(2) * cs * Yc.real
            elif m < 0:
                ref = math.sqrt(2) * cs * Yc.imag
            else:
                ref = Yc.real
            np.testing.assert_allclose(got[:, layout.index(l, m)], ref, atol=1e-13, rtol=0,
                                       err_msg=f"l={l} m={m}")


def test_orthonormal_under_exact_quadrature(sh_order):
    n = sh_order
    d, w = gauss_sphere(n + 1, 2 * n + 1)  # exact for the degree 2(n-1) products
    assert abs(w.sum() - 4 * math.pi) < 1e-13
    Y = sh.evaluate(d, n)
    G = (Y * w[:, None]).T @ Y
    assert np.abs(G - np.eye(n * n)).max() < 1e-12


def test_order_30_stable_and_orthonormal():
    n = 30
    d, w = gauss_sphere(n + 1, 2 * n + 1)
    # include the poles and the equator, where sin^m theta under/overflows if done naively
    Y = sh.evaluate(d, n)
    assert np.all(np.isfinite(Y))
    G = (Y * w[:, None]).T @ Y
    assert np.abs(G - np.eye(n * n)).max() < 1e-11
    poles = sh.evaluate(np.array([[0.0, 0, 1], [0, 0, -1]]), n)
    l, m = layout.lm(n)
    # at the poles only m = 0 survives, with value sqrt((2l+1)/4pi) (+-1)^l
    expect = np.where(m == 0, np.sqrt((2 * l + 1) / (4 * math.pi)), 0.0)
    np.testing.assert_allclose(poles[0], expect, atol=1e-13)
    np.testing.assert_allclose(poles[1], expect * (-1.0) ** l, atol=1e-13)


def test_addition_theorem(rng):
    a, b = random_dirs(rng, 50), random_dirs(rng, 50)
    n = 14
    Ya, Yb = sh.evaluate(a, n), sh.evaluate(b, n)
    t = np.sum(a * b, axis=1)
    for l in range(n):
        s = slice(l * l, (l + 1) ** 2)
        lhs = np.sum(Ya[:, s] * Yb[:, s], axis=1)
        c = np.zeros(l + 1)
        c[l] = 1
        rhs = (2 * l + 1) / (4 * math.pi) * np.polynomial.legendre.legval(t, c)
        np.testing.assert_allclose(lhs, rhs, atol=1e-13 * (2 * l + 1))


# Central-difference weights for the 2nd and 1st derivative, 8th order accurate.
D2 = np.array([-1 / 560, 8 / 315, -1 / 5, 8 / 5, -205 / 72, 8 / 5, -1 / 5, 8 / 315, -1 / 560])
D1 = np.array([1 / 280, -4 / 105, 1 / 5, -4 / 5, 0, 4 / 5, -1 / 5, 4 / 105, -1 / 280])
OFFS = np.arange(-4, 5)


def _sph(theta, phi):
    st = np.sin(theta)
    return np.stack([st * np.cos(phi), st * np.sin(phi), np.cos(theta)], axis=-1)


def test_laplace_beltrami_eigenvalues(rng):
    """Lambda y = (1/sin t) d_t(sin t d_t y) + (1/sin^2 t) d_pp y = -l(l+1) y."""
    n = 13  # l up to 12
    k = 60
    theta = rng.uniform(0.3, math.pi - 0.3, k)  # away from the poles
    phi = rng.uniform(0, 2 * math.pi, k)
    h = 4e-3
    # f(theta + a h, phi) and f(theta, phi + a h) for the stencil offsets
    ft = np.stack([sh.evaluate(_sph(theta + a * h, phi), n) for a in OFFS])
    fp = np.stack([sh.evaluate(_sph(theta, phi + a * h), n) for a in OFFS])
    f0 = ft[4]
    f_t = np.tensordot(D1, ft, axes=1) / h
    f_tt = np.tensordot(D2, ft, axes=1) / h**2
    f_pp = np.tensordot(D2, fp, axes=1) / h**2
    st, ct = np.sin(theta)[:, None], np.cos(theta)[:, None]
    lap = f_tt + ct / st * f_t + f_pp / st**2
    l, _ = layout.lm(n)
    expect = -l * (l + 1) * f0
    # relative to the band's size at these points (a pointwise ratio blows up at zeros)
    scale = np.abs(expect).max(axis=0)
    rel = np.abs(lap - expect).max(axis=0) / np.maximum(scale, 1e-300)
    assert rel[1:].max() < 1e-6, rel.max()
    assert np.abs(lap[:, 0]).max() < 1e-7  # l = 0: constant, Laplacian zero


def test_harmonic_polynomials_cartesian(rng):
    """r^l y(x/r) is a harmonic polynomial: its 3-D Laplacian vanishes."""
    n = 13
    p = random_dirs(rng, 40) * rng.uniform(0.7, 1.3, (40, 1))
    h = 4e-3
    l, _ = layout.lm(n)

    def F(q):
        r = np.linalg.norm(q, axis=1, keepdims=True)
        return r ** l * sh.evaluate(q / r, n)

    lap = np.zeros((p.shape[0], n * n))
    for axis in range(3):
        e = np.zeros(3)
        e[axis] = h
        lap += sum(c * F(p + a * e) for c, a in zip(D2, OFFS, strict=True)) / h**2
    # scale of the second derivatives: l(l-1) r^(l-2) |y|
    scale = np.maximum(1.0, l * (l - 1)) * np.abs(F(p)).max(axis=0)
    assert (np.abs(lap).max(axis=0) / scale).max() < 1e-6


def test_layout_helpers():
    assert layout.n_coeffs(5) == 25
    l, m = layout.lm(4)
    assert [layout.index(a, b) for a, b in zip(l, m, strict=True)] == list(range(16))
    assert layout.index(2, -2) == 4 and layout.index(2, 2) == 8
    assert layout.order_of(49) == 7
    with pytest.raises(PrtError):
        layout.order_of(10)
    with pytest.raises(PrtError):
        layout.index(1, 2)


def test_evaluate_float32_and_errors(rng):
    d = random_dirs(rng, 10)
    y32 = sh.evaluate(d, 4, dtype=np.float32)
    assert y32.dtype == np.float32 and y32.shape == (10, 16)
    np.testing.assert_allclose(y32, sh.evaluate(d, 4), rtol=1e-6, atol=1e-7)
    assert sh.evaluate(np.zeros((0, 3)), 3).shape == (0, 9)
    for bad in (0, -1, 1000, 2.5, "x"):
        with pytest.raises(PrtError, match="order"):
            sh.evaluate(d, bad)
    with pytest.raises(PrtError, match="shape"):
        sh.evaluate(np.zeros((4, 2)), 3)
    with pytest.raises(PrtError, match="NaN"):
        sh.evaluate(np.full((1, 3), np.nan), 3)
    with pytest.raises(PrtError, match="unit"):
        sh.evaluate(2 * d, 3)
    np.testing.assert_allclose(sh.evaluate(2 * d, 3, normalize=True), sh.evaluate(d, 3))


def test_kernel_matches_python(rng):
    """The compiled per-sample kernel equals its pure-Python source on a tiny input."""
    d = random_dirs(rng, 3)
    for order in (1, 2, 5):
        for v in d:
            a = np.empty(order * order)
            b = np.empty(order * order)
            basis.eval_into(v[0], v[1], v[2], order, a)
            basis.eval_into.py_func(v[0], v[1], v[2], order, b)
            np.testing.assert_allclose(a, b, rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(sh.evaluate(d, 3)[:, layout.index(2, 1)], real_sh(2, 1, d), atol=1e-14)


def test_serial_and_parallel_paths_agree(rng):
    d = random_dirs(rng, basis.SERIAL_BELOW + 5)
    big = sh.evaluate(d, 7)
    small = np.concatenate([sh.evaluate(d[i:i + 100], 7) for i in range(0, len(d), 100)])
    np.testing.assert_array_equal(big, small)
