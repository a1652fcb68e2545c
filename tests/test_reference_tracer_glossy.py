"""Test the glossy half of the test oracle (support.reference_tracer) against closed
forms, before prt's glossy transfer is compared with it.

The tracer estimates the band-limited glossy quantity int L_in H_N dw (its module
docstring); these tests pin each part of it without prt: the lobe's SH projection
(white furnace, Funk-Hecke, brute-force quadrature of the BRDF formula), the sphere
sampling and its standard error, shadowing, and the interreflected hit radiance.
"""

import math

import numpy as np
import pytest
from support.reference_tracer import ReferenceTracer, glossy_kernel, lobe_coefficients
from support.sh_oracle import real_sh, real_sh_all
from support.sphere import gauss_sphere, random_dirs

FOUR_PI = 4 * math.pi


def poly_env(d):
    """A band-2 environment: 1 + 0.5 y + 0.3 (x^2 - z^2), tinted per channel."""
    x, y, z = d.T
    base = 1 + 0.5 * y + 0.3 * (x * x - z * z)
    return np.stack([base, 0.8 * base, 1.2 - 0.4 * x], axis=1)


def poly_env_coeffs():
    """Its SH coefficients (9, 3), by hand from the band-0..2 constants: 1 = sqrt(4 pi) y00,
    y = y1-1 / sqrt(3/(4 pi)), x = y11 / sqrt(3/(4 pi)), and
    x^2 - z^2 = (y22 / sqrt(15/(16 pi)) - y20 / sqrt(5/(16 pi))) / 2."""
    c1 = math.sqrt(3 / FOUR_PI)
    c20, c22 = math.sqrt(5 / (16 * math.pi)), math.sqrt(15 / (16 * math.pi))
    base = np.zeros(9)
    base[0] = math.sqrt(FOUR_PI)
    base[1] = 0.5 / c1
    base[6] = -0.3 / (2 * c20)
    base[8] = 0.3 / (2 * c22)
    third = np.zeros(9)
    third[0] = 1.2 * math.sqrt(FOUR_PI)
    third[3] = -0.4 / c1
    return np.stack([base, 0.8 * base, third], axis=1)


def lonely_tracer():
    """A scene with nothing in it: one tiny triangle 1000 units away (solid angle ~1e-12)."""
    v = np.array([[0.0, -1000, 0], [1e-3, -1000, 0], [0, -1000, 1e-3]])
    return ReferenceTracer(v, np.array([[0, 1, 2]]), np.zeros((1, 3)))


def test_env_coefficients_by_hand():
    """The hand-derived coefficients of the test environment, against quadrature."""
    d, w = gauss_sphere(6, 12)
    np.testing.assert_allclose(real_sh_all(3, d).T @ (w[:, None] * poly_env(d)),
                               poly_env_coeffs(), atol=1e-12)


@pytest.mark.parametrize("exponent", [0, 1, 20, 64, 256])
def test_lobe_keeps_the_dc_term(exponent):
    """Seen along the normal, int f cos dw = 1 for the specular lobe; P_N keeps the DC term
    exactly, so sqrt(4 pi) c_00 = 1 (the quadrature is exact in this case)."""
    c = lobe_coefficients(4, exponent, 1.0)
    assert abs(math.sqrt(FOUR_PI) * c[0] - 1) < 1e-6
    # zonal about the normal: only m = 0 survives
    zonal = [l * (l + 1) for l in range(4)]
    assert np.max(np.abs(np.delete(c, zonal))) < 1e-12


def test_white_furnace():
    """Constant light 1, view along the normal, nothing around: L_o = int H_N =
    sqrt(4 pi) c_00 = rho_d + rho_s per channel, within the reported standard error."""
    rng = np.random.default_rng(1)
    tr = lonely_tracer()
    n = random_dirs(rng, 3)
    rho_d = np.array([0.0, 0.3, 0.1])
    rho_s = np.array([1.0, 0.6, 0.0])
    for e in (1, 20, 64):
        L, se = tr.glossy_radiance(np.zeros((3, 3)), n, n, rho_d, rho_s, e,
                                   lambda d: np.ones((len(d), 3)), 5, 40000, seed=e)
        expect = rho_d + rho_s
        assert np.all(np.abs(L - expect) < 4 * se + 1e-12), (e, L, se)
        assert np.all(se[:, :2] < 0.03) and np.all(se[:, :2] > 1e-3)  # noisy, but not vacuous


