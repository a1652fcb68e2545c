"""prt.render.vbuffer: primary-ray buffer, barycentric interpolation, box filter and coverage."""

import math

import numpy as np
import pytest

from prt.errors import PrtError
from prt.geometry.camera import Camera
from prt.geometry.raycast import RayScene
from prt.render.vbuffer import VisibilityBuffer

# A camera at z = 2 looking down -z with a 90 degree vertical field of view: the plane
# z = 0 is seen with image coordinates x, y in [-2 W/H, 2 W/H] x [-2, 2] world units
# (tan 45 = 1, distance 2), and the ray through image point (x, y) hits (2x, 2y, 0).
W, H = 8, 6
CAM = Camera(origin=(0, 0, 2), target=(0, 0, 0), vfov=90.0, width=W, height=H)


def _quad(x0, x1, y0, y1):
    """Two CCW triangles covering [x0, x1] x [y0, y1] in the plane z = 0 (facing +z)."""
    v = np.array([[x0, y0, 0], [x1, y0, 0], [x1, y1, 0], [x0, y1, 0]], float)
    f = np.array([[0, 1, 2], [0, 2, 3]], np.int32)
    return v, f


def _pixel_x(j):
    """World x on z = 0 of column j's boundaries and centre: 2 * (2 j / W - 1) * W / H."""
    return 2.0 * (2.0 * j / W - 1.0) * W / H


def test_linear_field_is_reproduced_at_pixel_centres():
    # Values linear in position are interpolated exactly; the hit point is linear in the
    # image coordinates for a plane, and the 2x2 stratified grid is symmetric about the
    # pixel centre, so each pixel equals the field at its centre ray's hit.
    v, f = _quad(-10, 10, -10, 10)
    vb = VisibilityBuffer.trace(CAM, RayScene(v, f), spp=4)
    assert vb.shape == (H, W) and vb.spp == 4
    assert np.all(vb.alpha == 1.0)
    field = np.stack([v[:, 0], v[:, 1], 1.0 + 0.0 * v[:, 0]], axis=1).astype(np.float32)
    img = vb.resolve(f, field)
    d = vb.directions
    hit = CAM.origin + d * (2.0 / -d[..., 2:3])  # centre ray meets z = 0
    # Embree's float32 barycentrics on a 20-unit quad: ~1e-6 relative of 10 units.
    np.testing.assert_allclose(img[..., 0], hit[..., 0], atol=2e-5)
    np.testing.assert_allclose(img[..., 1], hit[..., 1], atol=2e-5)
    np.testing.assert_allclose(img[..., 2], 1.0, atol=1e-6)


def test_coverage_of_an_edge_through_pixel_centres():
    # The quad's left edge runs through the centres of column 3, so with a 2x2 grid (sub
    # samples at 1/4 and 3/4 of the pixel) exactly half of that column's samples hit;
    # columns left of it see none, right of it all. 16 spp (4x4) gives the same 1/2.
    x_edge = _pixel_x(3.5)
    v, f = _quad(x_edge, 50, -50, 50)
    scene = RayScene(v, f)
    for spp in (4, 16):
        vb = VisibilityBuffer.trace(CAM, scene, spp=spp)
        expect = np.zeros(W)
        expect[3] = 0.5
        expect[4:] = 1.0
        expect = np.broadcast_to(expect, (H, W))
        np.testing.assert_array_equal(vb.alpha, expect)
        img = vb.resolve(f, np.full((4, 3), 2.0, np.float32), background=(1.0, 0.0, 0.5))
        # pixel = alpha * 2 + (1 - alpha) * background
        np.testing.assert_allclose(img[..., 0], 2 * expect + (1 - expect) * 1.0, rtol=1e-6)
        np.testing.assert_allclose(img[..., 1], 2 * expect, rtol=1e-6)
        np.testing.assert_allclose(img[..., 2], 2 * expect + (1 - expect) * 0.5, rtol=1e-6)


def test_background_image_and_miss_everywhere():
    v, f = _quad(100, 101, 100, 101)  # out of view
    vb = VisibilityBuffer.trace(CAM, RayScene(v, f), spp=1)
    assert np.all(vb.prim == -1) and np.all(vb.alpha == 0)
    bg = np.random.default_rng(1).random((H, W, 3)).astype(np.float32)
    np.testing.assert_array_equal(vb.resolve(f, np.ones((4, 3), np.float32), bg), bg)


def test_directions_are_the_camera_pixel_centres():
    v, f = _quad(-1, 1, -1, 1)
    vb = VisibilityBuffer.trace(CAM, RayScene(v, f), spp=4)
    _, d = CAM.rays(1)
    np.testing.assert_array_equal(vb.directions, d.reshape(H, W, 3))
    # centre of the image looks along -z; the top-left pixel's direction is up-left
    assert vb.directions[0, 0, 0] < 0 and vb.directions[0, 0, 1] > 0
    assert math.isclose(np.linalg.norm(vb.directions[2, 5]), 1.0, rel_tol=1e-12)


