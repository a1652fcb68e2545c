"""Glossy PRT end to end against the independent path tracer (support.reference_tracer).

A glossy sphere rests on a diffuse, coloured ground under a degree-2 polynomial sky.
prt precomputes the sphere's transfer matrices (shadowed: the ground and the sphere
itself block; interreflected: the ground's bounced light arrives too) and shades each
probe vertex toward an eye point; the tracer estimates the same band-limited quantity
(the integral of the incident radiance times the projected BRDF lobe,
``ReferenceTracer.glossy_radiance``) with its own rays, sampling and SH formula. The
tolerance comes from the Monte Carlo variance: the tracer's own standard error, and
prt's error bounded by that of plain Monte Carlo with its ray count (its stratified
sets do better).
"""

import math
from types import SimpleNamespace

import numpy as np
import pytest
from support import poly_sky, project, sphere_on_ground
from support.reference_tracer import ReferenceTracer

from prt.settings import TransferSettings
from prt.shading.shade import shade
from prt.transfer.compute import compute

RHO_GROUND = np.array([0.3, 0.8, 0.6])
DIFFUSE = np.array([0.25, 0.15, 0.1])
SPECULAR = np.array([0.5, 0.55, 0.6])
EXPONENT = 8.0
EYE = np.array([0.3, 1.6, 2.4])
ORDER = 4
PRT_SAMPLES = 4096
REF_SAMPLES = 24000


sky = poly_sky  # bright zenith, coloured, positive, band-limited to order 3


def sky_coefficients(order):
    return project(sky, order)


@pytest.fixture(scope="module")
def scene():
    mesh, n_sphere = sphere_on_ground(2, 16, DIFFUSE, RHO_GROUND)
    P, F, N, A = mesh.positions, mesh.faces, mesh.normals, mesh.albedo
    sv = P[:n_sphere]
    glossy = np.arange(len(P)) < n_sphere
    mesh.glossy = glossy
    mesh.specular = np.where(glossy[:, None], SPECULAR, 0.0)
    mesh.exponent = np.where(glossy, EXPONENT, 0.0)
    # probes that face the eye, from low on the sphere (in the ground's shadow and
    # bounced light, seen at grazing angles) to the top
    sn = N[:len(sv)]
    facing = np.sum(sn * (EYE - sv), axis=1) / np.linalg.norm(EYE - sv, axis=1)
    ok = facing > 0.1
    probe = np.array([int(np.argmin(np.abs(sv[:, 1] - h) + 10.0 * ~ok
                                    + 0.05 * np.abs(sv[:, 0] - x)))
                      for h, x in ((0.15, 0.0), (0.25, 0.3), (0.35, -0.3), (0.5, 0.0),
                                   (0.7, 0.3), (0.85, -0.2), (1.0, 0.0))])
    assert len(set(probe.tolist())) == len(probe)
    tracer = ReferenceTracer(P, F, A[F[:, 0]])
    return mesh, tracer, probe


@pytest.mark.parametrize(("mode", "bounces"), [("shadowed", None), ("interreflected", 1)])
def test_glossy_sphere_on_ground_matches_the_reference(scene, mode, bounces):
    mesh, tracer, probe = scene
    # the tracer evaluates the glossy radiance at the vertex point: prt's point definition
    # (its face limit is tested in closed form, tests/transfer/test_face_limit.py)
    st = TransferSettings(order=ORDER, mode=mode, samples=PRT_SAMPLES, seed=3,
                          vertex_transfer="point",
                          **({} if bounces is None else {"bounces": bounces}))
    res = compute(mesh, st)
    assert res.kind == ("glossy" if mode == "shadowed" else "glossy_channel")
    V = mesh.positions.shape[0]
    view = EYE - mesh.positions
    view /= np.linalg.norm(view, axis=1, keepdims=True)
    got = shade(res.coeffs, sky_coefficients(ORDER), mesh.albedo, view=view)[probe]
    # prt's bounce count b = bounces of light among the diffuse surfaces before the glossy
    # gather; the tracer counts the diffuse reflections on the way: b + 1
    want, se = tracer.glossy_radiance(
        mesh.positions[probe], mesh.normals[probe], view[probe], DIFFUSE, SPECULAR,
        EXPONENT, sky, ORDER, REF_SAMPLES, bounces=None if bounces is None else bounces + 1,
        seed=11)
    sigma = se * math.sqrt(1.0 + REF_SAMPLES / PRT_SAMPLES)
    z = (got - want) / sigma
    assert np.all(np.abs(z) < 4.5), (got, want, z)
    # and no bias: the mean z over all probes and channels is near 0
    assert abs(z.mean()) < 4.5 / math.sqrt(z.size) * 2
    assert V == len(mesh.albedo)


def test_the_ground_of_a_glossy_scene_has_its_diffuse_transfer(scene):
    """Diffuse vertices keep bit for bit the transfer a diffuse scene gives them."""
    mesh, _, _ = scene
    st = TransferSettings(order=3, mode="shadowed", samples=64, seed=1)
    glossy = compute(mesh, st).coeffs
    diffuse = compute(SimpleNamespace(**{**vars(mesh), "glossy": None}), st).coeffs
    ground = ~mesh.glossy
    np.testing.assert_array_equal(glossy.vector[ground], diffuse[ground])
    assert not np.array_equal(glossy.vector[~ground], diffuse[~ground])
