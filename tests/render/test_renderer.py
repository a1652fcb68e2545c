"""prt.render.renderer end to end against closed forms: white furnace and Ramamoorthi–Hanrahan.

The transfer is the analytic unshadowed one, T_i(v) = A_l y_i(n_v) with A_l the
clamped-cosine eigenvalues (prt.sh.zonal), so no precomputation is involved and every
number below is a closed form.
"""

import math

import numpy as np
import pytest
import trimesh
from support import gauss_sphere, unit_sphere, unshadowed

from prt import sh
from prt.errors import PrtError
from prt.geometry.camera import Camera
from prt.geometry.rotation import axis_angle_to_quat, quat_to_matrix
from prt.lighting import envmap
from prt.render.background import Background
from prt.render.renderer import Renderer, fit_order
from prt.sh import zonal

CAM = Camera(origin=(0.0, 0.0, 3.2), target=(0.0, 0.0, 0.0), vfov=45.0, width=64, height=48)
ALBEDO = np.array([0.8, 0.5, 0.25])


def _sphere(subdivisions=4):
    """The exact unit sphere (positions are normals) and its longest edge."""
    v, f = unit_sphere(subdivisions)
    edges = v[f[:, [1, 2, 0]]] - v[f]
    return v, f, float(np.linalg.norm(edges, axis=2).max())


# A degree-2 polynomial environment L(w) = a + b.w + w^T S w (S symmetric, positive
# everywhere for these values), in three colours.
_A = np.array([1.0, 0.7, 0.4])
_B = np.array([[0.3, -0.1, 0.05], [0.2, 0.25, -0.1], [-0.15, 0.1, 0.3]])  # (channel, xyz)
_S = np.array([[[0.2, 0.05, 0.0], [0.05, -0.1, 0.1], [0.0, 0.1, 0.3]],
               [[0.1, 0.0, 0.1], [0.0, 0.2, 0.0], [0.1, 0.0, -0.1]],
               [[-0.1, 0.1, 0.0], [0.1, 0.1, 0.05], [0.0, 0.05, 0.2]]])


def _poly_env(w):
    return (_A + w @ _B.T + np.einsum("ni,cij,nj->nc", w, _S, w))


def _poly_coeffs(order=3):
    """Exact SH radiance coefficients (Gauss product rule, exact for degree <= 7)."""
    d, wt = gauss_sphere(8, 16)
    return sh.evaluate(d, order).T @ (wt[:, None] * _poly_env(d))


def _rh_irradiance(n):
    """E(n) = int L(w) max(n.w, 0) dw in closed form (Ramamoorthi & Hanrahan 2001).

    Split L into bands: constant a + tr(S)/3 (eigenvalue pi), linear b.w (2 pi / 3),
    traceless quadratic w^T S0 w (pi / 4).
    """
    tr = np.trace(_S, axis1=1, axis2=2)
    S0 = _S - tr[:, None, None] / 3.0 * np.eye(3)
    return (math.pi * (_A + tr / 3.0) + 2.0 * math.pi / 3.0 * (n @ _B.T)
            + math.pi / 4.0 * np.einsum("ni,cij,nj->nc", n, S0, n))


def _sample_normals(r, positions):
    """Unit sphere normal at every visibility-buffer sample hit (H, W, spp, 3)."""
    vb = r.vbuffer
    f = r.faces[np.maximum(vb.prim, 0)]
    u = vb.u[..., None].astype(np.float64)
    v = vb.v[..., None].astype(np.float64)
    p = (1 - u - v) * positions[f[..., 0]] + u * positions[f[..., 1]] + v * positions[f[..., 2]]
    return p / np.linalg.norm(p, axis=-1, keepdims=True)


def test_polynomial_oracle_matches_sh_formula():
    # The closed form agrees with sum_l A_l L_lm y_lm(n) on the exact coefficients.
    n = gauss_sphere(5, 9)[0]
    L = _poly_coeffs()
    A = zonal.clamped_cosine(3)[[0, 1, 1, 1, 2, 2, 2, 2, 2]]
    np.testing.assert_allclose(sh.evaluate(n, 3) @ (A[:, None] * L), _rh_irradiance(n),
                               atol=1e-12)


