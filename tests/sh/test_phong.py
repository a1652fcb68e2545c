"""Glossy (Phong) BRDF in SH (prt.sh.phong) against independent quadrature and closed forms.

The reference of the shading vector s(n, wo) integrates h(w) = f_spec(w, wo) max(0, n . w)
in polar coordinates about the normal, in the world frame, with prt's basis evaluated on
world directions: a different parametrisation from the module's lune coordinates about
the y axis, and it includes the world rotation.
"""

import math

import numpy as np
import pytest
from support import gauss_sphere, random_quat

from prt.errors import ParamError, PrtError
from prt.geometry.rotation import as_matrix
from prt.sh import basis, phong
from prt.sh.rotation import rotation_matrix

EXPONENTS = (1, 4, 20, 64)
ANGLES = (0.0, 30.0, 60.0, 85.0)


def _unit(v):
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _frame(n, wo):
    """[x, y, n] with x along wo's part perpendicular to n (any, if parallel)."""
    p = wo - (n @ wo) * n
    if np.linalg.norm(p) < 1e-12:
        p = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
    x = _unit(p)
    return np.stack([x, np.cross(n, x), n], axis=1)


def _view(n, deg, rng):
    """A unit wo at ``deg`` degrees from n, in a random azimuth."""
    a = _unit(np.cross(n, rng.normal(size=3)))
    t = math.radians(deg)
    return _unit(math.sin(t) * a + math.cos(t) * n)


def reference(n, wo, e, order, n_theta=200, n_phi=160):
    """Brute-force s(n, wo): Gauss–Legendre in theta about n, split at the angle
    pi/2 - t where the lobe's cut starts, and in phi on the arc where r . w > 0 (closed
    form per ring), so the integrand is smooth on every piece."""
    Q = _frame(n, wo)
    t = math.atan2(np.linalg.norm(wo - (n @ wo) * n), n @ wo)
    x, w = np.polynomial.legendre.leggauss(n_theta)
    th_star = 0.5 * math.pi - t
    pieces = [(0.0, th_star), (th_star, 0.5 * math.pi)] if t > 0 else [(0.0, 0.5 * math.pi)]
    xp, wp = np.polynomial.legendre.leggauss(n_phi)
    dirs, wts = [], []
    for lo, hi in pieces:
        th = lo + (hi - lo) * 0.5 * (x + 1.0)
        wth = (hi - lo) * 0.5 * w * np.sin(th)
        for ti, wi in zip(th, wth, strict=True):
            c = math.tan(0.5 * math.pi - t) / math.tan(ti) if t > 0 else math.inf
            # r = (-sin t, 0, cos t) locally: r . w > 0 <=> cos(phi) < cot(t) cot(theta) = c
            p0 = 0.0 if c >= 1.0 else math.acos(c)
            # the arc where cos(phi) < c, i.e. phi in (p0, 2 pi - p0)
            phi = p0 + (2 * math.pi - 2 * p0) * 0.5 * (xp + 1.0)
            wphi = (2 * math.pi - 2 * p0) * 0.5 * wp
            st = math.sin(ti)
            d = np.stack([st * np.cos(phi), st * np.sin(phi), np.full_like(phi, math.cos(ti))], 1)
            dirs.append(d)
            wts.append(wi * wphi)
    loc = np.concatenate(dirs)
    world = _unit(loc @ Q.T)
    h = phong.brdf(n, world, wo, 0.0, 1.0, e) * np.maximum(world @ n, 0.0)
    return (basis.evaluate(world, order) * (np.concatenate(wts) * h)[:, None]).sum(0)


def _rel(a, b):
    return np.linalg.norm(np.asarray(a) - b) / np.linalg.norm(b)


# ------------------------------------------------------------------ the oracle first


def test_reference_converges_and_agrees_with_a_generic_sphere_grid():
    rng = np.random.default_rng(7)
    n = _unit(rng.normal(size=3))
    wo = _view(n, 60.0, rng)
    ref = reference(n, wo, 4, 5)
    assert _rel(reference(n, wo, 4, 5, 400, 320), ref) < 1e-11
    # a grid that knows nothing of the clamps converges slowly (kinks), but to the same
    d, w = gauss_sphere(500, 1000)
    h = phong.brdf(n, d, wo, 0.0, 1.0, 4) * np.maximum(d @ n, 0.0)
    generic = (basis.evaluate(d, 5) * (w * h)[:, None]).sum(0)
    assert _rel(generic, ref) < 2e-4


# ------------------------------------------------------------- shading vector s(n, wo)


