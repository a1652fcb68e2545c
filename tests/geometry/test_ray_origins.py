"""prt.geometry.rays' numba kernels against the numpy formulation they replace: ray
origins decide every ray the precompute casts, so they must agree bit for bit (the
transfer digests depend on it)."""

import numpy as np
import pytest
import trimesh

from prt.geometry import rays


def _offsets_numpy(P, F):
    """ray_offsets as written with np.maximum.at (before the kernel)."""
    floor = rays.RAY_OFFSET_FLOOR_ULPS * rays.FLOAT32_EPS * np.max(np.abs(P), axis=1)
    eps = np.full(P.shape[0], rays.RAY_OFFSET_FACTOR * rays.diagonal(P))
    edge = np.zeros(P.shape[0])
    for a, b in ((0, 1), (1, 2), (2, 0)):
        length = np.linalg.norm(P[F[:, a]] - P[F[:, b]], axis=1)
        np.maximum.at(edge, F[:, a], length)
        np.maximum.at(edge, F[:, b], length)
    local = rays.RAY_OFFSET_EDGE_FACTOR * edge
    eps = np.where(local > 0.0, np.minimum(eps, local), eps)
    return np.maximum(eps, floor)


def _inward_numpy(P, F, N):
    """inward_directions as written with np.add.at (before the kernel)."""
    acc = np.zeros_like(P)
    size = np.zeros(P.shape[0])
    centroid = P[F].mean(axis=1)
    for k in range(3):
        arm = centroid - P[F[:, k]]
        np.add.at(acc, F[:, k], arm)
        np.add.at(size, F[:, k], np.linalg.norm(arm, axis=1))
    acc -= np.sum(acc * N, axis=1, keepdims=True) * N
    norm = np.linalg.norm(acc, axis=1)
    keep = norm > 1e-6 * size
    return np.where(keep[:, None], acc / np.where(keep, norm, 1.0)[:, None], 0.0)


def _meshes():
    rng = np.random.default_rng(3)
    s = trimesh.creation.icosphere(3)
    yield s.vertices * 1e3 + 1e5, s.faces, s.vertex_normals  # far from the origin
    b = trimesh.creation.box((1, 2, 3))
    yield b.vertices, b.faces, b.vertex_normals  # hard edges
    P = rng.normal(size=(300, 3))  # a random soup: repeated and degenerate faces
    F = rng.integers(0, 300, (900, 3))
    F[::7, 1] = F[::7, 0]
    N = rng.normal(size=(300, 3))
    yield P, F, N / np.linalg.norm(N, axis=1, keepdims=True)


@pytest.mark.parametrize("mesh", list(_meshes()), ids=["sphere-far", "box", "soup"])
def test_kernels_equal_the_numpy_formulation(mesh):
    P, F, N = (np.asarray(x) for x in mesh)
    P = P.astype(np.float64)
    assert np.array_equal(rays.ray_offsets(P, F), _offsets_numpy(P, F))
    t = rays.inward_directions(P, F, N)
    assert np.array_equal(t, _inward_numpy(P, F, N))
    assert np.count_nonzero(np.any(t != 0, axis=1)) > 0.5 * len(P)  # not all trivial


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_nan_as_the_numpy_formulation():
    """NaN input (refused upstream) still gives what numpy gave, not silently less."""
    P = np.array([[0.0, 0, 0], [1, 0, 0], [0, np.nan, 0], [0, 0, 1]])
    F = np.array([[0, 1, 2], [0, 1, 3]])
    edge = np.zeros(4)
    rays._longest_edge_kernel(P, F, edge)
    assert np.isnan(edge[[0, 1, 2]]).all() and edge[3] == np.sqrt(2.0)
    assert np.array_equal(rays.ray_offsets(P, F), _offsets_numpy(P, F), equal_nan=True)
