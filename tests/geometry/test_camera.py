"""The pinhole camera (prt.geometry.camera) follows CONVENTIONS.md (Mitsuba 3 perspective, fov_axis = y)."""

import math

import numpy as np
import pytest

from prt.errors import PrtError
from prt.geometry.camera import Camera


def test_axes_and_pixel_formula():
    cam = Camera(origin=(0, 0, 5), target=(0, 0, 0), up=(0, 1, 0), vfov=60, width=8, height=4)
    f, r, u = cam.basis()
    np.testing.assert_allclose([f, r, u], [[0, 0, -1], [1, 0, 0], [0, 1, 0]], atol=1e-15)
    o, d = cam.rays()
    assert o.shape == d.shape == (32, 3)
    d = d.reshape(4, 8, 3)
    s = math.tan(math.radians(30))
    for i, j in [(0, 0), (3, 7), (1, 5)]:
        x = (2 * (j + 0.5) / 8 - 1) * s * 8 / 4
        y = (1 - 2 * (i + 0.5) / 4) * s
        ref = np.array([x, y, -1.0]) / math.sqrt(x * x + y * y + 1)
        np.testing.assert_allclose(d[i, j], ref, atol=1e-15)
    assert d[0, 0, 1] > 0 and d[0, 0, 0] < 0  # row 0 is the top, column 0 the left
    np.testing.assert_allclose(np.linalg.norm(d, axis=-1), 1.0, atol=1e-15)


def test_vertical_fov_spans_the_image_edges():
    cam = Camera((0, 0, 0), (0, 0, -1), vfov=50, width=1, height=1001)
    _, d = cam.rays()
    # the outermost pixel centres sit half a pixel inside the +-vfov/2 edges
    top = math.degrees(math.atan2(d[0, 1], -d[0, 2]))
    expect = math.degrees(math.atan((1 - 1 / 1001) * math.tan(math.radians(25))))
    assert abs(top - expect) < 1e-12


def test_supersampling_is_stratified():
    """4 spp puts the samples at the centres of the 2x2 sub-pixel grid."""
    cam = Camera((0, 1, 3), (0, 1, 0), vfov=40, width=5, height=3)
    _, d4 = cam.rays(4)
    f, r, u = cam.basis()
    s = math.tan(math.radians(20))
    # back to continuous pixel coordinates (row, column) on the image plane
    x = (d4 @ r) / (d4 @ f)
    y = (d4 @ u) / (d4 @ f)
    col = ((x / (s * 5 / 3)) + 1) / 2 * 5
    row = (1 - y / s) / 2 * 3
    rc = np.stack([row, col], axis=-1).reshape(3, 5, 4, 2)
    ii, jj = np.meshgrid(np.arange(3), np.arange(5), indexing="ij")
    frac = rc - np.stack([ii, jj], axis=-1)[:, :, None, :]
    expect = np.array([[0.25, 0.25], [0.25, 0.75], [0.75, 0.25], [0.75, 0.75]])
    np.testing.assert_allclose(frac, np.broadcast_to(expect, frac.shape), atol=1e-12)


@pytest.mark.parametrize("kw, msg", [
    (dict(origin=(0, 0, 0), target=(0, 0, 0)), "target equals origin"),
    (dict(origin=(0, 0, 0), target=(0, 1, 0)), "parallel"),
    (dict(origin=(0, 0, 0), target=(0, 0, 1), vfov=180), "vfov"),
    (dict(origin=(0, 0, 0), target=(0, 0, 1), width=0), "size"),
    (dict(origin=(0, float("nan"), 0), target=(0, 0, 1)), "finite"),
])
def test_bad_cameras(kw, msg):
    with pytest.raises(PrtError, match=msg):
        Camera(**kw)