@pytest.mark.parametrize("e", EXPONENTS)
def test_specular_matches_brute_force_quadrature(e):
    rng = np.random.default_rng(11 + e)
    n = _unit(rng.normal(size=(len(ANGLES), 3)))
    wo = np.stack([_view(n[k], a, rng) for k, a in enumerate(ANGLES)])
    refs = [reference(n[k], wo[k], e, 8) for k in range(len(ANGLES))]
    for order in (3, 5, 8):
        s = phong.specular(n, wo, e, order)
        for k, angle in enumerate(ANGLES):
            err = _rel(s[k], refs[k][: order * order])
            assert err < 5e-7, f"e={e} order={order} view {angle} deg: rel error {err:.2e}"


def test_view_along_the_normal_is_the_closed_form_zonal_lobe():
    # t = 0: s_l0 = sqrt((2l+1)/(4 pi)) (e+2) int_0^1 t^(e+1) P_l(t) dt, the rest 0
    order = 8
    for e in (0.0, 1.0, 7.0, 64.0, 2.5):
        lam = (e + 2.0) / (e + 3.0) * phong.lobe_eigenvalues(e + 1.0, order)
        l = np.arange(order)
        expect = np.zeros(order * order)
        expect[l * (l + 1)] = np.sqrt((2 * l + 1) / (4 * math.pi)) * lam
        np.testing.assert_allclose(phong.local_coefficients([0.0], order, e)[0], expect,
                                   atol=1e-12 if e == int(e) else 1e-9)
        z = np.array([[0.0, 0.0, 1.0]])
        np.testing.assert_allclose(phong.specular(z, z, e, order)[0], expect, atol=1e-9)


def test_white_furnace_gives_specular_exactly_along_the_normal():
    rng = np.random.default_rng(3)
    n = _unit(rng.normal(size=(5, 3)))
    L = np.zeros(9)
    L[0] = math.sqrt(4 * math.pi)  # constant radiance 1
    for e in (0, 0.5, 1, 4, 20, 64, 1000):
        Lo = phong.specular(n, n, e, 3) @ L
        np.testing.assert_allclose(Lo, 1.0, atol=1e-9, err_msg=f"exponent {e}")
        # off the normal the directional albedo is below 1 (part of the lobe is cut)
        for deg in (30, 60, 85):
            wo = np.stack([_view(v, deg, rng) for v in n])
            a = phong.specular(n, wo, e, 3) @ L
            assert np.all((a > 0.0) & (a < 1.0)), (e, deg, a)


def test_local_quadrature_converges_at_the_default_node_counts():
    th = np.linspace(0.0, 0.5 * math.pi, 7)
    for e, tol in ((1.0, 1e-12), (20.0, 1e-12), (64.0, 1e-11), (1000.0, 1e-9), (0.5, 1e-7)):
        n_quad = phong._nodes(8, e)[0]
        a = phong.local_coefficients(th, 8, e)
        b = phong.local_coefficients(th, 8, e, n_quad=2 * n_quad)
        assert np.max(np.abs(a - b)) < tol * np.max(np.abs(b)), e
        assert np.all(a[:, phong._negative_m(8)] == 0.0)  # h is even in y


def test_table_lookup_matches_direct_quadrature():
    rng = np.random.default_rng(5)
    th = np.r_[rng.uniform(0, 0.5 * math.pi, 12), rng.uniform(1.45, 0.5 * math.pi, 6)]
    z = np.tile([0.0, 0.0, 1.0], (th.size, 1))
    wo = np.stack([np.sin(th), 0 * th, np.cos(th)], 1)
    for order, e in ((3, 1.0), (8, 64.0), (5, 2.5)):
        exact = phong.local_coefficients(th, order, e)
        err = np.abs(phong.specular(z, wo, e, order) - exact).max(1)
        assert np.all(err < 5e-7 * np.linalg.norm(exact, axis=1)), (order, e, err.max())


def test_world_rotation_matches_rotation_matrix_including_degenerate_frames():
    rng = np.random.default_rng(9)
    order, e = 6, 20.0
    ns = [[0, 0, 1], [0, 0, -1], [1e-9, 0, 1], [0, -1e-9, -1], [1, 0, 0], [0, 1, 0]]
    ns = [_unit(v) for v in ns] + list(_unit(rng.normal(size=(20, 3))))
    angles = [0.0, 0.0, 40.0, 70.0, 0.0, 10.0] + list(rng.uniform(0, 89, 20))
    wo = np.stack([_view(v, a, rng) for v, a in zip(ns, angles, strict=True)])
    s = phong.specular(np.stack(ns), wo, e, order)
    for k, n in enumerate(ns):
        t = math.atan2(np.linalg.norm(wo[k] - (n @ wo[k]) * n), n @ wo[k])
        expect = rotation_matrix(_frame(n, wo[k]), order) @ phong.local_coefficients(
            [t], order, e)[0]
        np.testing.assert_allclose(s[k], expect, atol=5e-8, err_msg=f"frame {k}")


