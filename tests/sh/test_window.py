"""Band windows and irradiance (prt.sh.window), and the sphere minimum the auto window
searches with (prt.sh.minimum)."""

import math

import numpy as np
import pytest
from support import random_dirs

from prt import sh
from prt.errors import PrtError
from prt.geometry import sampling
from prt.geometry.rotation import axis_angle_to_quat
from prt.lighting import envmap, projection
from prt.sh import basis, layout, minimum, window, zonal
from prt.sh import rotation as shrot


def test_window_weights_closed_forms():
    l = np.arange(4.0)
    np.testing.assert_allclose(window.weights("hann", 4), 0.5 * (1 + np.cos(math.pi * l / 4)),
                               rtol=1e-15)
    np.testing.assert_allclose(window.weights("hann", 4)[2], 0.5, rtol=1e-15)
    lz = np.array([1.0, math.sin(math.pi / 4) / (math.pi / 4), math.sin(math.pi / 2) / (math.pi / 2),
                   math.sin(3 * math.pi / 4) / (3 * math.pi / 4)])
    np.testing.assert_allclose(window.weights("lanczos", 4), lz, rtol=1e-15)
    np.testing.assert_allclose(window.weights("heat", 4, 0.1), np.exp(-0.1 * l * (l + 1)),
                               rtol=1e-15)
    assert np.all(window.weights("none", 4) == 1)
    # a narrower width cuts the higher bands to exactly zero
    w = window.weights("hann", 6, 3)
    assert w[0] == 1 and np.all(w[3:] == 0) and np.all(w[:3] > 0)


def test_window_parse_and_errors():
    assert window.parse("none") == ("none", None)
    assert window.parse("hann") == ("hann", None)
    assert window.parse("lanczos:4.5") == ("lanczos", 4.5)
    assert window.parse("heat:0.01") == ("heat", 0.01)
    assert window.parse("auto") == ("auto", None)
    for bad in ("gauss", "hann:x", "auto:3", "none:1", ""):
        with pytest.raises(PrtError, match="window"):
            window.parse(bad)
    with pytest.raises(PrtError, match="needs a time"):
        window.weights("heat", 3)
    with pytest.raises(PrtError, match="positive"):
        window.weights("hann", 3, 0)
    with pytest.raises(PrtError, match=">= 0"):
        window.weights("heat", 3, -1)


def test_windows_commute_with_rotation(rng):
    c = rng.normal(size=(25, 3))
    q = axis_angle_to_quat([0.3, -1, 2], 1.1)
    for kind, param in (("hann", None), ("lanczos", 3), ("heat", 0.02)):
        a, _ = window.window(shrot.rotate(c, q), kind, param)
        b, info = window.window(c, kind, param)
        np.testing.assert_allclose(a, shrot.rotate(b, q), atol=1e-13)
        assert len(info.weights) == 5


def sun_coeffs(order=10):
    """A cap of half-angle 0.2 toward (0, 1, 1)/sqrt 2 on a dim sky: strong ringing."""
    s = np.array([0.0, 1.0, 1.0]) / math.sqrt(2)
    c = 50 * zonal.directional(zonal.disc(order, 0.2), s)
    c[0] += 0.1 * 2 * math.sqrt(math.pi)
    return np.repeat(c[:, None], 3, axis=1)


def test_heat_window_obeys_the_minimum_principle():
    """min over the sphere of the heat-filtered lighting never decreases with t."""
    c = sun_coeffs()
    Y = sh.evaluate(sampling.spherical_fibonacci(8192), 10)
    mins = [(Y @ window.window(c, "heat", t)[0]).min() for t in (0, 1e-3, 3e-3, 1e-2, 3e-2, 0.1)]
    assert mins[0] < 0
    assert all(b >= a for a, b in zip(mins[:-1], mins[1:], strict=True))


def test_auto_window_is_the_weakest_non_negative_one():
    c = sun_coeffs()
    out, info = window.window(c, "auto")
    assert info.kind == "auto" and info.param > 0
    Y = sh.evaluate(sampling.spherical_fibonacci(max(4096, 64 * 100)), 10)
    assert (Y @ out).min() >= 0
    # weaker by more than the search's relative precision (1e-3) -> negative somewhere
    # (found by the independent search below, not by a fixed point set)
    weaker, _ = window.window(c, "heat", info.param * (1 - 3e-3))
    assert oracle_minimum(weaker[:, 0]) < 0
    # already non-negative lighting is left alone
    pos = np.zeros((9, 3))
    pos[0] = 1.0
    pos[3] = 0.1
    out, info = window.window(pos, "auto")
    assert info.param == 0.0 and np.array_equal(out, pos)
    with pytest.raises(PrtError, match="mean is negative"):
        window.window(-pos, "auto")


