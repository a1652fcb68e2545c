"""SH projection of environment maps (prt.lighting.projection via prt.lighting.envmap)
against closed forms.

Oracles: support.sh_oracle (an independent real-SH formula pinned in tests/sh/test_basis.py)
with product Gauss quadrature, the Funk–Hecke eigenvalues of prt.sh.zonal, and the von
Mises–Fisher lobe exp(kappa w.s), whose eigenvalues are 4 pi i_l(kappa) (modified
spherical Bessel functions; scipy).

Error model used for tolerances: a map whose pixels hold the values at their centres,
read as piecewise-constant cells of angular size h, has coefficient errors with leading
term -(h^2 / 24) l (l + 1) c_lm (expand f and y_lm to second order over a cell and use
Green's identity, int grad f . grad y = l(l+1) c_lm). Tolerances below are twice that
leading term with h the largest cell side: pi/H for lat-long, 2 pi / W for angular.
"""

import math

import numpy as np
import pytest
from scipy.special import spherical_in
from support import gauss_sphere
from support.sh_oracle import real_sh_all

from prt import sh
from prt.geometry.rotation import axis_angle_to_quat, quat_conj, quat_rotate
from prt.lighting import envmap, projection
from prt.lighting import layout as maplayout
from prt.sh import rotation as shrot
from prt.sh import zonal

EPS = np.finfo(np.float64).eps


def bands(order):
    return np.floor(np.sqrt(np.arange(order * order))).astype(int)


def second_order_tol(coeffs_exact, order, h):
    """Twice the leading discretisation term, per coefficient: (h^2/12) l(l+1) max|c_l|,
    with l(l+1) >= 2 so that band 0 also gets the band-1 scale."""
    l = bands(order)
    scale = np.array([np.abs(coeffs_exact[l == b]).max() for b in range(order)])
    return (h * h / 12.0) * np.maximum(l * (l + 1), 2) * scale.max()


def latlong_map(f, H):
    return f(maplayout.latlong_directions(H, 2 * H))


def vmf_exact(s, kappa, order):
    """Coefficients of exp(kappa w.s): 4 pi i_l(kappa) y_lm(s) (Funk–Hecke)."""
    lam = 4.0 * math.pi * spherical_in(np.arange(order), kappa)
    return zonal.directional(lam, s)


# ---------------------------------------------------------------- exactness


def brute_force_latlong(pixels, order, n=12):
    """Cell integrals by n x n Gauss–Legendre in (theta, phi) per cell with the oracle
    basis: exact to rounding, since y_lm sin(theta) over a cell is analytic and n = 12
    nodes on a cell of width <= pi/8 converge far below 1e-14."""
    H, W = pixels.shape
    x, w = np.polynomial.legendre.leggauss(n)
    x, w = 0.5 * (x + 1.0), 0.5 * w
    out = np.zeros(order * order)
    for i in range(H):
        th = math.pi * (i + x) / H
        for j in range(W):
            ph = 2.0 * math.pi * (j + x) / W
            T, P = np.meshgrid(th, ph, indexing="ij")
            d = np.stack([np.sin(T) * np.sin(P), np.cos(T), -np.sin(T) * np.cos(P)], -1)
            ww = np.outer(w, w) * np.sin(T) * (math.pi / H) * (2.0 * math.pi / W)
            out += pixels[i, j] * (real_sh_all(order, d.reshape(-1, 3)).T @ ww.reshape(-1))
    return out


def test_latlong_projection_is_exact_for_piecewise_constant_pixels(rng):
    """Random 16x8 pixels, order 6: every coefficient equals the brute-force cell
    integral to 1e-13 (about 100 eps times the coefficient scale)."""
    pixels = rng.random((8, 16))
    got = projection.project_latlong(pixels, 6)[:, 0]
    ref = brute_force_latlong(pixels, 6)
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-13)


def test_centre_rule_is_not_exact_at_64_rows(rng):
    """The issue's premise: sampling the basis at cell centres alone misses by ~1e-3 at
    64 rows, so the exact integration is doing real work (this test would fail if the
    two agreed)."""
    pix = rng.random((64, 128, 1))
    exact = projection.project_latlong(pix, 6)
    D = maplayout.latlong_directions(64, 128).reshape(-1, 3)
    sa = np.asarray(maplayout.latlong_solid_angles(64, 128)).reshape(-1)
    centre = sh.evaluate(D, 6).T @ (sa[:, None] * pix.reshape(-1, 1))
    assert 1e-4 < np.abs(exact - centre).max() < 1e-2