def test_rotating_normal_and_view_rotates_the_coefficients():
    rng = np.random.default_rng(13)
    n = _unit(rng.normal(size=(30, 3)))
    wo = np.stack([_view(v, a, rng) for v, a in zip(n, rng.uniform(0, 85, 30), strict=True)])
    for order, e in ((3, 4.0), (8, 64.0)):
        s = phong.specular(n, wo, e, order)
        for _ in range(3):
            R = as_matrix(random_quat(rng))
            got = phong.specular(n @ R.T, wo @ R.T, e, order)
            np.testing.assert_allclose(got, s @ rotation_matrix(R, order).T, atol=1e-9)


def test_view_below_the_horizon_is_clamped_to_grazing():
    n = np.array([[0.0, 0.0, 1.0]] * 2)
    wo = np.array([[1.0, 0.0, 0.0], _unit([1.0, 0.0, -0.3])])
    s = phong.specular(n, wo, 10, 4)
    np.testing.assert_allclose(s[1], s[0], atol=1e-15)
    np.testing.assert_allclose(s[0], phong.local_coefficients([0.5 * math.pi], 4, 10)[0],
                               atol=1e-7)


def test_compiled_kernels_match_their_python_versions():
    order, e = 3, 5.0
    dt, G = phong._table(order, e)
    X = phong._x90(order)
    n, wo = _unit([0.3, -0.5, 0.8]), _unit([0.1, 0.7, 0.4])
    v1, v2, tmp = np.zeros(9), np.zeros(9), np.zeros(7)
    phong._pair(*n, *wo, order, G, dt, X, np.ascontiguousarray(X.T), v1, tmp)
    phong._pair.py_func(*n, *wo, order, G, dt, X, np.ascontiguousarray(X.T), v2, tmp)
    np.testing.assert_allclose(v1, v2, rtol=1e-13, atol=1e-16)
    xc, wc = phong._gauss01(6)
    th = np.array([0.0, 0.4])
    a, b = np.zeros((2, 9)), np.zeros((2, 9))
    phong._lune_kernel(th, order, e, xc, wc, xc, wc, a)
    phong._lune_kernel.py_func(th, order, e, xc, wc, xc, wc, b)
    np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-16)


def test_diffuse_is_the_clamped_cosine():
    rng = np.random.default_rng(2)
    n = _unit(rng.normal(size=(4, 3)))
    d, w = gauss_sphere(300, 600)
    a = phong.diffuse(n, 3)
    for k in range(4):
        brute = (basis.evaluate(d, 3) * (w * np.maximum(d @ n[k], 0))[:, None]).sum(0)
        np.testing.assert_allclose(a[k], brute, atol=2e-5)
    assert a[0, 0] == pytest.approx(math.pi / math.sqrt(4 * math.pi), rel=1e-15)


# ------------------------------------------------------------------------- BRDF


def test_brdf_values_and_reciprocity():
    n = np.array([0.0, 0.0, 1.0])
    wo = _unit([1.0, 0.0, 1.0])
    r = _unit([-1.0, 0.0, 1.0])
    assert phong.brdf(n, r, wo, 0.2, 0.5, 20) == pytest.approx(0.2 / math.pi + 0.5 * 22 / (2 * math.pi))
    wi = _unit([0.0, 1.0, 1.0])  # r . wi = 1/2
    assert phong.brdf(n, wi, wo, 0.0, 1.0, 3) == pytest.approx(5 / (2 * math.pi) / 8, rel=1e-14)
    rgb = phong.brdf(n, wi, wo, [0.1, 0.2, 0.3], [0.5, 0.5, 0.5], 3)
    assert rgb.shape == (3,)
    assert rgb[2] == pytest.approx(0.3 / math.pi + 0.5 * 5 / (16 * math.pi), rel=1e-14)
    rng = np.random.default_rng(4)
    ns = _unit(rng.normal(size=(1000, 3)))
    a, b = _unit(rng.normal(size=(1000, 3))), _unit(rng.normal(size=(1000, 3)))
    for e in (0.5, 1, 20, 64):
        fab = phong.brdf(ns, a, b, 0.1, 0.7, e)
        np.testing.assert_allclose(fab, phong.brdf(ns, b, a, 0.1, 0.7, e), rtol=1e-12)
        assert np.any(fab > 0.1 / math.pi + 1e-3)  # the lobe is hit, not only the floor