def test_white_furnace_sphere():
    v, f, _ = _sphere(3)
    r = Renderer(CAM, v, f, unshadowed(v), np.ones(3), spp=4)
    L = np.zeros((9, 3))
    L[0] = math.sqrt(4.0 * math.pi)  # constant radiance 1
    img = r.frame(L)  # black background
    alpha = r.vbuffer.alpha
    assert alpha.min() == 0.0 and alpha.max() == 1.0 and (alpha > 0).sum() > 400
    # pixel = alpha * 1 + (1 - alpha) * 0, to float32 accuracy
    np.testing.assert_allclose(img, np.repeat(alpha[..., None], 3, axis=2), atol=2e-6)


def test_sphere_matches_ramamoorthi_hanrahan_at_every_covered_pixel():
    v, f, e = _sphere(4)
    r = Renderer(CAM, v, f, unshadowed(v), ALBEDO, spp=4)
    img = r.frame(_poly_coeffs(order=3))
    full = r.vbuffer.alpha == 1.0
    assert full.sum() > 1000
    n = _sample_normals(r, v)
    expect = (ALBEDO / math.pi * _rh_irradiance(n.reshape(-1, 3))).reshape(n.shape)
    expect = expect.mean(axis=2)
    # Derived bound. Per channel E(x) = c + x^T Q0 x + q.x with Q0 = (pi/4) S0 traceless
    # and q = (2 pi / 3) b. Gouraud shading of a flat triangle with unit-sphere vertices
    # x_k at the hit p = sum b_k x_k gives sum b_k E(x_k) = E(p) + sum b_k (x_k-p)^T Q0
    # (x_k-p), and sum b_k |x_k - p|^2 = 1 - |p|^2. The true value is E(p/|p|);
    # E(p) - E(p/|p|) = (|p|^2 - 1) p^TQ0p/|p|^2 + (|p| - 1) q.p/|p|. With 1 - |p| <=
    # 1 - |p|^2 <= e^2 (e the longest edge): |error| <= rho/pi e^2 (2 |Q0|_2 + |q|),
    # plus float32 rounding (1e-5).
    tr = np.trace(_S, axis1=1, axis2=2)
    bound = []
    for c in range(3):
        Q0 = math.pi / 4.0 * (_S[c] - tr[c] / 3.0 * np.eye(3))
        q = 2.0 * math.pi / 3.0 * _B[c]
        bound.append(ALBEDO[c] / math.pi * e * e * (2 * np.linalg.norm(Q0, 2)
                                                     + np.linalg.norm(q)) + 1e-5)
    err = np.abs(img[full] - expect[full])
    assert np.all(err <= np.array(bound)), (err.max(axis=0), bound)
    # and the bound is not vacuous: the error is well below the signal
    assert np.all(np.array(bound) < 0.1 * expect[full].min(axis=0))


def _cube():
    """Unit cube with unwelded faces (flat normals), CCW outward, as 12 triangles."""
    m = trimesh.creation.box(extents=(1.4, 1.4, 1.4))
    f = np.asarray(m.faces)
    v = np.asarray(m.vertices)[f].reshape(-1, 3)
    faces = np.arange(len(v), dtype=np.int32).reshape(-1, 3)
    n = np.repeat(np.asarray(m.face_normals), 3, axis=0)
    return v, faces, n