def test_row_blocks_do_not_change_the_result(rng, monkeypatch):
    pix = rng.random((32, 64, 3))
    whole = projection.project_latlong(pix, 5)
    monkeypatch.setattr(projection, "BLOCK_BYTES", 64 * 3 * 8 * 3)  # 3 rows per block
    np.testing.assert_allclose(projection.project_latlong(pix, 5), whole, rtol=0, atol=1e-14)


# ---------------------------------------------------------------- constant map


@pytest.mark.parametrize("H", [1, 2, 7, 64])
def test_constant_map(H):
    """A constant c gives L00 = 2 sqrt(pi) c and every other coefficient below 1e-6 c
    (in fact at rounding level: the cells tile the sphere exactly)."""
    c = 3.5
    L = projection.project_latlong(np.full((H, 2 * H, 3), c), 8)
    np.testing.assert_allclose(L[0], 2.0 * math.sqrt(math.pi) * c, rtol=1e-13)
    assert np.abs(L[1:]).max() < 1e-12 * c


# ---------------------------------------------------------------- polynomial map

A0 = 2.0
B = np.array([0.3, -0.2, 0.5])
Q = np.array([[0.4, 0.1, 0.0], [0.1, -0.2, 0.15], [0.0, 0.15, 0.3]])


def poly(d):
    return A0 + d @ B + np.einsum("...i,ij,...j->...", d, Q, d)


def poly_exact(order):
    d, w = gauss_sphere(16, 32)  # exact for degree <= 31 >= 2 + (order - 1)
    return real_sh_all(order, d).T @ (w * poly(d))


def test_polynomial_map_is_band_limited():
    """f = a + b.w + w^T Q w (positive on the sphere) at order 6.

    Oracle check first: the exact coefficients vanish beyond band 2 (to rounding).
    Then, against them: bands 0-2 within the second-order tolerance, bands >= 3 within
    the same bound, and both errors shrink at second order (64 -> 128 rows: ratio 4, we
    require > 3; a first-order scheme would give 2)."""
    order = 6
    exact = poly_exact(order)
    assert np.abs(exact[9:]).max() < 1e-13
    errs = []
    for H in (32, 64, 128):
        got = projection.project_latlong(latlong_map(poly, H), order)[:, 0]
        tol = second_order_tol(exact, order, math.pi / H)
        assert np.all(np.abs(got - exact) <= tol)
        errs.append((np.abs(got[:9] - exact[:9]).max(), np.abs(got[9:]).max()))
    for (lo0, hi0), (lo1, hi1) in zip(errs[:-1], errs[1:], strict=True):
        assert lo0 / lo1 > 3.0 and hi0 / hi1 > 3.0


# ---------------------------------------------------------------- suns and pins


@pytest.mark.parametrize("pole", [+1, -1])
def test_polar_cap_is_exact(pole):
    """A cap of half-angle 12 pi / 128 around +-Y covers whole rows of a 128-row map, so
    the piecewise-constant map *is* the cap: coefficients equal
    directional(disc(order, a), +-Y) to rounding (this exercises the per-row integrals
    and the frame rotation of the projection with no discretisation at all)."""
    H, order, k = 128, 10, 12
    a = math.pi * k / H
    pix = np.zeros((H, 2 * H))
    if pole > 0:
        pix[:k] = 1.0
    else:
        pix[H - k:] = 1.0
    got = projection.project_latlong(pix, order)[:, 0]
    ref = zonal.directional(zonal.disc(order, a), np.array([0.0, pole, 0.0]))
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-13)


