"""Double-sided surfaces as two one-sided layers (twin vertices and faces).

The lighting is L(w) = 1 + K y (K = 0.8): positive, bright above, dim below, and of
degree 1, so it is exactly band-limited to order 2 and sum_i T_i L_i is the integral of
L V cos for any transfer (no SH truncation error). Over a hemisphere about +Y or -Y:

    E_up   = int_(y>0) (1 + K y) y dw  = pi + K 2 pi / 3,
    E_down = int_(y<0) (1 + K y) (-y) dw = pi - K 2 pi / 3,

since int_(y>0) y dw = pi and int_(y>0) y^2 dw = 2 pi / 3.
"""

import math

import numpy as np
import pytest
from support import gauss_sphere, scene_mesh
from support.reference_tracer import ReferenceTracer

from prt import sh
from prt.geometry import mesh as meshmod
from prt.geometry.world import SceneMesh, with_twins
from prt.settings import TransferSettings
from prt.shading.shade import shade
from prt.transfer import compute as transfer
from prt.transfer import estimators, plan

K = 0.8
E_UP = math.pi + K * 2 * math.pi / 3
E_DOWN = math.pi - K * 2 * math.pi / 3


def sky(d):
    """L(w) = 1 + K y, grey (N, 3)."""
    return np.repeat((1.0 + K * d[:, 1])[:, None], 3, axis=1)


def light_coeffs(order):
    d, w = gauss_sphere(order + 2, 2 * order + 4)  # exact for a degree-1 map
    return sh.evaluate(d, order).T @ (w[:, None] * sky(d))


def sheets(parts):
    """SceneMesh of horizontal grids (center, size, res, albedo (3,), double_sided)."""
    return scene_mesh([(*meshmod.ground_plane(c, size, res), rho, two)
                       for c, size, res, rho, two in parts])


def irradiance(coeffs, L):
    """E = sum_i T_i L_i per vertex (first channel), (V,)."""
    T = coeffs if coeffs.ndim == 2 else coeffs[:, :, 0]
    return T.astype(np.float64) @ L[:, 0]


def test_lone_sheet_top_and_underside_see_their_own_hemispheres():
    """A double-sided sheet above nothing: its top vertices see the bright upper
    hemisphere (E_up), its twin vertices the dim lower one (E_down); with nothing to
    hit, interreflection adds nothing. No ray is blocked, so the control-variate
    estimator returns the closed form exactly: the tolerance is float32 rounding of
    the stored coefficients (a few 1e-7 relative)."""
    m = sheets([([0, 0, 0], [2, 2], 4, [0.6, 0.6, 0.6], True)])
    n = 25  # (4 + 1)**2 vertices per layer
    assert m.positions.shape[0] == 2 * n
    L = light_coeffs(2)
    want = np.r_[np.full(n, E_UP), np.full(n, E_DOWN)]
    for mode in ("unshadowed", "shadowed", "interreflected"):
        res = transfer.compute(m, TransferSettings(order=2, mode=mode, samples=64, bounces=2, seed=1))
        np.testing.assert_allclose(irradiance(res.coeffs, L), want, rtol=2e-6)
    # outgoing radiance rho / pi E differs by a factor E_up / E_down = 4.2 between sides
    rad = shade(np.ascontiguousarray(res.coeffs), L, m.albedo)
    np.testing.assert_allclose(rad[:n], 0.6 * E_UP / math.pi, rtol=2e-6)
    np.testing.assert_allclose(rad[n:], 0.6 * E_DOWN / math.pi, rtol=2e-6)