def diffuse_by_funk_hecke(normals, rho_d):
    """rho_d / pi * sum_l A_l sum_m L_lm y_lm(n), A = (pi, 2 pi / 3, pi / 4) the clamped
    cosine's Funk-Hecke eigenvalues (Ramamoorthi & Hanrahan 2001)."""
    A = np.repeat([math.pi, 2 * math.pi / 3, math.pi / 4], [1, 3, 5])
    return rho_d / math.pi * ((real_sh_all(3, normals) * A) @ poly_env_coeffs())


def test_diffuse_only_is_funk_hecke():
    """rho_s = 0 under the band-2 environment: the kernel's coefficients and the Monte
    Carlo estimate both give the Funk-Hecke answer, at orders 3 and 5 alike (the
    environment has nothing above band 2)."""
    rng = np.random.default_rng(2)
    n = random_dirs(rng, 6)
    view = random_dirs(rng, 6)  # the diffuse term ignores the view
    rho = np.array([0.9, 0.5, 0.7])
    expect = diffuse_by_funk_hecke(n, rho)
    for order in (3, 5):
        C = glossy_kernel(n, view, rho, 0.0, 10, order)
        np.testing.assert_allclose(np.einsum("pic,ic->pc", C[:, :9], poly_env_coeffs()),
                                   expect, atol=1e-10)
    L, se = lonely_tracer().glossy_radiance(np.zeros((6, 3)), n, view, rho, 0.0, 10,
                                            poly_env, 3, 20000, seed=3)
    assert np.all(np.abs(L - expect) < 4 * se), (L, expect, se)
    assert np.max(se) < 0.01


def brute_force(normal, view, rho_d, rho_s, e, env, n_theta=400):
    """int L(w) f(w, wo) max(0, n . w) dw on a dense world-frame midpoint grid."""
    th = (np.arange(n_theta) + 0.5) * math.pi / n_theta
    ph = (np.arange(2 * n_theta) + 0.5) * math.pi / n_theta
    T, PH = np.meshgrid(th, ph, indexing="ij")
    d = np.stack([np.sin(T) * np.cos(PH), np.sin(T) * np.sin(PH), np.cos(T)], -1).reshape(-1, 3)
    dA = (np.sin(T) * (math.pi / n_theta) ** 2).ravel()
    r = 2 * (normal @ view) * normal - view
    f = rho_d / math.pi + rho_s * (e + 2) / (2 * math.pi) * np.maximum(0, d @ r)[:, None] ** e
    return ((env(d) * f) * (np.maximum(0, d @ normal) * dA)[:, None]).sum(axis=0)


def test_kernel_is_the_brdf_formula_for_band_limited_light():
    """For band-2 light, sum_i H_i L_i at order 3 equals brute-force quadrature of
    int L f cos, for exponents 1 to 64 and view angles up to 85 degrees: the lobe's
    projection, the local frames and the world-frame rotation all check out."""
    rng = np.random.default_rng(4)
    rho_d, rho_s = np.array([0.1, 0.05, 0.0]), np.array([0.5, 0.9, 0.7])
    for e, angle in ((1, 85), (20, 40), (20, 85), (64, 10), (64, 70)):
        n = random_dirs(rng, 1)[0]
        t = np.cross(n, random_dirs(rng, 1)[0])
        t /= np.linalg.norm(t)
        view = math.cos(math.radians(angle)) * n + math.sin(math.radians(angle)) * t
        C = glossy_kernel(n[None], view, rho_d, rho_s, e, 3)[0]
        got = np.sum(C * poly_env_coeffs(), axis=0)
        ref = brute_force(n, view, rho_d, rho_s, e, poly_env)
        np.testing.assert_allclose(got, ref, rtol=1e-4, atol=1e-5)  # measured: < 2e-5 rel.


def half_space_scene(albedo, h=1.0, W=1e4):
    """A square plane of half-width W at height h, facing down (toward the origin)."""
    v = np.array([[-W, h, -W], [W, h, -W], [W, h, W], [-W, h, W]])
    faces = np.array([[0, 1, 2], [0, 2, 3]])  # normal -y
    return ReferenceTracer(v, faces, np.full((2, 3), albedo)), h / W