def oracle_minimum(c, n=200_000, starts=24):
    """Independent minimum of sum_i c_i y_i (C,) over the sphere: a dense Fibonacci set
    (spacing ~0.008 rad, a twentieth of a lobe at order 10, unlike the search's cube
    lattice), then scipy's Nelder–Mead in (theta, phi) from its lowest distinct points."""
    from scipy.optimize import minimize

    order = layout.order_of(c.shape[0])
    d = sampling.spherical_fibonacci(n)
    f = projection.reconstruct(c, d)  # in row blocks: bounded memory
    y = np.empty(order * order)

    def g(x):
        s = math.sin(x[0])
        basis.eval_into(s * math.cos(x[1]), s * math.sin(x[1]), math.cos(x[0]), order, y)
        return float(y @ c)

    best = f.min()
    chosen = []
    for i in np.argsort(f):
        if len(chosen) == starts:
            break
        if any(d[i] @ d[j] > math.cos(0.3 / order) for j in chosen):
            continue  # same basin as an earlier start
        chosen.append(i)
        x0 = [math.acos(np.clip(d[i, 2], -1, 1)), math.atan2(d[i, 1], d[i, 0])]
        r = minimize(g, x0, method="Nelder-Mead",
                     options={"xatol": 1e-10, "fatol": 1e-15, "maxiter": 2000})
        best = min(best, r.fun)
    return best


def suns(order, rng):
    """Three caps of different sizes and colours on a dim sky: isolated negative lobes."""
    c = np.zeros((order * order, 3))
    for rad, gain in ((0.15, [40, 30, 10]), (0.3, [5, 8, 12]), (0.08, [200, 0, 90])):
        s = rng.normal(size=3)
        s /= np.linalg.norm(s)
        c += zonal.directional(zonal.disc(order, rad), s)[:, None] * np.array(gain)
    c[0] += 0.05 * 2 * math.sqrt(math.pi)
    return c


def test_cube_lattice_covering_radius(rng):
    """Every direction lies within pi / (2 sqrt(2) m) of the (6, m, m) lattice."""
    m = 5
    lat = minimum.cube_lattice(m).reshape(-1, 3)
    np.testing.assert_allclose(np.linalg.norm(lat, axis=1), 1, rtol=1e-15)
    d = random_dirs(rng, 20000)
    far = np.arccos(np.clip((d @ lat.T).max(axis=1), -1, 1)).max()
    assert 0.5 * math.pi / (2 * m) < far <= math.pi / (2 * math.sqrt(2) * m)


def test_values_kernel_matches_py_func_and_sh(rng):
    pts = random_dirs(rng, 12).reshape(3, 4, 3)
    cc = rng.normal(size=(3, 16))
    a, b = np.empty((3, 4)), np.empty((3, 4))
    minimum._values_kernel(pts, cc, 4, a)
    minimum._values_kernel.py_func(pts, cc, 4, b)
    ref = np.einsum("psc,pc->ps", sh.evaluate(pts.reshape(-1, 3), 4).reshape(3, 4, 16), cc)
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-14)
    np.testing.assert_allclose(a, ref, rtol=0, atol=1e-13)


def test_sphere_minimum_matches_an_independent_search(rng, monkeypatch):
    """The lattice + Newton minimum equals a dense-set + Nelder–Mead minimum. Newton with
    central differences of step h = 1e-3 of the lattice spacing has a gradient error
    O(h^2 max|D^3 f|), which moves the minimum's value only by its square: far below the
    tolerance 1e-10 max|f|; Nelder–Mead (xatol 1e-10) is as good at a non-degenerate
    minimum. The returned direction must carry the returned value."""
    c = suns(8, rng)
    val, where = minimum.sphere_minimum(c)
    scale = np.abs(sh.evaluate(sampling.spherical_fibonacci(4096), 8) @ c).max()
    for k in range(3):
        ref = oracle_minimum(c[:, k])
        assert ref < 0
        assert abs(val[k] - ref) <= 1e-10 * scale
        assert abs(sh.evaluate(where[k][None], 8)[0] @ c[:, k] - val[k]) <= 1e-13 * scale
    monkeypatch.setattr(minimum, "CACHE_BYTES", 8 * 64 * 100)  # lattice basis in blocks
    np.testing.assert_array_equal(minimum.sphere_minimum(c)[0], val)


