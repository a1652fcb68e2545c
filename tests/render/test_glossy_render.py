"""Per-pixel glossy shading in images: exact highlights on a two-triangle plane (no
Gouraud artefacts), the per-(pixel, vertex) folding, rotating light and view together
around a sphere, and a scene mixing diffuse and glossy objects."""

import math

import numpy as np
import pytest
from support import project, unit_sphere

from prt.geometry.camera import Camera
from prt.kinds.glossy import GlossyTransfer, brdf_coefficients
from prt.render.renderer import Renderer
from prt.sh import phong

SPEC = np.array([0.6, 0.5, 0.4])
DIFF = np.array([0.1, 0.2, 0.3])


def sky(d):
    x, y, z = d[:, 0], d[:, 1], d[:, 2]
    b = 1.0 + 0.8 * y + 0.5 * x + 0.3 * x * z
    return np.stack([b, 0.9 * b, 1.1 * b], axis=1)


def sky_coefficients(order):
    return project(sky, order)


def unshadowed(normals, order, exponent, spec=SPEC):
    """Every vertex glossy with M = I (an unoccluded surface)."""
    V, C = len(normals), order * order
    return GlossyTransfer(np.zeros((V, C), np.float32),
                          np.broadcast_to(np.eye(C, dtype=np.float32), (V, C, C)).copy(),
                          np.arange(V, dtype=np.int32), normals.astype(np.float32),
                          np.broadcast_to(spec, (V, 3)).astype(np.float32),
                          np.full(V, exponent, np.float32))


def test_a_two_triangle_plane_has_its_exact_highlight():
    """Four vertices could not carry a highlight by interpolation; per pixel it is exact:
    every pixel equals the quadrature of the BRDF at its own view direction."""
    P = np.array([[-1.0, 0.0, -1.0], [1.0, 0.0, -1.0], [1.0, 0.0, 1.0], [-1.0, 0.0, 1.0]])
    F = np.array([[0, 2, 1], [0, 3, 2]])
    N = np.tile([0.0, 1.0, 0.0], (4, 1))
    cam = Camera(origin=(0.0, 0.8, 1.6), target=(0.0, 0.0, -0.2), up=(0.0, 1.0, 0.0),
                 vfov=50.0, width=20, height=14)
    order, e = 5, 30.0
    r = Renderer(cam, P, F, unshadowed(N, order, e), np.broadcast_to(DIFF, (4, 3)), spp=1,
                 normals=N)
    img = r.frame(sky_coefficients(order))
    _, dirs = cam.rays(1)
    hit = r.vbuffer.prim.reshape(-1) >= 0
    assert hit.mean() > 0.5
    n = np.tile([0.0, 1.0, 0.0], (int(hit.sum()), 1))
    g = brdf_coefficients(n, -dirs[hit], np.broadcast_to(DIFF, n.shape),
                          np.broadcast_to(SPEC, n.shape), np.full(len(n), e), order)
    want = np.einsum("pic,ic->pc", g, sky_coefficients(order))
    np.testing.assert_allclose(img.reshape(-1, 3)[hit], want, rtol=1e-5, atol=1e-6)
    # and the highlight is really there: the brightest pixel is much brighter than the
    # Gouraud blend of the four corner vertices could make it
    corners = r.vertex_radiance(sky_coefficients(order))
    assert want[:, 0].max() > 1.1 * corners[:, 0].max()