def test_sun_disc_toward_arbitrary_direction():
    """A disc of half-angle 0.3 toward (1, 2, -3)/|.| rasterised by pixel centres.

    Bound: a point of the symmetric difference between the pixelised and the true cap
    lies within delta (centre-to-corner distance of a cell, <= pi/(2H) + pi/W) of the cap's
    rim, a band of area 4 pi sin(a) sin(delta); |y_lm| <= sqrt((2l+1)/(4 pi)) (addition
    theorem), so |error_lm| <= 4 pi sin(a) sin(delta) sqrt((2l+1)/(4 pi))."""
    H, order, a = 256, 6, 0.3
    s = np.array([1.0, 2.0, -3.0]) / math.sqrt(14.0)
    D = maplayout.latlong_directions(H, 2 * H)
    pix = (D @ s >= math.cos(a)).astype(np.float64)
    got = projection.project_latlong(pix, order)[:, 0]
    ref = zonal.directional(zonal.disc(order, a), s)
    delta = math.pi / (2 * H) + math.pi / (2 * H)
    l = bands(order)
    bound = 4 * math.pi * math.sin(a) * math.sin(delta) * np.sqrt((2 * l + 1) / (4 * math.pi))
    assert np.all(np.abs(got - ref) <= bound)
    # and the l = 1 vector (L11, L1-1, L10) = lam_1 sqrt(3/4pi) (x, y, z) points at the sun
    v = np.array([got[3], got[1], got[2]])
    assert np.dot(v / np.linalg.norm(v), s) > math.cos(0.01)


@pytest.mark.parametrize("axis", [(1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0),
                                  (0, 0, 1), (0, 0, -1)])
def test_orientation_pins(axis):
    """A map bright only within 0.15 rad of an axis gives l = 1 coefficients
    (L11, L1-1, L10) ~ (x, y, z) pointing at that axis. The lat-long grid is mirror
    symmetric about every axis direction (the axes fall on cell boundaries or the
    poles), so the direction is exact to rounding (1e-12)."""
    d = np.array(axis, dtype=np.float64)
    D = maplayout.latlong_directions(128, 256)
    c = projection.project_latlong((D @ d > math.cos(0.15)).astype(float), 2)[:, 0]
    v = np.array([c[3], c[1], c[2]])
    np.testing.assert_allclose(v / np.linalg.norm(v), d, atol=1e-12)
    assert c[0] > 0


# ---------------------------------------------------------------- layouts agree


def test_latlong_and_angular_agree_with_the_closed_form(tmp_path):
    """The same smooth map, exp(2 w.s), written as a 128x64 lat-long and a 128x128
    angular EXR and loaded back (layout guessed from the aspect): each projection is
    within the second-order tolerance of 4 pi i_l(2) y_lm(s), and so they agree with each
    other within the sum of the two. (float32 storage adds at most 2^-24 relative, far
    below these tolerances.)"""
    from prt.io import exr

    order, kappa = 6, 2.0
    s = np.array([1.0, 2.0, 3.0]) / math.sqrt(14.0)
    exact = vmf_exact(s, kappa, order)

    def f(d):
        return np.repeat(np.exp(kappa * (d @ s))[..., None], 3, axis=-1)

    exr.write(tmp_path / "ll.exr", latlong_map(f, 64))
    exr.write(tmp_path / "ang.exr", f(maplayout.angular_directions(128, 128)))
    ll_env, ang_env = envmap.load(tmp_path / "ll.exr"), envmap.load(tmp_path / "ang.exr")
    assert (ll_env.layout, ang_env.layout) == ("latlong", "angular")
    ll = envmap.project(ll_env, order)[:, 1]
    ang = envmap.project(ang_env, order)[:, 1]
    tol_ll = second_order_tol(exact, order, math.pi / 64)
    tol_ang = second_order_tol(exact, order, 2 * math.pi / 128)
    assert np.all(np.abs(ll - exact) <= tol_ll)
    assert np.all(np.abs(ang - exact) <= tol_ang)
    assert np.all(np.abs(ll - ang) <= tol_ll + tol_ang)


