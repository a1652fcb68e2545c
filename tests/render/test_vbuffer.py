"""prt.render.vbuffer: primary-ray buffer, barycentric interpolation, box filter and coverage."""

import math

import numpy as np
import pytest

from prt.errors import PrtError
from prt.geometry.camera import Camera
from prt.geometry.raycast import RayScene
from prt.render.vbuffer import VisibilityBuffer, _resolve_kernel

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


def test_resolve_kernel_matches_py_func(rng):
    Hh, Ww, S, V = 3, 4, 4, 5
    prim = rng.integers(-1, 3, (Hh, Ww, S)).astype(np.int32)
    u = rng.random((Hh, Ww, S)).astype(np.float32) * 0.5
    w = rng.random((Hh, Ww, S)).astype(np.float32) * 0.5
    faces = rng.integers(0, V, (3, 3)).astype(np.int32)
    vals = rng.random((V, 3)).astype(np.float32)
    for bg in (rng.random((1, 1, 3)).astype(np.float32),
               rng.random((Hh, Ww, 3)).astype(np.float32)):
        a = np.empty((Hh, Ww, 3), np.float32)
        b = np.empty((Hh, Ww, 3), np.float32)
        _resolve_kernel(prim, u, w, faces, vals, bg, a)
        _resolve_kernel.py_func(prim, u, w, faces, vals, bg, b)
        np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-7)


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