def test_pixels_fold_samples_into_one_weight_per_vertex(rng):
    """The folded (pixel, vertex) weights give the per-sample sum exactly (to rounding)."""
    P, F = unit_sphere(2)
    cam = Camera(origin=(0.3, 0.4, 3.0), target=(0.0, 0.0, 0.0), up=(0.0, 1.0, 0.0),
                 vfov=40.0, width=24, height=20)
    order, e = 4, 10.0
    data = unshadowed(P, order, e)
    data.matrix = (data.matrix + 0.05 * rng.normal(size=data.matrix.shape)).astype(np.float32)
    r = Renderer(cam, P, F, data, np.full((len(P), 3), 0.2), spp=4, normals=P)
    light = sky_coefficients(order)
    img = r.frame(light)
    # the same sum, sample by sample, in numpy
    LT = np.einsum("gij,jc->gic", data.matrix.astype(np.float64), light)
    _, dirs = cam.rays(4)
    prim = r.vbuffer.prim.reshape(-1)
    u, v = r.vbuffer.u.reshape(-1).astype(float), r.vbuffer.v.reshape(-1).astype(float)
    s = np.flatnonzero(prim >= 0)
    w = np.stack([1 - u[s] - v[s], u[s], v[s]], axis=1)
    corners = F[prim[s]]
    n = np.einsum("sq,sqk->sk", w, P[corners])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    g = brdf_coefficients(n, -dirs[s], np.full((len(s), 3), 0.2),
                          np.broadcast_to(SPEC, (len(s), 3)), np.full(len(s), e), order)
    want = np.zeros((24 * 20, 3))
    np.add.at(want, s // 4, np.einsum("sq,sqic,sic->sc", w, LT[corners], g) / 4)
    np.testing.assert_allclose(img.reshape(-1, 3), want, rtol=2e-5, atol=2e-6)


def test_rotating_light_and_camera_about_a_sphere_leaves_the_image(rng):
    P, F = unit_sphere(4)
    order = 5
    light = sky_coefficients(order)
    base = Camera(origin=(0.0, 0.0, 3.2), target=(0.0, 0.0, 0.0), up=(0.0, 1.0, 0.0),
                  vfov=40.0, width=48, height=48)
    a = Renderer(base, P, F, unshadowed(P, order, 16.0), np.full(3, 0.2), spp=4, normals=P)
    img_a = a.frame(light)
    angle = math.radians(70.0)
    R = np.array([[math.cos(angle), 0.0, math.sin(angle)], [0.0, 1.0, 0.0],
                  [-math.sin(angle), 0.0, math.cos(angle)]])
    cam = Camera(origin=tuple(R @ base.origin), target=(0.0, 0.0, 0.0), up=(0.0, 1.0, 0.0),
                 vfov=40.0, width=48, height=48)
    b = Renderer(cam, P, F, unshadowed(P, order, 16.0), np.full(3, 0.2), spp=4, normals=P)
    img_b = b.frame(light, rotation=R)
    inner = (a.vbuffer.alpha == 1) & (b.vbuffer.alpha == 1)
    diff = img_a[inner] - img_b[inner]
    # the only difference is the tessellation the two views see (a level-4 icosphere)
    assert np.sqrt(np.mean(diff ** 2)) / np.sqrt(np.mean(img_a[inner] ** 2)) < 2e-3
    # a real dependence on the view: without rotating the light the image changes
    img_c = b.frame(light)
    assert np.abs(img_c[inner] - img_a[inner]).max() > 0.05 * img_a[inner].max()


def test_brdf_is_reciprocal(rng):
    n = np.tile([0.0, 0.0, 1.0], (500, 1))
    wi, wo = rng.normal(size=(500, 3)), rng.normal(size=(500, 3))
    wi[:, 2], wo[:, 2] = np.abs(wi[:, 2]), np.abs(wo[:, 2])
    wi /= np.linalg.norm(wi, axis=1, keepdims=True)
    wo /= np.linalg.norm(wo, axis=1, keepdims=True)
    a = phong.brdf(n, wi, wo, DIFF, SPEC, 17.0)
    np.testing.assert_allclose(a, phong.brdf(n, wo, wi, DIFF, SPEC, 17.0), rtol=1e-12)
    assert a.max() > 2 * a.min()


@pytest.mark.parametrize("spp", [1, 4])
def test_mixed_scene_diffuse_part_is_the_gouraud_image(spp, rng):
    """Diffuse vertices of a glossy transfer render exactly as with their vector
    transfer; the glossy object's pixels carry the per-pixel light."""
    P, F = unit_sphere(2)
    Q = P * 0.5 + [1.2, 0.0, 0.0]
    positions = np.vstack([P, Q])
    faces = np.vstack([F, F + len(P)]).astype(np.int32)
    normals = np.vstack([P, P])
    order = 3
    vec = (0.5 * rng.random((len(positions), 9))).astype(np.float32)
    g = unshadowed(P, order, 8.0)
    rows = np.concatenate([np.arange(len(P)), np.full(len(P), -1)]).astype(np.int32)
    data = GlossyTransfer(vec, g.matrix, rows, g.normals, g.specular, g.exponent)
    cam = Camera(origin=(0.6, 0.3, 4.0), target=(0.6, 0.0, 0.0), up=(0.0, 1.0, 0.0),
                 vfov=40.0, width=40, height=24)
    alb = np.full((len(positions), 3), 0.4)
    light = sky_coefficients(order)
    img = Renderer(cam, positions, faces, data, alb, spp=spp, normals=normals).frame(light)
    ref = Renderer(cam, positions, faces, vec, alb, spp=spp).frame(light)
    r = Renderer(cam, positions, faces, vec, alb, spp=spp)
    prim = r.vbuffer.prim
    only_diffuse = np.all((prim >= len(F)) | (prim == -1), axis=2) & np.any(prim >= 0, axis=2)
    glossy_px = np.all((prim >= 0) & (prim < len(F)), axis=2)
    assert only_diffuse.sum() > 20 and glossy_px.sum() > 20
    np.testing.assert_allclose(img[only_diffuse], ref[only_diffuse], rtol=1e-6, atol=1e-7)
    assert not np.allclose(img[glossy_px], ref[glossy_px], rtol=0.05)


def test_banded_glossy_render_is_the_whole_frame(rng):
    """Glossy pixels folded band by band give the untiled frame bit for bit."""
    from types import SimpleNamespace

    from prt.render import tiles

    P, F = unit_sphere(3)
    cam = Camera(origin=(0.2, 0.5, 3.0), target=(0.0, 0.0, 0.0), up=(0.0, 1.0, 0.0),
                 vfov=40.0, width=30, height=27)
    data = SimpleNamespace(positions=P, faces=F, coeffs=unshadowed(P, 4, 12.0),
                           albedo=np.full((len(P), 3), 0.3, np.float32), normals=P,
                           twins=None, kind="glossy", order=4)
    light = sky_coefficients(4)
    whole = Renderer.from_transfer(data, cam, spp=4).frame(light)
    banded, _, _ = tiles.render(data, cam, light, spp=4, rows=4)
    np.testing.assert_array_equal(banded, whole)
