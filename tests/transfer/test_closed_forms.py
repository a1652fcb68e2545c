"""prt.transfer against closed forms: the cosine lobe, a convex sphere, a closed box, a
sphere on a plane (form factor), an integrating sphere (geometric series), energy.

Radiance at a vertex under constant light L = 1 is (rho / pi) T . L with only
L_00 = 2 sqrt(pi) non-zero, i.e. rho T_00 2 sqrt(pi) / pi; the irradiance is
E = T_00 2 sqrt(pi).

Monte Carlo tolerances. The estimators average S cosine-distributed samples; for iid
samples the standard error of an estimate of integral V cos g dw is
sigma = sqrt((pi^2 E_cos[(V g)^2] - I^2) / S). prt's stratified per-vertex lattices do
better than iid (the measured errors below are ~0.1-0.6 sigma), so bounds of 3 to 4 iid
sigmas are conservative yet still ~100 times tighter than the effects they guard (a
false self-shadow or a missing occluder changes T by O(1)).
"""

import math

import numpy as np
import pytest
import trimesh
from support import gauss_sphere, integrating_sphere, scene_mesh

from prt import sh
from prt.geometry import mesh as meshmod
from prt.settings import TransferSettings
from prt.transfer import compute as transfer
from prt.transfer import sampler

SQRT_PI = math.sqrt(math.pi)


def radiance_const(coeffs, albedo):
    """Outgoing radiance under constant white light L = 1: (rho/pi) T_00 2 sqrt(pi)."""
    T00 = coeffs[:, 0] if coeffs.ndim == 2 else coeffs[:, 0, 0]
    return albedo * T00 * 2.0 * SQRT_PI / math.pi


def _cosine_second_moment(normals, order):
    """E_cos[y_i^2] = (1/pi) integral max(n.w, 0) y_i(w)^2 dw, (V, C), by quadrature."""
    d, w = gauss_sphere(96, 192)
    Y = sh.evaluate(d, order)
    cos = np.maximum(normals @ d.T, 0.0)
    return (cos * w) @ (Y * Y) / math.pi


def test_unshadowed_closed_form_matches_quadrature():
    """Independent check of the closed form: direct quadrature of max(n.w,0) y_i(w).
    The product Gauss rule is not exact across the terminator kink; with 256 nodes in
    cos(theta) the error is ~1e-4."""
    normals = np.array([[0, 0, 1.0], [0.36, 0.48, 0.8], [0, -1, 0.0], [-0.6, 0, 0.8]])
    d, w = gauss_sphere(128, 256)
    Y = sh.evaluate(d, 5)
    ref = (np.maximum(normals @ d.T, 0.0) * w) @ Y
    np.testing.assert_allclose(sampler.unshadowed(normals, 5), ref, atol=3e-4)
    # and the first coefficient is pi y00 for every normal
    np.testing.assert_allclose(sampler.unshadowed(normals, 5)[:, 0], SQRT_PI / 2, rtol=1e-14)


