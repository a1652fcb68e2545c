"""The glossy kinds: exact shading of band-limited light, the white furnace, rotation
equivariance, order convergence on a real probe, the file members and bad input."""

import math

import numpy as np
import pytest
from support import GRACE, project, random_dirs

from prt.errors import PrtError
from prt.kinds import registry
from prt.kinds.glossy import GlossyTransfer
from prt.lighting import envmap
from prt.sh import phong
from prt.sh.rotation import rotation_matrix
from prt.shading.shade import prepare, shade


def glossy_data(normals, order, specular, exponent, matrix=None, channels=1):
    """Every vertex glossy, unshadowed (M = I) unless ``matrix`` is given."""
    V, C = normals.shape[0], order * order
    vec = np.zeros((V, C) if channels == 1 else (V, C, 3), np.float32)
    if matrix is None:
        matrix = np.broadcast_to(np.eye(C, dtype=np.float32), (V, C, C)).copy()
        if channels == 3:
            matrix = np.repeat(matrix[..., None], 3, axis=3)
    return GlossyTransfer(vec, matrix, np.arange(V, dtype=np.int32),
                          normals.astype(np.float32),
                          np.broadcast_to(np.asarray(specular, np.float32), (V, 3)).copy(),
                          np.full(V, exponent, np.float32))


def view_at(normals, degrees, rng):
    """Unit directions at ``degrees`` from each normal, in random azimuths."""
    t = rng.normal(size=normals.shape)
    t -= np.sum(t * normals, axis=1, keepdims=True) * normals
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    a = math.radians(degrees)
    return math.cos(a) * normals + math.sin(a) * t


def poly_env(d):
    """A coloured degree-2 polynomial environment: bands 0-2 only."""
    x, y, z = d[:, 0], d[:, 1], d[:, 2]
    base = 1.0 + 0.6 * y - 0.3 * x + 0.4 * x * z + 0.25 * (x * x - z * z)
    return np.stack([base, 0.8 * base + 0.2 * z, 1.2 * base - 0.1 * y * x], axis=1)


def brute_force(env, n, wo, diffuse, specular, e, quad=(160, 320)):
    """integral of L(w) f(w, wo) max(0, n.w) dw per row (N, 3), by Gauss-Legendre in
    cos(theta) x uniform phi on the hemisphere about each n (the cosine's clamp is the
    grid's boundary, so only the lobe's own clamp is inside: accurate to ~1e-6)."""
    z, wz = np.polynomial.legendre.leggauss(quad[0])
    z, wz = 0.5 * (z + 1.0), 0.5 * wz
    phi = (np.arange(quad[1]) + 0.5) * 2.0 * math.pi / quad[1]
    Z, PH = np.meshgrid(z, phi, indexing="ij")
    S = np.sqrt(1.0 - Z * Z)
    local = np.stack([S * np.cos(PH), S * np.sin(PH), Z], axis=-1).reshape(-1, 3)
    w = np.repeat(wz, quad[1]) * (2.0 * math.pi / quad[1])
    out = np.empty((n.shape[0], 3))
    for k in range(n.shape[0]):
        a = np.cross(n[k], [1.0, 0.0, 0.0] if abs(n[k, 0]) < 0.9 else [0.0, 1.0, 0.0])
        a /= np.linalg.norm(a)
        d = local @ np.stack([a, np.cross(n[k], a), n[k]])
        nk = np.broadcast_to(n[k], d.shape)
        f = phong.brdf(nk, d, np.broadcast_to(wo[k], d.shape), diffuse, specular, e)
        out[k] = np.sum(f * (w * local[:, 2])[:, None] * env(d), axis=0)
    return out


@pytest.mark.parametrize("exponent", [1, 4, 20, 64])
def test_unshadowed_glossy_is_exact_for_band_limited_light(exponent, rng):
    n = random_dirs(rng, 4)
    diffuse, specular = np.array([0.2, 0.1, 0.3]), np.array([0.5, 0.6, 0.4])
    for degrees in (0.0, 30.0, 60.0, 85.0):
        wo = view_at(n, degrees, rng)
        want = brute_force(poly_env, n, wo, diffuse, specular, exponent)
        for order in (3, 5):
            light = project(poly_env, order)
            assert np.max(np.abs(light[9:]), initial=0.0) < 1e-12  # bands 0-2 only
            data = glossy_data(n, order, specular, exponent)
            got = shade(data, light, np.broadcast_to(diffuse, (4, 3)), view=wo)
            np.testing.assert_allclose(got, want, rtol=2e-5, atol=2e-6)


@pytest.mark.parametrize("exponent", [0.5, 1, 20, 64, 300])
def test_white_furnace_returns_the_specular_reflectance(exponent, rng):
    n = random_dirs(rng, 5)
    light = np.zeros((25, 3))
    light[0] = math.sqrt(4 * math.pi)  # radiance 1 everywhere
    spec = np.array([0.3, 0.5, 0.7])
    got = shade(glossy_data(n, 5, spec, exponent), light, np.zeros((5, 3)), view=n)
    np.testing.assert_allclose(got, np.broadcast_to(spec, (5, 3)), rtol=1e-6)


