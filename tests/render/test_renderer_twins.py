"""Double-sided surfaces in the renderer: twin faces shade the back of a traced face.

A double-sided sheet is stored as in ``prt.geometry.world.with_twins``: the top layer (vertices
0..3, faces wound counter-clockwise seen from +y) is traced, the twin layer (vertices
4..7 at the same positions, faces (a', c', b')) is not. The transfer is built by hand,
so no precomputation is involved.
"""

import math

import numpy as np
import pytest

from prt.errors import PrtError
from prt.geometry.camera import Camera
from prt.geometry.mesh import face_areas
from prt.geometry.raycast import RayScene
from prt.geometry.twins import TwinLayer
from prt.render.renderer import Renderer
from prt.render.vbuffer import BACK, VisibilityBuffer, _backface_kernel

W, H = 16, 12
# Straight above and straight below the sheet y = 0; 90 degrees vertical field of view at
# distance 2 sees |x| <= 8/3, |z| <= 2, well inside the 20 x 20 sheet, so every sample hits.
ABOVE = Camera(origin=(0.1, 2.0, 0.2), target=(0.1, 0.0, 0.2), up=(0.0, 0.0, -1.0),
               vfov=90.0, width=W, height=H)
BELOW = Camera(origin=(0.1, -2.0, 0.2), target=(0.1, 0.0, 0.2), up=(0.0, 0.0, -1.0),
               vfov=90.0, width=W, height=H)

# Lighting L_00 = pi and albedo 1 give L_o = (1/pi) * T_00 * pi = T_00: the image shows
# the hand-built transfer value itself.
LIGHT = np.array([[math.pi] * 3])


def _sheet(top, bottom, double_sided=True):
    """Positions (8, 3), faces (4 or 2, 3), transfer (8, 1), face_twin, n_traced.

    ``top`` and ``bottom`` are (4,) transfer values of the top and twin vertices.
    """
    s = 10.0
    p = np.array([[-s, 0, s], [s, 0, s], [s, 0, -s], [-s, 0, -s]], float)  # CCW from +y
    f = np.array([[0, 1, 2], [0, 2, 3]], np.int32)
    assert np.all(np.cross(p[1] - p[0], p[2] - p[0]) @ [0, 1, 0] > 0)
    positions = np.concatenate([p, p])
    coeffs = np.concatenate([top, bottom]).astype(np.float32)[:, None]
    if not double_sided:
        return positions, f, coeffs, None, None
    twin = (f + 4)[:, [0, 2, 1]]
    faces = np.concatenate([f, twin]).astype(np.int32)
    face_twin = np.array([2, 3, 0, 1], np.int32)
    return positions, faces, coeffs, face_twin, 2


def _render(cam, positions, faces, coeffs, face_twin, n_traced, spp=4):
    twins = None if face_twin is None else TwinLayer(face_twin, n_traced)
    r = Renderer(cam, positions, faces, coeffs, np.ones(3), spp=spp, twins=twins)
    assert np.all(r.vbuffer.alpha == 1.0)
    return r, r.frame(LIGHT)


def test_camera_above_sees_the_top_and_below_sees_the_twin_exactly():
    A, B = 0.75, 0.25  # exact in float32, and (1/pi) * t * pi rounds back to t
    args = _sheet(np.full(4, A), np.full(4, B))
    r, top = _render(ABOVE, *args)
    assert r.scene.n_faces == 2  # the twins are not traced
    assert np.all(r.vbuffer.prim < 2)
    np.testing.assert_array_equal(top, np.float32(A))
    r, bottom = _render(BELOW, *args)
    assert np.all(r.vbuffer.prim >= 2)  # every sample moved onto a twin face
    np.testing.assert_array_equal(bottom, np.float32(B))


def test_twin_barycentrics_follow_the_reversed_winding():
    # Transfer linear in position on each layer (different on the two sides) is
    # interpolated exactly (Gouraud on a plane), so each pixel of the 2 x 2 stratified
    # grid (symmetric about the pixel centre) equals the field at the centre ray's hit.
    # A wrong remap (u, v not swapped) would read the field at a mirrored point.
    def f_top(x, z):
        return 1.0 + 0.03 * x - 0.02 * z

    def f_bottom(x, z):
        return 0.5 - 0.04 * x + 0.01 * z

    p = _sheet(np.zeros(4), np.zeros(4))[0][:4]
    args = list(_sheet(f_top(p[:, 0], p[:, 2]), f_bottom(p[:, 0], p[:, 2])))
    for cam, field in ((ABOVE, f_top), (BELOW, f_bottom)):
        r, img = _render(cam, *args)
        o, d = cam.rays(1)
        t = -o[:, 1] / d[:, 1]
        hit = o + t[:, None] * d  # centre ray on y = 0
        expect = field(hit[:, 0], hit[:, 2]).reshape(H, W)
        # float32 barycentrics (~1e-7 relative) on values <= 1.4, then float32 output.
        for c in range(3):
            np.testing.assert_allclose(img[..., c], expect, rtol=0, atol=2e-6)
    # The swap itself, sample by sample: the twin's (v, u) on (a', c', b') is the same
    # point as the original's (u, v) on (a, b, c), vertex for vertex.
    positions, faces, _, face_twin, _ = args
    vb_top = VisibilityBuffer.trace(BELOW, RayScene(positions, faces[:2]), spp=4)
    vb = r.vbuffer
    np.testing.assert_array_equal(vb.prim, face_twin[vb_top.prim])
    np.testing.assert_array_equal(vb.u, vb_top.v)
    np.testing.assert_array_equal(vb.v, vb_top.u)