def _direct(prim, u, v, faces, vals, bg):
    """The docstring's formula sample by sample in float64: (1/spp) sum over hit samples
    of the barycentric blend of their face's vertex values, plus (misses / spp) times
    the background; BACK samples cover the pixel and add nothing."""
    H, W, S = prim.shape
    bg = np.broadcast_to(np.asarray(bg, np.float64).reshape(-1, bg.shape[-2], 3)
                         if bg.ndim == 3 else bg, (H, W, 3))
    out = np.zeros((H, W, 3))
    for i in range(H):
        for j in range(W):
            for s in range(S):
                f = prim[i, j, s]
                if f == -1:
                    out[i, j] += bg[i, j] / S
                elif f >= 0:
                    b = np.array([1.0 - u[i, j, s] - v[i, j, s], u[i, j, s], v[i, j, s]])
                    out[i, j] += b @ vals[faces[f]].astype(np.float64) / S
    return out


def test_pixel_weights_equal_the_per_sample_formula(rng):
    """The folded weights (each pixel's distinct vertices) give the per-sample formula
    to float32 rounding, with misses, BACK samples, shared vertices within a pixel, flat
    and image backgrounds; and the frame kernel equals its Python form."""
    from prt.render.vbuffer import BACK, PixelWeights, _apply_kernel

    Hh, Ww, S, V = 5, 6, 4, 7
    prim = rng.integers(BACK, 4, (Hh, Ww, S)).astype(np.int32)
    u = rng.random((Hh, Ww, S)).astype(np.float32) * 0.5
    v = rng.random((Hh, Ww, S)).astype(np.float32) * 0.5
    faces = rng.integers(0, V, (4, 3)).astype(np.int32)
    faces[0] = (2, 2, 5)  # a degenerate face: two corners on one vertex
    vals = rng.random((V, 3)).astype(np.float32)
    vb = VisibilityBuffer(prim, u, v, 4, np.zeros((Hh, Ww, 3)))
    pw = PixelWeights(vb, faces)
    assert (prim == BACK).any() and (prim == -1).any()
    for bg in (rng.random(3).astype(np.float32), rng.random((Hh, Ww, 3)).astype(np.float32)):
        img = pw.apply(vals, bg)
        want = _direct(prim, u, v, faces, vals, bg.reshape(1, 1, 3) if bg.ndim == 1 else bg)
        np.testing.assert_allclose(img, want, rtol=2e-6, atol=1e-7)
        np.testing.assert_array_equal(vb.resolve(faces, vals, bg), img)
        a = np.empty((Hh, Ww, 3), np.float32)
        bg3 = np.ascontiguousarray(bg.reshape(1, 1, 3) if bg.ndim == 1 else bg)
        _apply_kernel.py_func(pw._ptr, pw._vert, pw._w, pw._miss, vals, bg3, a)
        np.testing.assert_allclose(a, img, rtol=1e-6, atol=1e-7)
    # at most 3 S pairs per pixel, each vertex once
    counts = np.diff(pw._ptr)
    assert counts.max() <= 3 * S and pw.nbytes > 0
    for p in range(Hh * Ww):
        ids = pw._vert[pw._ptr[p]:pw._ptr[p + 1]]
        assert len(set(ids.tolist())) == len(ids)


def test_bad_input():
    v, f = _quad(-1, 1, -1, 1)
    vb = VisibilityBuffer.trace(CAM, RayScene(v, f), spp=1)
    vals = np.ones((4, 3), np.float32)
    with pytest.raises(PrtError, match="faces"):
        vb.resolve(f.astype(np.int64), vals)
    with pytest.raises(PrtError, match="outside"):
        vb.resolve(np.array([[0, 1, 2], [0, 2, 9]], np.int32), vals)
    with pytest.raises(PrtError, match="vertex values"):
        vb.resolve(f, vals.astype(np.float64))
    with pytest.raises(PrtError, match="background"):
        vb.resolve(f, vals, background=np.zeros((2, 2, 3)))
    with pytest.raises(PrtError, match="NaN"):
        vb.resolve(f, vals, background=(np.nan, 0, 0))
    with pytest.raises(PrtError, match="spp must be an integer in 1..256"):
        VisibilityBuffer.trace(CAM, RayScene(v, f), spp=0)
    with pytest.raises(PrtError, match="face ids"):
        VisibilityBuffer(np.full((1, 1, 1), 5, np.int32), np.zeros((1, 1, 1), np.float32),
                         np.zeros((1, 1, 1), np.float32), 2, np.zeros((1, 1, 3)))