def test_twin_gather_remaps_barycentrics():
    """A ray hitting the back of a traced face gathers the twin face's vertices with the
    weights of the same point: one floor vertex under a one-triangle double-sided
    ceiling whose twin vertices carry distinct transfers. The bounce row must put
    weight (1-u-v, u, v) of the hit on twins of (a, b, c); checked through linearity:
    the bounce from twin transfers equal to the x, z coordinates of their positions
    gives (1/S) sum over hits of the hit point's x, z."""
    tri = np.array([[-3.0, 1.0, -3.0], [0.0, 1.0, 5.0], [4.0, 1.0, -2.0]])
    # wind it so the normal points up (+Y): the floor below sees its back
    f = np.array([[0, 1, 2]])
    if np.cross(tri[1] - tri[0], tri[2] - tri[0])[1] < 0:
        f = f[:, ::-1]
    P = np.vstack([tri, [[0.3, 0.0, -0.2]]])
    Nrm = np.vstack([np.tile([0, 1.0, 0], (3, 1)), [[0, 1.0, 0]]])
    # vertex 3 is a lone floor point (no face): it only casts rays
    mesh = with_twins(SceneMesh(P, Nrm, f, np.full((4, 3), 1.0, np.float32),
                                np.zeros(4, np.int32), np.array([True])))
    S = 256
    O, D = plan.vertex_rays(mesh, 3, 4, S, seed=0)
    from prt.geometry.raycast import RayScene

    hits = RayScene(mesh.positions, mesh.faces[:1]).intersect(O, D)
    got = hits.prim >= 0
    assert 20 < np.count_nonzero(got) < S
    hp = O[got].astype(np.float64) + hits.t[got, None].astype(np.float64) * D[got]
    want = hp[:, [0, 2]].sum(axis=0) / S
    twins = mesh.faces[1]
    assert sorted(twins) == [4, 5, 6]
    # the kernel's rows for the floor vertex, applied to x, z of the twin vertices
    fn = np.cross(P[f[0, 1]] - P[f[0, 0]], P[f[0, 2]] - P[f[0, 0]])[None]
    indptr = np.empty(2, np.int64)
    cols = np.empty(3 * S, np.int32)
    vals = np.empty(3 * S)
    slot = np.full(len(mesh.positions), -1, np.int64)
    nnz = estimators._hit_rows_kernel(hits.prim, hits.u, hits.v, D, mesh.faces, fn,
                                    mesh.twins.face_twin.astype(np.int64), np.full(S, 1.0 / S),
                                    np.ones(S), 3, slot,
                                    indptr, cols,
                                    vals)
    assert set(cols[:nnz]) <= {4, 5, 6}
    row = vals[:nnz] @ mesh.positions[cols[:nnz]][:, [0, 2]]
    # float32 barycentrics and hit distances: ~1e-6 of the coordinates (|x| <= 5)
    np.testing.assert_allclose(row, want, atol=2e-5)


@pytest.fixture(scope="module")
def two_sheets():
    # a single-sided floor and, above it, a smaller double-sided sheet
    floor = ([0, 0, 0], [4, 4], 16, [0.5, 0.7, 0.3], False)
    sheet = ([0, 0.5, 0], [2, 2], 8, [0.9, 0.6, 0.4], True)
    return sheets([floor, sheet])


def test_bounce_from_the_underside_matches_the_path_tracer(two_sheets):
    """Floor points under the sheet receive the light its underside reflects (dim lower
    sky plus the floor's own bounce), not the light its bright top reflects. PRT
    (order 2, exact for this sky) against the independent path tracer, 2 bounces."""
    m = two_sheets
    n_floor, n_sheet = 17 * 17, 9 * 9
    order, samples, bounces = 2, 1024, 2
    res = transfer.compute(m, TransferSettings(order=order, mode="interreflected", samples=samples,
                                               bounces=bounces, seed=3))
    direct = transfer.compute(m, TransferSettings(order=order, mode="shadowed", samples=samples, seed=3))
    L = light_coeffs(order)
    rad = shade(np.ascontiguousarray(res.coeffs), L, m.albedo)
    fl = m.positions[:n_floor]
    r = np.linalg.norm(fl[:, [0, 2]], axis=1)
    probe = [int(np.argmin(np.abs(r - t) + 10 * (np.abs(fl[:, 2]) > 1e-9)))
             for t in (0.0, 0.5, 1.25, 2.0)]
    under = n_floor + n_sheet + np.array([0, 4 * 9 + 4])  # twin vertices: corner, centre
    top = n_floor + 4 * 9 + 4
    probe = np.array(probe + list(under) + [top])
    Ft = m.faces[:m.twins.n_traced]
    tracer = ReferenceTracer(m.positions, Ft, m.albedo[Ft[:, 0]], m.double_sided[:len(Ft)])
    n_ref = 40000
    ref = tracer.radiance(m.positions[probe], m.normals[probe], m.albedo[probe], sky,
                          n_ref, bounces, seed=5)
    # Error budget. The tracer's samples rho * L_in lie in [0, 1.8] (rho <= 1, L <= 1.8,
    # and bounced light is dimmer), so their standard deviation is at most 0.9 and
    # 4 sigma of the mean is 4 * 0.9 / sqrt(n_ref) = 0.018. PRT's stratified estimates
    # are far tighter than iid (its direct part is exact where nothing is blocked),
    # and the barycentric interpolation of transfer over 0.25-wide cells costs about
    # 1% of the radiance (measured: at most 1.4% in all, 0.005 absolute): 2% of scale.
    scale = np.max(ref, axis=1, keepdims=True)
    tol = 4 * 0.9 / math.sqrt(n_ref) + 0.02 * scale
    err = np.abs(rad[probe] - ref)
    assert np.all(err < tol), np.c_[rad[probe], ref, err / scale]
    # not vacuous: under the sheet the bounce light is a large part of the answer, and
    # the underside's own transfer (dim) differs from the top's (bright) several times
    # over, so gathering from the wrong side would be far off
    E_dir = irradiance(direct.coeffs, L)
    E_all = irradiance(res.coeffs, L)
    assert E_all[probe[0]] > 1.3 * E_dir[probe[0]]
    assert E_dir[top] > 3 * E_dir[under[1]]