# ----------------------------------------------------------------------- energy


def _gl_lobe(e, order):
    """Eigenvalues and total energy of the lobe by Gauss–Legendre on [0, 1], where t^e
    is a polynomial for integer e (exact for t^e P_l, degree < 400; t^3.5 converges
    as n^-9): no recurrence involved."""
    t, w = np.polynomial.legendre.leggauss(200)
    t, w = 0.5 * (t + 1.0), 0.5 * w
    g = (e + 2) / (2 * math.pi) * t ** e
    lam = np.array([2 * math.pi * np.sum(w * g * np.polynomial.legendre.legval(t, row))
                    for row in np.eye(order)])
    return lam, 2 * math.pi * np.sum(w * g * g)


def _quad_energy(e, order):
    lam, total = _gl_lobe(e, order)
    return np.sum((2 * np.arange(order) + 1) / (4 * math.pi) * lam ** 2) / total


def test_lobe_eigenvalues_and_energy_against_quadrature():
    for e in (0.0, 1.0, 3.5, 20.0, 64.0):
        np.testing.assert_allclose(phong.lobe_eigenvalues(e, 24), _gl_lobe(e, 24)[0],
                                   atol=1e-12, rtol=1e-10)
    assert phong.lobe_energy(20, 10) == pytest.approx(_quad_energy(20, 10), rel=1e-10)
    assert phong.lobe_energy(64, 18) == pytest.approx(_quad_energy(64, 18), rel=1e-9)
    # order 1 keeps lam_0^2 / (4 pi) of (e + 2)^2 / (2 pi (2e + 1)), lam_0 = (e + 2) / (e + 1)
    assert phong.lobe_energy(1, 1) == pytest.approx(3 / 8, rel=1e-14)
    assert phong.lobe_energy(5, 64) <= 1.0


def test_energy_order_is_the_smallest_order_keeping_the_fraction():
    pins = {1: 3, 20: 10, 64: 18}
    for e, k in pins.items():
        assert phong.energy_order(e) == k
        assert phong.lobe_energy(e, k) >= 0.99 > phong.lobe_energy(e, k - 1)
    orders = [phong.energy_order(e) for e in np.geomspace(1, 400, 40)]
    assert orders == sorted(orders) and orders[-1] > orders[0]
    assert phong.energy_order(20, 0.9) <= phong.energy_order(20, 0.99)
    assert phong.energy_order(1000) is None  # above MAX_ORDER
    assert phong.energy_order(1000, limit=8) is None
    assert phong.energy_order(4, limit=8) == phong.energy_order(4)


# --------------------------------------------------------------------- bad input


@pytest.mark.parametrize("bad", [-1, -1e-9, math.nan, math.inf, "abc", None, True, 1e5])
def test_bad_exponent_is_a_param_error(bad):
    z = np.array([[0.0, 0.0, 1.0]])
    with pytest.raises(ParamError, match=r"^exponent must be a finite number"):
        phong.specular(z, z, bad, 3)
    with pytest.raises(ParamError, match=r"^exponent"):
        phong.energy_order(bad)


def test_bad_directions_and_parameters_are_clear_errors():
    z = np.array([[0.0, 0.0, 1.0]])
    with pytest.raises(ParamError, match=r"^normals must be an \(N, 3\) array.*shape \(3,\)"):
        phong.specular(z[0], z, 4, 3)
    with pytest.raises(ParamError, match=r"^view has 1 rows that are not unit vectors"):
        phong.specular(z, 2 * z, 4, 3)
    with pytest.raises(ParamError, match=r"^normals has 1 rows with NaN/Inf"):
        phong.specular(np.array([[0.0, math.nan, 1.0]]), z, 4, 3)
    with pytest.raises(ParamError, match=r"^view must have the shape of normals"):
        phong.specular(z, np.tile(z, (2, 1)), 4, 3)
    with pytest.raises(ParamError, match=r"^normals"):
        phong.diffuse(np.zeros((2, 3)), 3)
    with pytest.raises(ParamError, match=r"^order"):
        phong.specular(z, z, 4, 0)
    with pytest.raises(ParamError, match=r"^fraction must be a number in \(0, 1\)"):
        phong.energy_order(4, 1.0)
    with pytest.raises(ParamError, match=r"^thetas"):
        phong.local_coefficients([2.0], 3, 4)
    assert issubclass(ParamError, PrtError)
    assert phong.specular(np.zeros((0, 3)), np.zeros((0, 3)), 4, 3).shape == (0, 9)