def lune(normal, inside):
    """Product quadrature (dirs, weights) of the region cut by the planes n . w = 0 and
    w_y = 0 where (n . w > 0 and w_y > 0) is ``inside``; exact up to Gauss-Legendre
    convergence for smooth integrands. Both great circles pass through a = n x y, so
    about the axis a the region is a range of the azimuth gamma."""
    y = np.array([0.0, 1, 0])
    a = np.cross(normal, y)
    a /= np.linalg.norm(a)
    u, v = y, np.cross(a, y)
    g_n = math.atan2(normal @ v, normal @ u)
    lo, hi = max(-math.pi / 2, g_n - math.pi / 2), min(math.pi / 2, g_n + math.pi / 2)
    if not inside:
        lo, hi = hi, lo + 2 * math.pi
    x, wx = np.polynomial.legendre.leggauss(64)
    g = lo + (hi - lo) * (x + 1) / 2
    M, G = np.meshgrid(x, g, indexing="ij")
    s = np.sqrt(1 - M * M)
    d = (M[..., None] * a + s[..., None] * (np.cos(G)[..., None] * u + np.sin(G)[..., None] * v))
    return d.reshape(-1, 3), np.outer(wx, wx * (hi - lo) / 2).ravel()


def test_half_space_shadow_and_bounce():
    """A point under a huge plane, its normal tilted 50 degrees off the plane's normal:
    everything with w_y > 0 above the tangent plane is blocked. Shadowed, L_o is H_N L
    over the rest of the sphere (exact quadrature of the lune); interreflected, the
    blocked lune brings the plane's radiance, the same everywhere on an infinite plane
    lit by the lower half-space, rho_p / pi int_{w_y<0} L |w_y| dw; the plane sees only
    sky, so 1 and 3 bounces agree."""
    rho_p = 0.6
    tr, delta = half_space_scene(rho_p)
    alpha = math.radians(50)
    n = np.array([math.sin(alpha), math.cos(alpha), 0.0])
    view = np.array([0.3, 0.2, 0.9])
    view /= np.linalg.norm(view)
    rho_d, rho_s, e, order = np.array([0.2, 0.1, 0.3]), np.array([0.7, 0.5, 0.4]), 20, 5
    C = glossy_kernel(n[None], view, rho_d, rho_s, e, order)[0]

    def H(d):
        return real_sh_all(order, d) @ C

    dv, wv = lune(n, inside=False)
    db, wb = lune(n, inside=True)
    shadowed = (wv[:, None] * poly_env(dv) * H(dv)).sum(axis=0)
    # Gauss-Legendre in w_y on [-1, 0] x uniform azimuth: exact for this polynomial
    t, wt = np.polynomial.legendre.leggauss(4)
    t, wt = (t - 1) / 2, wt / 2
    ph = (np.arange(8) + 0.5) * math.pi / 4
    T, PH = np.meshgrid(t, ph, indexing="ij")
    S = np.sqrt(1 - T * T)
    dl = np.stack([S * np.cos(PH), T, S * np.sin(PH)], axis=-1).reshape(-1, 3)
    wl = np.repeat(wt, 8) * math.pi / 4
    E_plane = (wl[:, None] * poly_env(dl) * -dl[:, 1:2]).sum(axis=0)
    assert abs(E_plane[0] - 2 * math.pi / 3) < 1e-12  # pi - pi/3, by hand
    bounced = shadowed + rho_p / math.pi * E_plane * (wb[:, None] * H(db)).sum(axis=0)
    # the finite plane lets through directions within ~sqrt(2) delta of the horizon:
    # at most that band's solid angle times the largest |L H| there
    dd, _ = gauss_sphere(40, 80)
    sliver = 2 * math.pi * math.sqrt(2) * delta * 2.0 * np.max(np.abs(H(dd)), axis=0)
    unshadowed = np.sum(C * np.pad(poly_env_coeffs(), ((0, order * order - 9), (0, 0))), axis=0)
    samples = 20000
    L, se = tr.glossy_radiance(np.zeros((1, 3)), n[None], view, rho_d, rho_s, e, poly_env,
                               order, samples, seed=5)
    assert np.all(np.abs(L[0] - shadowed) < 4 * se[0] + sliver), (L, shadowed, se, sliver)
    for k in (1, 3):
        Lb, seb = tr.glossy_radiance(np.zeros((1, 3)), n[None], view, rho_d, rho_s, e, poly_env,
                                     order, samples, bounces=k, seed=6 + k)
        assert np.all(np.abs(Lb[0] - bounced) < 4 * seb[0] + sliver), (k, Lb, bounced, seb)
    # not vacuous: the shadow and the bounce each move the answer by many errors
    assert np.all(np.abs(unshadowed - shadowed) > 10 * (4 * se[0] + sliver))
    assert np.all(np.abs(bounced - shadowed) > 10 * (4 * se[0] + sliver))