def test_single_sided_back_is_black_and_covers_the_background():
    # Documented behaviour (prt.render.vbuffer): the back of a one-sided face reflects nothing,
    # as in the precompute's bounce gathering and Mitsuba's one-sided diffuse BSDF; it
    # still hides the background.
    positions, faces, coeffs, _, _ = _sheet(np.full(4, 0.75), np.full(4, 0.25), False)
    r = Renderer(BELOW, positions, faces, coeffs, np.ones(3), spp=4)
    assert np.all(r.vbuffer.prim == BACK)
    assert np.all(r.vbuffer.alpha == 1.0)
    img = r.frame(LIGHT, background=None)
    np.testing.assert_array_equal(img, np.float32(0.0))
    # Same with twin arrays that are all -1; and from above the front shows as usual.
    r2 = Renderer(BELOW, positions, faces, coeffs, np.ones(3), spp=4,
                  twins=TwinLayer(np.full(2, -1), 2))
    np.testing.assert_array_equal(r2.frame(LIGHT), img)
    r3 = Renderer(ABOVE, positions, faces, coeffs, np.ones(3), spp=4)
    np.testing.assert_array_equal(r3.frame(LIGHT), np.float32(0.75))


def test_transfer_without_twin_fields_renders_as_before():
    # A TransferData-like object without a twin layer (twins None) and kind.
    class Data:
        twins = None
        kind = None

    d = Data()
    d.positions, d.faces, d.coeffs, _, _ = _sheet(np.full(4, 0.75), np.zeros(4), False)
    d.albedo = np.ones((8, 3), np.float32)
    r = Renderer.from_transfer(d, ABOVE, spp=1)
    assert r.scene.n_faces == 2
    np.testing.assert_array_equal(r.frame(LIGHT), np.float32(0.75))


def test_twin_kernel_matches_py_func(rng):
    positions, faces, _, face_twin, _ = _sheet(np.zeros(4), np.zeros(4))
    n = 500
    prim = rng.integers(-1, 2, n).astype(np.int32)
    u = rng.random(n).astype(np.float32)
    v = rng.random(n).astype(np.float32)
    d = rng.normal(size=(n, 3))
    outs = []
    for fn in (_backface_kernel, _backface_kernel.py_func):
        a, b, c = prim.copy(), u.copy(), v.copy()
        fn(a, b, c, d, face_areas(positions, faces[:2])[1], face_twin)
        outs.append((a, b, c))
    for x, y in zip(*outs, strict=True):
        np.testing.assert_array_equal(x, y)
    back = (prim >= 0) & (d[:, 1] > 0)  # normal +y: rays going up hit the back
    np.testing.assert_array_equal(outs[0][0], np.where(back, face_twin[prim], prim))
    np.testing.assert_array_equal(outs[0][1], np.where(back, v, u))


@pytest.mark.parametrize("kw, match", [
    ({"face_twin": np.full(3, -1, np.int32), "n_traced_faces": 3},
     "twin layer has 3 faces, the mesh 4"),
    ({"face_twin": np.array([2, 3, 0, 9])}, "face_twin entries"),
    ({"n_traced_faces": 0}, "n_traced_faces must be in"),
    ({"n_traced_faces": 5}, "n_traced_faces must be in"),
])
def test_bad_twin_input(kw, match):
    positions, faces, coeffs, face_twin, n = _sheet(np.zeros(4), np.zeros(4))
    args = {"face_twin": face_twin, "n_traced_faces": n} | kw
    with pytest.raises(PrtError, match=match):
        twins = TwinLayer(args["face_twin"], args["n_traced_faces"])
        Renderer(ABOVE, positions, faces, coeffs, np.ones(3), spp=1, twins=twins)


def test_reused_scene_must_hold_only_the_traced_faces():
    positions, faces, coeffs, face_twin, n = _sheet(np.zeros(4), np.zeros(4))
    with pytest.raises(PrtError, match="ray scene has 4 faces"):
        Renderer(ABOVE, positions, faces, coeffs, np.ones(3), spp=1,
                 scene=RayScene(positions, faces), twins=TwinLayer(face_twin, n))