def test_rotating_light_normal_and_view_together_changes_nothing(rng):
    order = 5
    n = random_dirs(rng, 6)
    wo = view_at(n, 50.0, rng)
    light = rng.normal(size=(order * order, 3))
    alb = np.full((6, 3), 0.3)
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    R = rotation_matrix(q, 2)[1:4, 1:4][np.ix_([2, 0, 1], [2, 0, 1])]  # band 1 is (y, z, x)
    a = shade(glossy_data(n, order, [0.4] * 3, 12.0), light, alb, view=wo)
    b = shade(glossy_data(n @ R.T, order, [0.4] * 3, 12.0), rotation_matrix(q, order) @ light,
              alb, view=wo @ R.T)
    np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)


def test_error_against_a_real_probe_falls_with_order(rng):
    """Unshadowed glossy shading under the Grace probe vs the probe's own quadrature."""
    env = envmap.load(GRACE)
    d = env.directions.reshape(-1, 3)
    w = np.broadcast_to(env.solid_angles, env.directions.shape[:2]).reshape(-1)
    pix = np.asarray(env.pixels, np.float64).reshape(-1, 3)
    n = random_dirs(rng, 6)
    wo = view_at(n, 40.0, rng)
    exact = np.empty((6, 3))
    for k in range(6):
        f = phong.brdf(np.broadcast_to(n[k], d.shape), d, np.broadcast_to(wo[k], d.shape),
                       [0.1] * 3, [0.5] * 3, 8.0)
        exact[k] = np.sum(f * np.maximum(0.0, d @ n[k])[:, None] * pix * w[:, None], axis=0)
    errs = []
    for order in (5, 8, 10):
        got = shade(glossy_data(n, order, [0.5] * 3, 8.0), envmap.project(env, order),
                    np.full((6, 3), 0.1), view=wo)
        errs.append(np.sqrt(np.mean((got - exact) ** 2)) / np.sqrt(np.mean(exact ** 2)))
    assert errs[0] > errs[1] > errs[2]
    assert errs[2] < 0.5 * errs[0]


def test_diffuse_vertices_shade_as_the_vector_kind(rng):
    """In a glossy transfer, diffuse vertices give exactly the vector kind's radiance."""
    V, C = 70, 9
    T = rng.normal(size=(V, C)).astype(np.float32)
    data = glossy_data(random_dirs(rng, V)[:5], 3, [0.5] * 3, 10.0)
    rows = np.full(V, -1, np.int32)
    rows[[3, 10, 20, 40, 69]] = np.arange(5, dtype=np.int32)
    data = GlossyTransfer(T, data.matrix, rows, data.normals, data.specular, data.exponent)
    light, alb = rng.normal(size=(C, 3)), rng.random((V, 3))
    view = random_dirs(rng, V)
    got = shade(data, light, alb, view=view)
    plain = shade(T, light, alb)
    diffuse = rows < 0
    np.testing.assert_array_equal(got[diffuse], plain[diffuse])
    assert not np.allclose(got[~diffuse], plain[~diffuse])
    # the packed form is the same
    np.testing.assert_array_equal(shade(prepare(data), light, alb, view=view), got)


@pytest.mark.parametrize("channels", [1, 3])
def test_members_round_trip(channels, rng):
    data = glossy_data(random_dirs(rng, 7), 3, [0.5] * 3, 10.0, channels=channels)
    kind = registry.get(data.kind)
    assert kind.name == ("glossy" if channels == 1 else "glossy_channel")
    back = kind.from_members(kind.to_members(data).__getitem__)
    for name in ("vector", "matrix", "rows", "normals", "specular", "exponent"):
        np.testing.assert_array_equal(getattr(back, name), getattr(data, name))
    assert kind.check(back) == (7, 9)


def test_half_matrices_shade_like_their_float32_values(rng):
    n = random_dirs(rng, 9)
    data = glossy_data(n, 3, [0.5] * 3, 6.0)
    data.matrix = (data.matrix + 0.01 * rng.normal(size=data.matrix.shape)).astype(np.float32)
    half = data.astype(np.float16)
    light, alb, view = rng.normal(size=(9, 3)), np.full((9, 3), 0.2), view_at(n, 20, rng)
    ref = GlossyTransfer(half.vector.astype(np.float32), half.matrix.astype(np.float32),
                         half.rows, half.normals, half.specular, half.exponent)
    np.testing.assert_allclose(shade(half, light, alb, view=view),
                               shade(ref, light, alb, view=view), rtol=1e-6, atol=1e-7)


def test_bad_glossy_transfer_is_refused(rng):
    data = glossy_data(random_dirs(rng, 4), 3, [0.5] * 3, 10.0)
    kind = registry.get("glossy")
    with pytest.raises(PrtError, match="matrices must be"):
        kind.check(GlossyTransfer(data.vector, data.matrix[:, :4], data.rows, data.normals,
                                  data.specular, data.exponent))
    with pytest.raises(PrtError, match="number the 4 glossy vertices"):
        kind.check(GlossyTransfer(data.vector, data.matrix, data.rows[::-1].copy(),
                                  data.normals, data.specular, data.exponent))
    bad = data.matrix.copy()
    bad[2, 1, 1] = np.nan
    with pytest.raises(PrtError, match="NaN"):
        shade(GlossyTransfer(data.vector, bad, data.rows, data.normals, data.specular,
                             data.exponent), np.ones((9, 3)), np.ones(3),
              view=data.normals.astype(float))
    with pytest.raises(PrtError, match="view-dependent"):
        shade(data, np.ones((9, 3)), np.ones(3))