@pytest.mark.parametrize("order", [5, 10])
def test_auto_window_is_non_negative_everywhere_and_weakest(order, rng):
    """On the independent search, the auto window's lighting is >= -1e-9 of its mean
    (c_00 y_00) in every channel, while a window 3x the search's relative precision (1e-3)
    weaker goes negative. Cases: the zonal sun (a ring-shaped, degenerate minimum) and
    three coloured suns (isolated minima, a different t per channel, the largest wins)."""
    for c in (sun_coeffs(order), suns(order, rng)):
        out, info = window.window(c, "auto")
        weaker, _ = window.window(c, "heat", info.param * (1 - 3e-3))
        mins = [oracle_minimum(out[:, k], starts=8) for k in range(3)]
        mean = out[0] / (2 * math.sqrt(math.pi))
        assert all(mins[k] >= -1e-9 * mean[k] for k in range(3)), (mins, mean)
        assert min(oracle_minimum(weaker[:, k], starts=8) for k in range(3)) < 0


def test_irradiance_matches_ramamoorthi_hanrahan(rng):
    """E(n) from E_lm = A_l L_lm against R&H 2001 eq. 13 with c1..c5 = 0.429043,
    0.511664, 0.743125, 0.886227, 0.247708. Those constants are rounded to 6 decimals
    (|error| <= 5e-7 each) and multiply |L_i| |monomial| <= |L_i| (|x|,|y|,|z| <= 1), so
    the tolerance is 5e-7 * (|L22| + 2|L20| + |L00| + 2 sum|L2m'| + 2 sum|L1m|)."""
    c1, c2, c3, c4, c5 = 0.429043, 0.511664, 0.743125, 0.886227, 0.247708
    L = rng.normal(size=9)
    n = random_dirs(rng, 500)
    E = sh.evaluate(n, 3) @ window.irradiance(L)
    x, y, z = n.T
    L00, L1m1, L10, L11, L2m2, L2m1, L20, L21, L22 = L
    rh = (c1 * L22 * (x * x - y * y) + c3 * L20 * z * z + c4 * L00 - c5 * L20
          + 2 * c1 * (L2m2 * x * y + L21 * x * z + L2m1 * y * z)
          + 2 * c2 * (L11 * x + L1m1 * y + L10 * z))
    a = np.abs(L)
    tol = 5e-7 * (a[8] + 2 * a[6] + a[0] + 2 * (a[4] + a[5] + a[7]) + 2 * (a[1] + a[2] + a[3]))
    assert np.abs(E - rh).max() <= tol


def test_irradiance_by_hemisphere_quadrature(rng):
    """Order 8 (bands with A_4, A_6 of the general formula): E(n) equals the integral of
    L(w) max(n.w, 0) over the hemisphere about n, by Gauss–Legendre in cos(theta) x
    uniform phi, exact for the degree-8 polynomial integrand (1e-12)."""
    order = 8
    L = rng.normal(size=order * order)
    t, wt = np.polynomial.legendre.leggauss(12)
    t, wt = 0.5 * (t + 1), 0.5 * wt  # cos(theta) in [0, 1]
    nphi = 24
    phi = 2 * math.pi * (np.arange(nphi) + 0.5) / nphi
    for n in random_dirs(rng, 5):
        u = np.cross(n, [1.0, 0, 0] if abs(n[0]) < 0.9 else [0, 1.0, 0])
        u /= np.linalg.norm(u)
        v = np.cross(n, u)
        T, P = np.meshgrid(t, phi, indexing="ij")
        s = np.sqrt(1 - T * T)
        d = (s * np.cos(P))[..., None] * u + (s * np.sin(P))[..., None] * v + T[..., None] * n
        w = (wt[:, None] * np.ones(nphi)) * (2 * math.pi / nphi) * T
        ref = np.sum(w * (sh.evaluate(d.reshape(-1, 3), order) @ L).reshape(T.shape))
        got = sh.evaluate(n[None], order)[0] @ window.irradiance(L)
        assert abs(got - ref) < 1e-12 * (1 + abs(ref))


def test_constant_radiance_gives_pi_irradiance():
    """White furnace: radiance 1 everywhere -> E = pi, so (rho / pi) E = rho."""
    env = envmap.from_array(np.ones((32, 64, 3)), "latlong")
    E = window.irradiance(envmap.project(env, 4))
    e = sh.evaluate(random_dirs(np.random.default_rng(0), 50), 4) @ E
    np.testing.assert_allclose(e, math.pi, rtol=1e-12)