@pytest.mark.parametrize("name", ["constant", "polynomial", "sun"])
def test_analytic_maps_survive_the_exr_file(tmp_path, name):
    """The analytic maps above, written as float32 EXR and loaded back, project to the
    float64 array's coefficients within float32 rounding: |dc_i| <= 2^-24 max|f| *
    4 pi * max|y_i| with max|y_l| <= sqrt((2l+1)/(4 pi)). (The constant 3.5 is exact.)"""
    from prt.io import exr

    H, order = 64, 6
    D = maplayout.latlong_directions(H, 2 * H)
    f = {"constant": np.full((H, 2 * H), 3.5), "polynomial": poly(D),
         "sun": 40.0 * (D @ np.array([0.6, 0.0, 0.8]) > math.cos(0.3))}[name]
    exr.write(tmp_path / "m.exr", np.repeat(f[..., None], 3, axis=-1))
    got = envmap.project(envmap.load(tmp_path / "m.exr"), order)
    ref = projection.project_latlong(f, order)[:, 0]
    l = bands(order)
    tol = 2.0 ** -24 * np.abs(f).max() * 4 * math.pi * np.sqrt((2 * l + 1) / (4 * math.pi))
    for k in range(3):
        assert np.all(np.abs(got[:, k] - ref) <= tol + 1e-15)
    if name == "constant":
        np.testing.assert_allclose(got[0], 2 * math.sqrt(math.pi) * 3.5, rtol=1e-13)
        assert np.abs(got[1:]).max() < 1e-6 * 3.5


def test_angular_solid_angles_and_supersampling_cover_the_sphere():
    """Constant 1 on a 256x256 angular map: L00 / y00 is the covered solid angle. The
    centre rule (q = 1) and the 2x2 rule both give 4 pi to the disc rim's second-order
    error (the Jacobian vanishes at r = 1): |4 pi - sum| <= 4 pi (2/W)^2."""
    W = 256
    pix = np.ones((W, W, 1))
    for q in (1, 2, 3):
        c = projection.project_angular(pix, 1, supersample=q)[0, 0]
        assert abs(c * 2 * math.sqrt(math.pi) - 4 * math.pi) <= 4 * math.pi * (2 / W) ** 2


def angular_reference(pixels, order, q):
    """The numpy implementation that the numba kernel replaced (kept as its oracle): the
    same q x q Gauss–Legendre rule, vectorised over every sub-sample of the map."""
    p = np.asarray(pixels, dtype=np.float64)
    H, W, K = p.shape
    x, w = np.polynomial.legendre.leggauss(q)
    x, w = 0.5 * (x + 1.0), 0.5 * w
    B = (1.0 - 2.0 * (np.arange(H)[:, None] + x[None, :]) / H)[:, :, None, None]
    A = (2.0 * (np.arange(W)[:, None] + x[None, :]) / W - 1.0)[None, None, :, :]
    wt = maplayout.angular_jacobian(A, B) * (w[None, :, None, None] * w[None, None, None, :])
    wt = wt * (4.0 / (W * H))
    keep = wt > 0.0
    r = math.pi * np.hypot(A, B)
    phi = np.arctan2(B, A)
    d = np.stack(np.broadcast_arrays(np.sin(r) * np.cos(phi), np.sin(r) * np.sin(phi),
                                     np.cos(r)), -1)
    vals = np.broadcast_to(p[:, None, :, None, :], (H, q, W, q, K))
    return sh.evaluate(d[keep], order).T @ (wt[keep][:, None] * vals[keep])


@pytest.mark.parametrize(("shape", "order", "q"), [((33, 33, 3), 6, 2), ((40, 40, 1), 3, 1),
                                                   ((17, 24, 2), 5, 3), ((1, 1, 3), 2, 4)])
def test_angular_kernel_matches_the_numpy_quadrature(rng, shape, order, q):
    """Same nodes, weights, r > 1 mask and Jacobian: only the summation order and the
    direction formula (a/r, b/r instead of cos/sin of atan2) differ, so the coefficients
    agree to a few ulps of the sum of |terms| (sum of weights * max pixel <= 4 pi)."""
    pix = rng.random(shape)
    got = projection.project_angular(pix, order, supersample=q)
    ref = angular_reference(pix, order, q)
    assert np.abs(got - ref).max() <= 64 * EPS * 4 * math.pi


