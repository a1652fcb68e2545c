"""The CPCA kernels' cluster-sorted tiles (prt.kinds.cpca_kernel): the layout holds every
row once, each tile one cluster, and the kernels equal a direct numpy evaluation over
many parallel tasks and several windows."""

import numpy as np
import pytest

from prt.kinds.cpca_kernel import (
    TILE,
    WINDOW,
    combine,
    frame_products,
    shade3,
    tiles,
    vector_products,
)


def _rows(rng, R, K, N):
    cluster = rng.integers(0, K, R).astype(np.int32)
    return cluster, rng.normal(size=(R, N)).astype(np.float32)


@pytest.mark.parametrize("R", [0, 1, 31, 33, 1000, WINDOW + 777])
def test_tiles_hold_every_row_once_in_one_cluster_per_tile(R, rng):
    K, N = 5, 3
    cluster, W = _rows(rng, R, K, N)
    t = tiles(cluster, W)
    T = t.cluster.shape[0]
    assert t.dest.shape == (T, TILE) and t.weights.shape == (T, N, TILE)
    lanes = t.dest.reshape(-1)
    rows = lanes[lanes >= 0]
    assert np.array_equal(np.sort(rows), np.arange(R))  # each row exactly once
    assert t.slot.dtype == np.int32 and np.array_equal(lanes[t.slot], np.arange(R))
    tile_of = np.repeat(np.arange(T), TILE)[lanes >= 0]
    assert np.array_equal(t.cluster[tile_of], cluster[rows])  # one cluster per tile
    lane_weights = t.weights.transpose(0, 2, 1).reshape(-1, N)
    assert np.array_equal(lane_weights[lanes >= 0], W[rows])
    assert not lane_weights[lanes < 0].any()  # padding: zero weights
    # padding only after a tile's rows, and rows sorted by cluster within their window
    pad = t.dest < 0
    assert not (pad[:, :-1] & ~pad[:, 1:]).any()
    assert np.array_equal(rows // WINDOW, np.sort(rows // WINDOW))
    # at most one partial tile per (window, cluster)
    windows = -(-R // WINDOW)
    assert T <= -(-R // TILE) + windows * K


def test_kernels_equal_numpy_over_many_tasks_and_windows(rng):
    """The vector kinds' shade3 over tiles (variable ranks) and the glossy combine over
    rows in file order, against numpy; R spans several windows and many parallel tasks."""
    R, K, N, E = 2 * WINDOW + 123, 7, 6, 5
    cluster, W = _rows(rng, R, K, N)
    ranks = rng.integers(0, N + 1, K).astype(np.int32)
    W[np.arange(N)[None, :] >= ranks[cluster][:, None]] = 0.0  # a variable-rate file's zeros
    t = tiles(cluster, W)
    P = rng.normal(size=(K * (N + 1), E))
    P0, PN = frame_products(P, K, N)  # (K, E), (K, E, N)
    want = P0[cluster].astype(np.float64) + np.einsum("rn,ren->re", W, PN[cluster])
    out = np.empty((R, E), np.float32)
    assert combine(cluster, W, P0, PN, out) == 0
    np.testing.assert_allclose(out, want, rtol=1e-5, atol=1e-5)
    W2 = W.copy()
    W2[[3, 60000], 0] = [np.nan, np.inf]
    assert combine(cluster, W2, P0, PN, out) == 2
    # the vector kinds: albedo times the products of the lighting over pi
    C = 4
    L = rng.normal(size=(C, 3))
    Q0, QN = np.empty((K, 3), np.float32), np.empty((K, N, 3), np.float32)
    for lanes in (1, 3):  # scalar rows (one lane for the three channels), per-channel
        X = rng.normal(size=(lanes, C, K * (N + 1)))
        vector_products(X, L, K, Q0, QN)
        y = np.einsum("cim,ic->mc", np.broadcast_to(X, (3,) + X.shape[1:]), L)
        y = y.reshape(K, N + 1, 3) / np.pi
        np.testing.assert_allclose(Q0, y[:, 0], rtol=1e-6, atol=1e-7)
        np.testing.assert_allclose(QN, y[:, 1:], rtol=1e-6, atol=1e-7)
    albedo = rng.random((R, 3)).astype(np.float32)
    rad = np.empty((R, 3), np.float32)
    assert shade3(t.cluster, t.dest, t.weights, ranks, Q0, QN, albedo, rad) == 0
    want3 = albedo * (Q0[cluster] + np.einsum("rn,rnc->rc", W, QN[cluster]))
    np.testing.assert_allclose(rad, want3, rtol=1e-5, atol=1e-5)
    # a NaN or Inf weight or albedo is counted, once per row
    albedo[[5, 9000], 1] = [np.nan, np.inf]
    assert shade3(t.cluster, t.dest, t.weights, ranks, Q0, QN, albedo, rad) == 2


def test_slot_order_is_vertex_order_permuted_bit_for_bit(rng):
    """shade3 with no dest writes tile t's lane j to row t TILE + j: the same values as
    the scatter into vertex order, bit for bit (the same arithmetic), rows slot[v]."""
    R, K, N = WINDOW + 4321, 9, 5
    cluster, W = _rows(rng, R, K, N)
    ranks = np.full(K, N, np.int32)
    ranks[2] = 1  # variable rate too
    W[cluster == 2, 1:] = 0.0
    t = tiles(cluster, W)
    Q0 = rng.normal(size=(K, 3)).astype(np.float32)
    QN = rng.normal(size=(K, N, 3)).astype(np.float32)
    albedo = rng.random((R, 3)).astype(np.float32)
    vert = np.empty((R, 3), np.float32)
    assert shade3(t.cluster, t.dest, t.weights, ranks, Q0, QN, albedo, vert) == 0
    S = t.dest.size
    albedo_s = np.zeros((S, 3), np.float32)
    albedo_s[t.slot] = albedo
    slot = np.full((S, 3), -1.0, np.float32)
    assert shade3(t.cluster, t.dest[:0], t.weights, ranks, Q0, QN, albedo_s, slot) == 0
    assert np.array_equal(slot[t.slot], vert)
    assert not slot[t.dest.reshape(-1) < 0].any()  # padding: albedo 0, radiance 0
    albedo_s[t.slot[[7, 30000]], 2] = [np.inf, np.nan]
    assert shade3(t.cluster, t.dest[:0], t.weights, ranks, Q0, QN, albedo_s, slot) == 2