def test_unshadowed_monte_carlo_converges_at_least_like_one_over_sqrt_n(rng):
    normals = rng.normal(size=(200, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    order = 5
    exact = sampler.unshadowed(normals, order)
    m2 = _cosine_second_moment(normals, order)
    sigma_iid = np.sqrt(np.maximum(math.pi ** 2 * m2 - exact ** 2, 0.0))  # times 1/sqrt(S)
    errs = {}
    for S in (64, 256, 1024):
        mc = sampler.unshadowed_mc(normals, order, S, seed=5)
        errs[S] = np.sqrt(np.mean((mc - exact) ** 2))
        # never worse than iid sampling would be, on average over vertices
        assert errs[S] <= np.sqrt(np.mean(sigma_iid ** 2) / S)
    # 16x the samples: 1/sqrt(N) would give 4x less error; stratification gives more
    assert errs[64] / errs[1024] >= 4.0, errs


def test_lone_convex_sphere_shadowed_equals_unshadowed():
    # the vertex *points* of a convex object see the whole sky (the face limit does not:
    # its own faces hide a sliver near the horizon, tests/transfer/test_face_limit.py)
    s = trimesh.creation.icosphere(3)
    m = scene_mesh([(s.vertices, s.faces, [0.8] * 3, False)])
    S, order = 128, 4
    res = transfer.compute(m, TransferSettings(order=order, mode="shadowed", samples=S, seed=2,
                                               vertex_transfer="point"))
    exact = sampler.unshadowed(m.normals, order)
    sigma = np.sqrt(np.maximum(math.pi ** 2 * _cosine_second_moment(m.normals, order)
                               - exact ** 2, 0.0) / S)
    err = np.abs(res.coeffs - exact)
    assert np.all(err <= 4 * sigma + 1e-6)
    # stronger: no ray was blocked (a convex object cannot shadow itself), so the
    # control-variate estimator returns the closed form up to float32 storage
    np.testing.assert_allclose(res.coeffs, exact, atol=2e-7)
    assert res.rays == len(m.positions) * S
    # with nothing hit, interreflection adds nothing either
    ir = transfer.compute(m, TransferSettings(order=order, mode="interreflected", samples=S, bounces=3,
                                              seed=2, vertex_transfer="point"))
    np.testing.assert_allclose(ir.coeffs, np.repeat(res.coeffs[:, :, None], 3, axis=2), atol=0)


@pytest.mark.parametrize("mode", ["shadowed", "interreflected"])
def test_floor_inside_a_closed_box_sees_nothing(mode):
    box = trimesh.creation.box()  # [-0.5, 0.5]^3, outward faces, single-sided
    fv, ff = meshmod.ground_plane([0.0, -0.45, 0.0], [0.6, 0.6], 4)
    m = scene_mesh([(box.vertices, box.faces, [0.9] * 3, False), (fv, ff, [0.9] * 3, False)])
    res = transfer.compute(m, TransferSettings(order=3, mode=mode, samples=64, bounces=2, seed=0))
    floor = m.object_id == 1
    # every ray is blocked: T is exactly zero (the free-ray sum over an empty set), and
    # the box's inner sides are the backs of single-sided faces: they reflect nothing
    assert np.all(res.coeffs[floor] == 0.0)
    assert np.all(res.coeffs[~floor][:, 0] > 0.0)  # the outside of the box is lit


def test_double_sided_back_faces_reflect_single_sided_do_not():
    """A floor under a ceiling whose normal points up (away from the floor): the floor
    sees the ceiling's back. Single-sided, that back is black; double-sided, it
    reflects with the transfer of the ceiling's twin (underside) vertices."""
    fv, ff = meshmod.ground_plane([0, 0, 0], [1, 1], 4)
    cv, cf = meshmod.ground_plane([0, 0.2, 0], [3, 3], 4)
    out = {}
    for two in (False, True):
        m = scene_mesh([(fv, ff, [0.5] * 3, False), (cv, cf, [0.5] * 3, two)])
        d = transfer.compute(m, TransferSettings(order=2, mode="shadowed", samples=64, seed=0)).coeffs
        ir = transfer.compute(m, TransferSettings(order=2, mode="interreflected", samples=64, bounces=1,
                                                  seed=0)).coeffs
        out[two] = (d, ir)
    floor = slice(0, len(fv))
    d, ir = out[False]
    np.testing.assert_array_equal(ir[floor, :, 0], d[floor])  # no bounce light
    d2, ir2 = out[True]
    np.testing.assert_array_equal(d2[:len(d)], d)  # occlusion is the same either way
    assert np.all(ir2[floor, 0, 0] > d2[floor, 0] + 0.1)


def test_sphere_on_a_plane_loses_the_spheres_form_factor():
    """A unit sphere touching a plane, constant white light: a plane point at distance
    r from the contact point has irradiance pi (1 - F), F = 1 / (1 + r^2)^(3/2), the
    form factor to the sphere. The mesh is an inscribed polyhedron: its occlusion lies
    between those of the spheres of its inradius a and of radius 1 (same centre), where
    F(a) = a^2 / (1 + r^2)^(3/2)."""
    s = trimesh.creation.icosphere(4)
    sphere = s.vertices + [0.0, 1.0, 0.0]
    pv, pf = meshmod.ground_plane([0, 0, 0], [8, 8], 16)  # vertices every 0.5
    m = scene_mesh([(sphere, s.faces, [1.0] * 3, False), (pv, pf, [1.0] * 3, False)])
    _, cr = meshmod.face_areas(s.vertices, s.faces)
    inradius = np.min(np.sum(s.vertices[s.faces[:, 0]] * cr, axis=1)
                      / np.linalg.norm(cr, axis=1))
    S = 4096
    res = transfer.compute(m, TransferSettings(order=3, mode="shadowed", samples=S, seed=0))
    E = res.coeffs[:, 0] * 2 * SQRT_PI
    for r in (0.5, 1.0, 1.5, 2.0, 3.0):
        i = len(sphere) + int(np.argmin(np.linalg.norm(pv - [r, 0, 0], axis=1)))
        F = 1.0 / (1.0 + r * r) ** 1.5
        lo, hi = math.pi * (1 - F), math.pi * (1 - inradius ** 2 * F)
        # iid standard error of pi * (fraction of free rays): pi sqrt(F (1 - F) / S)
        sigma = math.pi * math.sqrt(F * (1 - F) / S)
        assert lo - 3 * sigma <= E[i] <= hi + 3 * sigma, (r, E[i], lo, hi, sigma)


def test_integrating_sphere_follows_the_geometric_series():
    """Inside a sphere of albedo rho with an opening of area fraction f, under constant
    outside radiance L = 1, the wall radiance after b bounces is
    rho f sum_{k<=b} (rho (1 - f))^k, the limit rho f / (1 - rho (1 - f)).

    Checked at every wall vertex except the rim of the opening: there the vertex
    normal is averaged over faces on one side only and tilts toward the hole, a
    tessellation effect that grows with S (it is bias, not noise). Per-vertex bound:
    3 iid sigmas of the direct term, rho sqrt(f (1 - f) / S) (the bounce terms average
    over many hits and add far less noise); the mean over the ~550 interior vertices
    must match to 1% (measured 0.5%: the polyhedron is not a sphere)."""
    v, f, frac, rim = integrating_sphere()
    rho, S = 0.5, 1024
    m = scene_mesh([(v, f, [rho] * 3, False)])
    limit = rho * frac / (1 - rho * (1 - frac))
    sigma = rho * math.sqrt(frac * (1 - frac) / S)
    prev = None
    for b in range(4):
        res = transfer.compute(m, TransferSettings(order=3, mode="interreflected", samples=S, bounces=b,
                                                   seed=0))
        assert res.bounces == b and res.coeffs.shape == (len(v), 9, 3)
        L = radiance_const(res.coeffs, rho)[~rim]
        series = rho * frac * sum((rho * (1 - frac)) ** k for k in range(b + 1))
        assert np.all(np.abs(L - series) <= 3 * sigma), (b, np.abs(L - series).max(), sigma)
        assert abs(L.mean() / series - 1) < 0.01
        assert np.all(L <= limit + 3 * sigma)
        if prev is not None:
            term = rho * frac * (rho * (1 - frac)) ** b
            assert abs((L - prev).mean() / term - 1) < 0.01
            assert np.all(L >= prev)  # each bounce adds light
        prev = L
        # the three channels have equal albedo: identical results
        np.testing.assert_array_equal(res.coeffs[..., 0], res.coeffs[..., 2])


def test_integrating_sphere_tolerance_mode_reaches_the_limit():
    v, f, frac, rim = integrating_sphere()
    rho = 0.5
    m = scene_mesh([(v, f, [rho] * 3, False)])
    res = transfer.compute(m, TransferSettings(order=1, mode="interreflected", samples=512, tolerance=1e-4,
                                               seed=0))
    limit = rho * frac / (1 - rho * (1 - frac))
    # the n-th term is limit * (1 - q) q^n with q = rho (1 - f) = 0.45: about 11 bounces
    assert 8 <= res.bounces <= 16
    L = radiance_const(res.coeffs, rho)[~rim]
    assert abs(L.mean() / limit - 1) < 0.01


def test_tolerance_mode_stops_each_channel_at_its_own_bounce():
    """Channels are bounced together but converge separately: with albedo (0.2, 0.5,
    0.8) the ratio of successive terms q_c = rho_c (1 - f) differs, so the tolerance is
    reached after more bounces for brighter channels. Each channel must equal, bit for
    bit, the fixed-bounce result of its own bounce count (channels never mix), and the
    counts must grow with albedo, the largest being the bounces reported."""
    v, f, _, _ = integrating_sphere()
    m = scene_mesh([(v, f, [0.2, 0.5, 0.8], False)])
    st = TransferSettings(order=1, mode="interreflected", samples=64, seed=0)
    res = transfer.compute(m, st.override(tolerance=1e-3))
    fixed = [transfer.compute(m, st.override(bounces=b)).coeffs for b in range(res.bounces + 1)]
    counts = []
    for c in range(3):
        same = [b for b, x in enumerate(fixed) if np.array_equal(x[..., c], res.coeffs[..., c])]
        assert len(same) == 1, (c, same)
        counts.append(same[0])
    assert counts[0] < counts[1] < counts[2] == res.bounces, counts


def test_energy_no_vertex_brighter_than_the_environment_and_bounces_only_add():
    """White (rho = 1) sphere on a white plane under constant radiance 1: every vertex's
    radiance is <= 1 for every bounce count (exactly, up to float32 storage), and a
    further bounce never lowers it."""
    s = trimesh.creation.icosphere(2)
    pv, pf = meshmod.ground_plane([0, 0, 0], [4, 4], 8)
    m = scene_mesh([(s.vertices + [0, 1, 0], s.faces, [1.0] * 3, False),
                    (pv, pf, [1.0] * 3, False)])
    prev = None
    for b in range(4):
        res = transfer.compute(m, TransferSettings(order=2, mode="interreflected", samples=128, bounces=b,
                                                   seed=1))
        L = radiance_const(res.coeffs, 1.0)
        assert L.max() <= 1.0 + 1e-6
        if prev is not None:
            assert np.all(L >= prev - 1e-7)
            assert L.sum() > prev.sum()
        prev = L
