"""Test the test oracle first: the independent path tracer (support.reference_tracer)
against closed forms."""

import math

import numpy as np
import trimesh
from support import integrating_sphere
from support.reference_tracer import ReferenceTracer


def white(d):
    return np.ones((d.shape[0], 3))


def test_sphere_on_plane_form_factor():
    """A plane point at distance r from the contact point of a unit sphere loses the
    sphere's form factor 1/(1+r^2)^(3/2) of its irradiance (a black sphere, no bounce)."""
    s = trimesh.creation.icosphere(5, radius=1.0)
    s.vertices += [0, 1, 0]
    pv = np.array([[-50, 0, -50], [50, 0, -50], [50, 0, 50], [-50, 0, 50.0]])
    V = np.vstack([s.vertices, pv])
    F = np.vstack([s.faces, np.array([[0, 2, 1], [0, 3, 2]]) + len(s.vertices)])
    tr = ReferenceTracer(V, F, np.zeros((len(F), 3)))
    r = np.array([0.5, 1.0, 2.0, 4.0])
    pts = np.stack([r, 0 * r, 0 * r], axis=1)
    n = 20000
    L = tr.radiance(pts, np.tile([0, 1.0, 0], (4, 1)), np.ones((4, 3)), white, n, 0, seed=1)
    expect = 1 - 1 / (1 + r**2) ** 1.5
    sigma = np.sqrt(expect * (1 - expect) / n)  # Bernoulli visibility
    assert np.all(np.abs(L[:, 0] - expect) < 4 * sigma + 2e-3), (L[:, 0], expect)


def test_integrating_sphere_geometric_series():
    """Inside a sphere of albedo rho with an opening of area fraction f, under constant
    radiance 1: after k bounces the wall radiance is rho f sum_{j<=k} (rho (1-f))^j."""
    rho, cap = 0.7, math.radians(60)  # opening: a polar cap of half-angle 60 degrees
    f = (1 - math.cos(cap)) / 2
    # the faces of the cap around +Y removed, the wall wound inward (it is seen from
    # inside); the tessellated opening differs from the ideal cap: f_mesh is its true
    # fraction of the sphere's area
    v, inward, f_mesh, _ = integrating_sphere(cut=math.cos(cap), subdivisions=4)
    tr = ReferenceTracer(v, inward, np.full((len(inward), 3), rho))
    # the outward winding is the back side: single-sided, it reflects nothing
    dark = ReferenceTracer(v, inward[:, ::-1], np.full((len(inward), 3), rho))
    # interior points on the bottom of the wall, normals pointing inward
    p = np.array([[0.0, -0.999, 0.0], [0.5, -0.86, 0.0]])
    n = -p / np.linalg.norm(p, axis=1, keepdims=True)
    for k in (0, 1, 3):
        L = tr.radiance(p, n, np.full((2, 3), rho), white, 20000, k, seed=k)
        expect = rho * f_mesh * sum((rho * (1 - f_mesh)) ** j for j in range(k + 1))
        sigma = rho * math.sqrt(f_mesh * (1 - f_mesh) / 20000) * (k + 1)  # crude upper bound
        assert np.all(np.abs(L[:, 0] - expect) < 4 * sigma), (k, L[:, 0], expect)
    assert abs(f_mesh - f) < 0.01
    L = dark.radiance(p, n, np.full((2, 3), rho), white, 20000, 3, seed=9)
    assert np.all(np.abs(L[:, 0] - rho * f_mesh) < 4 * rho * math.sqrt(f_mesh / 20000))


def test_circle_average_at_a_ridge_and_on_a_flat_fan():
    """ring_radiance: about a vertex on a convex ridge whose normal bisects two faces
    tilted by b, every point of the small circle lies inside one face, with (in the limit)
    the vertex's normal: its own face hides the wedge of directions between that normal's
    hemisphere and the face's plane, (1 - cos b) / 2 of the cosine. Under a white sky
    (no bounce) the circle average is rho (1 + cos b) / 2; a point on the ridge itself
    sees the whole sky (rho). On a flat fan the circle sees what the point sees."""
    b = math.radians(30.0)
    P = np.array([[-1, 0, 0], [1, 0, 0], [-1, -math.cos(b), -math.sin(b)],
                  [1, -math.cos(b), -math.sin(b)], [-1, math.cos(b), -math.sin(b)],
                  [1, math.cos(b), -math.sin(b)], [0, 0, 0]], float)
    F = np.array([[6, 2, 3], [6, 3, 1], [6, 0, 2], [6, 5, 4], [6, 1, 5], [6, 4, 0]])
    up = np.tile([0.0, 0.0, 1.0], (len(P), 1))
    tr = ReferenceTracer(P, F, np.full((len(F), 3), 0.5))
    n = 40000
    L, se = tr.ring_radiance([6], up, np.full((1, 3), 0.5), white, n, 0, seed=1,
                             with_error=True)
    want = 0.5 * (1 + math.cos(b)) / 2
    assert abs(L[0, 0] - want) < 4 * se[0, 0] + 1e-3, (L, want)
    at = tr.radiance(P[[6]], up[[6]], np.full((1, 3), 0.5), white, 1000, 0, seed=1)
    assert np.allclose(at, 0.5)  # the point itself: nothing above it
    # bounces: a ray that leaves below its own face's plane hits that face beside the
    # point and gathers from it (rho times more light there: the series 1 + rho s + ...)
    L1 = tr.ring_radiance([6], up, np.full((1, 3), 0.5), white, n, 1, seed=2)
    assert L1[0, 0] > L[0, 0] + 10 * se[0, 0]
    flat = P.copy()
    flat[:, 2] = 0.0
    fl = ReferenceTracer(flat, F, np.full((len(F), 3), 0.5))
    L, _ = fl.ring_radiance([6], up, np.full((1, 3), 0.5), white, 2000, 0, seed=1,
                            with_error=True)
    assert np.allclose(L, 0.5)