def test_flat_faces_are_exact_under_rotated_lighting():
    # A cube has one normal per side, so interpolation is exact and every pixel whose
    # samples all hit one side equals rho/pi E(R^-1 n_side) to float32 accuracy: the
    # lighting rotated by R, L'(w) = L(R^-1 w), has irradiance E'(n) = E(R^-1 n).
    v, faces, n = _cube()
    cam = Camera(origin=(2.5, 2.0, 3.0), target=(0, 0, 0), vfov=40.0, width=48, height=40)
    r = Renderer(cam, v, faces, unshadowed(n), ALBEDO, spp=4)
    q = axis_angle_to_quat([1.0, 2.0, -0.5], 1.1)
    R = quat_to_matrix(q)
    img = r.frame(_poly_coeffs(), rotation=q, background=Background("color", (9, 9, 9)))
    prim = r.vbuffer.prim
    face_n = n[faces[:, 0]]
    # a side's id: its axis-aligned normal encoded as one integer
    side = np.where(prim >= 0, (np.round(face_n[np.maximum(prim, 0)] @ [1, 3, 9])).astype(int),
                    -99)
    one = (prim >= 0).all(axis=2) & (side == side[..., :1]).all(axis=2)
    assert one.sum() > 300
    pn = face_n[prim[..., 0]][one]
    expect = ALBEDO / math.pi * _rh_irradiance(pn @ R)  # rows: R^-1 n = R^T n
    np.testing.assert_allclose(img[one], expect, rtol=2e-6, atol=2e-6)
    # the three visible sides really differ
    assert len(np.unique(side[one][:, 0])) == 3
    # misses show the flat colour
    assert np.all(img[r.vbuffer.alpha == 0] == 9.0)


def test_backgrounds(rng):
    v, f, _ = _sphere(2)
    r = Renderer(CAM, v, f, unshadowed(v), ALBEDO, spp=1)
    L = _poly_coeffs(order=3)
    q = axis_angle_to_quat([0.0, 1.0, 0.0], 0.7)
    miss = r.vbuffer.alpha == 0
    d = r.vbuffer.directions
    # SH background: the reconstruction of the rotated lighting toward each direction,
    # i.e. the polynomial L(R^-1 d) itself (band-limited to order 3, so exact).
    img = r.frame(L, rotation=q, background=Background("sh"))
    Rm = quat_to_matrix(q)
    expect = _poly_env(d[miss] @ Rm)
    np.testing.assert_allclose(img[miss], expect, rtol=1e-5, atol=1e-5)
    # envmap background: the lat-long pixels looked up at R^-1 d
    pix = rng.random((16, 32, 3)).astype(np.float32)
    m = envmap.from_array(pix, "latlong")
    img = r.frame(L, rotation=q, background=Background("envmap", envmaps=(m,)))
    np.testing.assert_allclose(img[miss], envmap.lookup(m, d[miss] @ Rm), rtol=1e-6)
    # two maps cross-faded
    m2 = envmap.from_array(2 * pix, "latlong")
    img = r.frame(L, background=Background("envmap", envmaps=(m, m2)), weights=[0.25, 0.75])
    np.testing.assert_allclose(img[miss], 1.75 * envmap.lookup(m, d[miss]), rtol=1e-5)
    # flat colour
    img = r.frame(L, background=Background.parse("0.1,0.2,0.3"))
    np.testing.assert_allclose(img[miss], np.broadcast_to([0.1, 0.2, 0.3], img[miss].shape),
                               rtol=1e-6)


def test_timings_and_reuse():
    v, f, _ = _sphere(2)
    r = Renderer(CAM, v, f, unshadowed(v), ALBEDO, spp=1)
    out = np.empty((48, 64, 3), np.float32)
    L = _poly_coeffs()
    assert r.frame(L, out=out) is out
    assert set(r.timings) == {"shade", "background", "interpolate"}
    assert all(t >= 0 for t in r.timings.values())


def test_fit_order():
    L = np.arange(27.0).reshape(9, 3)
    np.testing.assert_array_equal(fit_order(L, 4), L[:4])
    padded = fit_order(L[:4], 9)
    np.testing.assert_array_equal(padded[:4], L[:4])
    assert np.all(padded[4:] == 0)
    with pytest.raises(PrtError):
        fit_order(np.zeros((5, 3)), 9)
    with pytest.raises(PrtError):
        fit_order(np.zeros((9,)), 9)


@pytest.mark.parametrize("text, match", [("purple", "background"), ("1,2", "background"),
                                         ("envmap", "envmaps must hold an environment map")])
def test_background_parse_errors(text, match):
    with pytest.raises(PrtError, match=match):
        Background.parse(text)