def test_standard_error_is_honest_and_shrinks():
    """The reported standard error matches the spread of independent estimates, falls
    like 1/sqrt(samples), and a seed fixes the result."""
    tr, _ = half_space_scene(0.5)
    rng = np.random.default_rng(7)
    P = 6
    n = random_dirs(rng, P)
    n[:, 1] = np.abs(n[:, 1])
    view = random_dirs(rng, P) + n
    args = (np.zeros((P, 3)), n, view, 0.2, 0.7, 30, poly_env, 4)
    runs = [tr.glossy_radiance(*args, 400, bounces=1, seed=s) for s in range(24)]
    means = np.stack([m for m, _ in runs])
    ses = np.stack([s for _, s in runs])
    ratio = means.std(axis=0, ddof=1) / np.sqrt(np.mean(ses**2, axis=0))  # (P, 3), ~1
    assert 0.75 < np.median(ratio) < 1.25 and np.all((ratio > 0.4) & (ratio < 1.8)), ratio
    _, se_big = tr.glossy_radiance(*args, 6400, bounces=1, seed=100)
    shrink = np.sqrt(np.mean(ses**2, axis=0)) / se_big  # 16x the samples: ~4
    assert np.all((shrink > 3.4) & (shrink < 4.6)), shrink
    a, b = tr.glossy_radiance(*args, 400, seed=3), tr.glossy_radiance(*args, 400, seed=3)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    assert not np.array_equal(a[0], tr.glossy_radiance(*args, 400, seed=4)[0])
    assert np.array_equal(a[0], tr.glossy_radiance(*args, 400, bounces=0, seed=3)[0])


def test_diffuse_radiance_with_error():
    """``radiance(..., with_error=True)`` returns the same radiance and, for 0/1 samples
    (white light, black occluder), exactly the Bernoulli standard error."""
    tr, _ = half_space_scene(0.0, h=1.0, W=1.0)
    p = np.array([[0.0, 0, 0], [3.0, 0, 0]])
    nrm = np.tile([0, 1.0, 0], (2, 1))

    def white(d):
        return np.ones((len(d), 3))

    plain = tr.radiance(p, nrm, np.ones((2, 3)), white, 4000, 0, seed=2)
    L, se = tr.radiance(p, nrm, np.ones((2, 3)), white, 4000, 0, seed=2, with_error=True)
    assert np.array_equal(plain, L)
    bern = np.sqrt(L * (1 - L) / (4000 - 1))
    np.testing.assert_allclose(se, bern, rtol=1e-9)
    # below the centre of a 2 x 2 square at height 1: the view factor of a parallel
    # rectangle (four corner-aligned unit quarters, A = B = half-width / height = 1)
    a = 1.0
    F = 4 / math.pi * a / math.sqrt(1 + a * a) * math.atan(a / math.sqrt(1 + a * a))
    assert abs(L[0, 0] - (1 - F)) < 4 * se[0, 0]
    assert se[0, 0] > 1e-3 and se[1, 0] > 0 and np.all(se[:, 0] < 0.01)


def test_bad_arguments():
    tr = lonely_tracer()
    ok = (np.zeros((1, 3)), np.array([[0, 1.0, 0]]), [0, 1.0, 0], 0.1, 0.5, 10, poly_env, 3, 16)
    tr.glossy_radiance(*ok)
    for i, bad, word in ((5, -1, "exponent"), (7, 0, "order"), (8, 2, "samples"),
                         (2, [np.nan, 1, 0], "view"), (1, np.zeros((1, 3)), "nonzero")):
        args = list(ok)
        args[i] = bad
        with pytest.raises(ValueError, match=word):
            tr.glossy_radiance(*args)
    with pytest.raises(ValueError, match="bounces"):
        tr.glossy_radiance(*ok, bounces=-1)
    assert real_sh(0, 0, np.array([[0, 0, 1.0]]))[0] == pytest.approx(0.5 / math.sqrt(math.pi))
