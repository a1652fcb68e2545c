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
    matrix_products,
    output_offsets,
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
    """The vector kinds' shade3 and the glossy combine over tiles (variable ranks),
    against numpy; R spans several windows and many parallel tasks."""
    R, K, N = 2 * WINDOW + 123, 7, 6
    cluster, W = _rows(rng, R, K, N)
    ranks = rng.integers(0, N + 1, K).astype(np.int32)
    W[np.arange(N)[None, :] >= ranks[cluster][:, None]] = 0.0  # a variable-rate file's zeros
    t = tiles(cluster, W)
    for E in (5, 75, 2):  # a tail group of OUTPUTS, the glossy width, fewer than OUTPUTS
        _check_combine(rng, cluster, W, ranks, K, N, E)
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


def _check_combine(rng, cluster, W, ranks, K, N, E):
    """combine over the tiles of rows (per 1) and of channel rows (per 3, tiled by
    (cluster, channel)) against numpy, variable ranks, and its count of bad rows."""
    R = cluster.size
    # rows: out[r] = P0[k] + sum_{n < ranks[k]} w[r, n] PN[k, n]
    P = rng.normal(size=(K * (N + 1), E))
    P0, PN = frame_products(P, K, N)  # (K, E), (K, N, E)
    want = P0[cluster].astype(np.float64) + np.einsum("rn,rne->re", W, PN[cluster])
    t = tiles(cluster, W)
    out = np.full((R, E), np.nan, np.float32)
    lanes = output_offsets(t.dest, E)
    assert combine(t.cluster, lanes, t.weights, ranks, P0, PN, 1, out.reshape(-1)) == 0
    np.testing.assert_allclose(out, want, rtol=1e-5, atol=1e-5)
    W2 = W.copy()
    W2[[3, 60000], 0] = [np.nan, np.inf]
    t2 = tiles(cluster, W2)
    assert combine(t2.cluster, output_offsets(t2.dest, E), t2.weights, ranks, P0, PN, 1,
                   out.reshape(-1)) == 2
    # channel rows (--share-channels): row 3 g + c of cluster k takes channel c of the
    # (E, 3) products of cluster k and writes out[g, e, c]
    G = R // 3
    k, c = cluster[:3 * G], np.arange(3 * G) % 3
    Pc = rng.normal(size=(K * (N + 1), E, 3))
    Q0, QN = frame_products(Pc.reshape(K * (N + 1), 3 * E), K, N, 3)
    Pk = Pc.reshape(K, N + 1, E, 3)
    want = Pk[k, 0, :, c] + np.einsum("rn,rne->re", W[:3 * G], Pk[k, 1:, :, c])
    tc = tiles(3 * k + c, W[:3 * G])
    outc = np.full((G, 3 * E), np.nan, np.float32)
    lanes = output_offsets(tc.dest, E, 3)
    assert combine(tc.cluster, lanes, tc.weights, ranks, Q0, QN, 3, outc.reshape(-1)) == 0
    np.testing.assert_allclose(outc.reshape(G, E, 3).transpose(0, 2, 1).reshape(3 * G, E),
                               want, rtol=1e-5, atol=1e-5)
    W3 = W[:3 * G].copy()
    W3[[4, 5], 0] = np.nan  # two channel rows of vertex 1: two bad rows
    t3 = tiles(3 * k + c, W3)
    assert combine(t3.cluster, output_offsets(t3.dest, E, 3), t3.weights, ranks, Q0, QN, 3,
                   outc.reshape(-1)) == 2


def test_matrix_products_equal_numpy(rng):
    """The glossy per-frame products of one-lane (shared) and three-lane stacks."""
    M, C = 37, 9
    L = rng.normal(size=(C, 3))
    out = np.empty((M, C, 3), np.float32)
    one = rng.normal(size=(M, C, C)).astype(np.float32)
    matrix_products(one.reshape(1, M * C, C), L, out)
    np.testing.assert_allclose(out, np.einsum("mij,jc->mic", one, L), rtol=1e-5, atol=1e-5)
    three = rng.normal(size=(M, C, C, 3)).astype(np.float32)
    matrix_products(np.ascontiguousarray(three.transpose(3, 0, 1, 2).reshape(3, M * C, C)),
                    L, out)
    np.testing.assert_allclose(out, np.einsum("mijc,jc->mic", three, L), rtol=1e-5,
                               atol=1e-5)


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
