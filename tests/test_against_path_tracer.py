"""The whole PRT pipeline against an independent path tracer (support.reference_tracer).

The lighting is a positive polynomial of degree 2 in the direction, so it is exactly
band-limited to order 3: then sum_i T_i L_i equals the integral of L V cos for *any*
transfer function, and PRT at order >= 3 is exact up to its Monte Carlo and
tessellation error (SH truncation plays no part). The scene is a coloured sphere resting
on a coloured ground plane: contact shadows, self-occlusion of the plane and colour
bleeding between two objects.
"""

import math

import numpy as np
import pytest
from support import poly_sky, project, sphere_on_ground
from support.reference_tracer import ReferenceTracer

from prt.settings import TransferSettings
from prt.shading.shade import shade
from prt.transfer import compute as transfer
from prt.transfer import sampler

RHO_SPHERE = np.array([0.9, 0.5, 0.2])
RHO_GROUND = np.array([0.3, 0.8, 0.6])


sky = poly_sky  # bright zenith, coloured, positive, band-limited to order 3


@pytest.fixture(scope="module")
def scene():
    mesh, n_sphere = sphere_on_ground(3, 40, RHO_SPHERE, RHO_GROUND)
    sv, gv = mesh.positions[:n_sphere], mesh.positions[n_sphere:]
    A, F = mesh.albedo, mesh.faces
    face_albedo = A[F[:, 0]]
    # probe vertices: ground points at increasing distance from the contact point, and
    # sphere points from the underside (deep in the contact shadow) to the top
    g = len(sv) + np.arange(len(gv))
    r = np.linalg.norm(gv[:, [0, 2]], axis=1)
    ground_probe = [g[np.argmin(np.abs(r - t) + 10 * (np.abs(gv[:, 2]) > 1e-9))]
                    for t in (0.1, 0.3, 0.6, 1.0, 1.6)]
    height = sv[:, 1]
    sphere_probe = [int(np.argmin(np.abs(height - h))) for h in (0.05, 0.25, 0.5, 0.8, 1.0)]
    probe = np.array(ground_probe + sphere_probe)
    return mesh, face_albedo, probe


def light_coeffs(order):
    return project(sky, order)  # exact for the degree-2 map


@pytest.mark.parametrize("mode, bounces, tolerance, vt", [
    ("shadowed", 0, None, "face_limit"), ("shadowed", 0, None, "point"),
    ("interreflected", 2, None, "face_limit"),
    # converged interreflection (the scene default) against a 12-bounce random walk:
    # with albedo <= 0.9 in this open scene the walk's missing tail is far below the noise
    ("interreflected", 12, 1e-4, "face_limit")])
def test_prt_matches_path_tracer(scene, mode, bounces, tolerance, vt):
    mesh, face_albedo, probe = scene
    order, samples = 3, 1024
    res = transfer.compute(mesh, TransferSettings(
        order=order, mode=mode, samples=samples, seed=7,
        bounces=bounces if tolerance is None else None, tolerance=tolerance,
        vertex_transfer=vt))
    assert tolerance is None or res.bounces >= 3
    L = light_coeffs(order)
    prt_rad = shade(np.ascontiguousarray(res.coeffs), L, mesh.albedo)[probe]
    tracer = ReferenceTracer(mesh.positions, mesh.faces, face_albedo)
    n_ref = 40000
    # the tracer evaluates what each definition means: the average over a small circle
    # about the vertex on the surface (face limit), or the vertex point itself
    if vt == "face_limit":
        ref = tracer.ring_radiance(probe, mesh.normals, mesh.albedo[probe], sky, n_ref,
                                   bounces, seed=3)
    else:
        ref = tracer.radiance(mesh.positions[probe], mesh.normals[probe],
                              mesh.albedo[probe], sky, n_ref, bounces, seed=3)
    # Error budget: the tracer's standard error (radiance <= rho * max L ~ 2 over
    # n_ref cosine samples), PRT's Monte Carlo error (stratified, well under
    # 1/sqrt(samples) of the same scale) and, with bounces, the barycentric
    # interpolation of transfer on a 642-vertex sphere (about 1% of the indirect part).
    scale = np.max(ref, axis=1, keepdims=True)
    tol = 4 * 2.0 / math.sqrt(n_ref) + 2.0 / math.sqrt(samples) * 0.5 + 0.01 * scale
    err = np.abs(prt_rad - ref)
    assert np.all(err < tol), np.c_[prt_rad, ref, err / scale]
    # and the comparison is not vacuous: shadows and bleeding change the answer a lot
    unshadowed = shade(sampler.unshadowed(mesh.normals, order).astype(np.float32), L,
                       mesh.albedo)[probe]
    assert np.max(np.abs(unshadowed - ref) / scale) > 0.2


def test_rendered_image_matches_path_tracer(scene):
    """Camera, visibility buffer, Gouraud interpolation and the SH background of a render
    against the independent tracer, pixel by pixel (one centre ray per pixel both ways).

    Background pixels see the band-limited sky exactly (its SH reconstruction is the sky
    itself); surface pixels are compared at the tracer's exact hit points with exact
    normals (the sphere's radial normal, the plane's +Y), so the difference is PRT's
    Monte Carlo error plus the per-vertex (Gouraud) interpolation of the transfer.
    """
    from prt.geometry.camera import Camera
    from prt.render.background import Background
    from prt.render.renderer import Renderer

    mesh, face_albedo, _ = scene
    order = 3
    res = transfer.compute(mesh, TransferSettings(order=order, mode="interreflected", samples=1024,
                                                  tolerance=1e-4, seed=11))
    cam = Camera(origin=(1.6, 1.1, 2.2), target=(0.0, 0.35, 0.0), vfov=38, width=40, height=30)
    r = Renderer(cam, mesh.positions, mesh.faces, np.ascontiguousarray(res.coeffs),
                 mesh.albedo, spp=1)
    img = r.frame(light_coeffs(order), background=Background("sh"))
    o, d = cam.rays(1)
    tracer = ReferenceTracer(mesh.positions, mesh.faces, face_albedo)
    hit = tracer.scene.run(o.astype(np.float32), d.astype(np.float32), output=1)
    prim, t = hit["primID"], hit["tfar"].astype(np.float64)
    flat = img.reshape(-1, 3)
    miss = prim < 0
    assert 100 < miss.sum() < len(prim) - 300  # both sky and geometry are in view
    np.testing.assert_allclose(flat[miss], sky(d[miss]), rtol=2e-6, atol=2e-6)
    p = o[~miss] + t[~miss, None] * d[~miss]
    on_sphere = prim[~miss] < 1280  # icosphere(3) faces come first
    n = np.where(on_sphere[:, None], (p - [0.0, 0.5, 0.0]) / 0.5, [0.0, 1.0, 0.0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    ref = tracer.radiance(p, n, face_albedo[prim[~miss]], sky, 4000, 12, seed=5)
    rel = np.abs(flat[~miss] - ref).max(axis=1) / ref.max(axis=1)
    # Tracer noise at 4000 cosine samples is under 1% (1 sigma) per pixel for this
    # smooth sky; Gouraud interpolation across the contact shadow adds a few percent on a
    # handful of pixels there (measured: median 0.4%, 95th percentile 1.3%).
    assert np.median(rel) < 0.01, np.median(rel)
    assert np.percentile(rel, 95) < 0.03, np.percentile(rel, 95)