def test_angular_kernel_matches_its_py_func_and_ignores_blocks(rng, monkeypatch):
    pix = rng.random((9, 8, 2)).astype(np.float32)  # float32 maps are read in float64 blocks
    x, w = np.polynomial.legendre.leggauss(2)
    x, w = 0.5 * (x + 1.0), 0.5 * w
    blk = pix.astype(np.float64)
    jit_acc = np.zeros((3, 16, 2))
    py_acc = np.zeros((3, 16, 2))
    projection._angular_kernel(blk, 0, 9, 4, x, w, jit_acc)
    projection._angular_kernel.py_func(blk, 0, 9, 4, x, w, py_acc)
    assert np.abs(jit_acc).max() > 0.1
    np.testing.assert_allclose(jit_acc, py_acc, rtol=0, atol=1e-15)
    whole = projection.project_angular(pix, 4)
    np.testing.assert_allclose(jit_acc.sum(axis=0), whole, rtol=0, atol=1e-14)
    monkeypatch.setattr(projection, "BLOCK_BYTES", 8 * 8 * 2 * 2)  # 2 rows per block
    np.testing.assert_allclose(projection.project_angular(pix, 4), whole, rtol=0, atol=1e-14)


# ---------------------------------------------------------------- rotation


def test_rotating_by_whole_columns_about_y_is_exact(rng):
    """Rotating lighting by 2 pi k / W about +Y shifts the lat-long columns: L'(w) =
    L(R^-1 w) is the map rolled by -k columns. Projecting it equals D(R) @ c to rounding."""
    H, W, k, order = 16, 32, 5, 7
    pix = rng.random((H, W, 3))
    q = axis_angle_to_quat([0, 1, 0], 2 * math.pi * k / W)
    c = projection.project_latlong(pix, order)
    rolled = projection.project_latlong(np.roll(pix, -k, axis=1), order)
    np.testing.assert_allclose(rolled, shrot.rotate(c, q), rtol=0, atol=1e-13)


def test_projecting_a_rotated_map_equals_rotating_coefficients():
    """A general rotation (axis (1, 1, 0), 50 deg) of the smooth map exp(2 w.s) + 0.3 x:
    render L(R^-1 w) and project, versus rotating the coefficients of the unrotated map;
    both sides carry the second-order discretisation error, so the tolerance is twice it."""
    order, kappa, H = 6, 2.0, 64
    s = np.array([0.0, 0.6, 0.8])
    q = axis_angle_to_quat([1, 1, 0], math.radians(50))

    def f(d):
        return np.exp(kappa * (d @ s)) + 0.3 * d[..., 0]

    D = maplayout.latlong_directions(H, 2 * H)
    c = projection.project_latlong(f(D), order)[:, 0]
    c_rot_map = projection.project_latlong(f(quat_rotate(quat_conj(q), D)), order)[:, 0]
    exact = vmf_exact(s, kappa, order)
    tol = 2 * second_order_tol(exact, order, math.pi / H)
    assert np.all(np.abs(c_rot_map - shrot.rotate(c, q)) <= tol)
    # the test is not vacuous: the rotation moves the coefficients by far more than tol
    assert np.abs(c_rot_map - c).max() > 10 * tol.max()


# ---------------------------------------------------------------- reconstruction


def test_reconstruction_of_a_band_limited_map(tmp_path):
    """Reconstructing exact band-2 coefficients gives the polynomial back to rounding,
    and the written lat-long EXR holds it (float32 rounding)."""
    from prt.io import exr

    c = np.repeat(poly_exact(3)[:, None], 3, axis=1)
    d = maplayout.latlong_directions(8, 16)
    np.testing.assert_allclose(projection.reconstruct(c, d)[..., 1], poly(d), atol=1e-12)
    envmap.write_reconstruction(tmp_path / "r.exr", c, height=8)
    img = exr.read(tmp_path / "r.exr")
    assert img.header["envmap"] == "ENVMAP_LATLONG"
    np.testing.assert_allclose(img.pixels[..., 0], poly(d), rtol=2 ** -23, atol=0)


def test_project_reconstruct_round_trip_converges(rng):
    """Random band-4 coefficients -> lat-long pixels -> projection returns them within the
    second-order tolerance; the (C,) form of reconstruct is accepted too."""
    order = 4
    c = rng.normal(size=order * order)
    H = 64
    pix = projection.reconstruct(c, maplayout.latlong_directions(H, 2 * H))
    got = projection.project_latlong(pix, order)[:, 0]
    assert np.all(np.abs(got - c) <= second_order_tol(c, order, math.pi / H))