@pytest.mark.parametrize("dtype", [np.float32, np.float16])
@pytest.mark.parametrize("per_channel", [False, True])
def test_renderer_shades_its_packed_transfer_like_the_plain_array(rng, dtype, per_channel):
    """The transfer is packed once at construction (prt.shading.shade.prepare) and every frame's
    vertex radiance equals prt.shading.shade.shade on the plain array bit for bit."""
    from prt.shading.shade import PackedTransfer, shade

    v, f, _ = _sphere(2)
    T = unshadowed(v)
    if per_channel:
        T = np.stack([T, 0.5 * T, 0.25 * T], axis=2)
    T = T.astype(dtype)
    r = Renderer(CAM, v, f, T, ALBEDO, spp=1)
    assert isinstance(r.transfer, PackedTransfer) and r.transfer.shape == T.shape
    assert r.transfer.dtype == dtype
    L = rng.standard_normal((9, 3))
    want = shade(T, L, ALBEDO)
    np.testing.assert_array_equal(r.vertex_radiance(L).view(np.uint32), want.view(np.uint32))


def test_renderer_rejects_mismatched_inputs():
    v, f, _ = _sphere(1)
    with pytest.raises(PrtError, match="positions"):
        Renderer(CAM, v[:-1], f, unshadowed(v), ALBEDO)
    with pytest.raises(PrtError):
        Renderer(CAM, v, f, unshadowed(v)[:, :8], ALBEDO).frame(np.zeros((9, 3)))


def test_background_kernels_match_py_func(rng):
    from prt.render.background import _inverse_rotate_kernel, _sh_background_kernel

    Y = rng.standard_normal((7, 9)).astype(np.float32)
    L = rng.standard_normal((9, 3))
    a, b = np.zeros((7, 3), np.float32), np.zeros((7, 3), np.float32)
    _sh_background_kernel(Y, L, a)
    _sh_background_kernel.py_func(Y, L, b)
    np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(a, Y.astype(np.float64) @ L, rtol=1e-5, atol=1e-5)
    d = rng.standard_normal((5, 3))
    R = quat_to_matrix(axis_angle_to_quat([1.0, -1.0, 2.0], 0.8))
    c, e = np.empty_like(d), np.empty_like(d)
    _inverse_rotate_kernel(d, R, c)
    _inverse_rotate_kernel.py_func(d, R, e)
    np.testing.assert_allclose(c, e, rtol=1e-15)
    np.testing.assert_allclose(c, d @ R, rtol=1e-12)  # rows of R^T d


def _spot_map(d, height=64):
    """Lat-long map of radiance 0.05 with a bright cap of 12 degrees about unit d."""
    from prt.lighting.layout import latlong_directions

    dirs = latlong_directions(height, 2 * height)
    pix = np.full((height, 2 * height, 3), 0.05, np.float32)
    pix[dirs @ d > math.cos(math.radians(12.0))] = 50.0
    return envmap.from_array(pix, "latlong")


@pytest.mark.parametrize("rotate", [False, True])
def test_a_light_spot_lands_where_the_conventions_say(rotate):
    # A spot toward +x lights the sphere's +x side, which this camera (at +z looking at
    # the origin, right vector +x) shows at the right limb. Rotating the lighting by
    # R = 90 degrees about -y moves the spot to R (+x) = +z: the sphere's brightest
    # point is then the one facing the camera, at the image centre. This ties together
    # the lat-long layout, the SH projection, the rotation direction and the camera.
    v, f, _ = _sphere(3)
    cam = Camera(origin=(0, 0, 3.0), target=(0, 0, 0), vfov=45.0, width=63, height=47)
    r = Renderer(cam, v, f, unshadowed(v, order=5), np.ones(3), spp=1)
    light = envmap.project(_spot_map(np.array([1.0, 0.0, 0.0])), 5)
    q = axis_angle_to_quat([0.0, -1.0, 0.0], math.pi / 2) if rotate else None
    img = r.frame(light, rotation=q)[..., 0]
    i, j = np.unravel_index(np.argmax(img), img.shape)
    hit = r.vbuffer.prim[..., 0] >= 0
    cols = np.nonzero(hit[23])[0]
    if rotate:
        assert abs(i - 23) <= 1 and abs(j - 31) <= 1
    else:
        # the lit side: the maximum lies on the right limb of the sphere's disc
        assert abs(i - 23) <= 2 and j >= cols.max() - 2
