"""The bounce's visiting order (prt.transfer.bounce.locality_order): rows kept and
visited along a Morton curve of the positions give the same transfer bit for bit as
vertex order, whatever the permutation, and the curve does keep neighbours together."""

import numpy as np
import pytest

from prt.transfer import bounce as bouncer


def _operator(rng, V, per_row=12):
    """Random CSR rows as chunks give them: (indptr, indices, data) per chunk of 50."""
    nnz = rng.integers(0, per_row, V)
    rows, bounds = [], []
    for lo in range(0, V, 50):
        hi = min(V, lo + 50)
        ip = np.concatenate([[0], np.cumsum(nnz[lo:hi])]).astype(np.int64)
        ix = rng.integers(0, V, ip[-1]).astype(np.int32)
        dt = (rng.random(ip[-1]) / per_row).astype(np.float32)  # row sums < 1
        rows.append((ip, ix, dt))
        bounds.append((lo, hi))
    return rows, bounds


@pytest.mark.parametrize("how", ["morton", "random", "reversed"])
@pytest.mark.parametrize("bounces,tolerance", [(3, None), (None, 1e-6)])
def test_any_order_gives_the_same_bits(how, bounces, tolerance):
    rng = np.random.default_rng(7)
    V, C = 437, 9
    positions = rng.normal(size=(V, 3))
    order = {"morton": bouncer.locality_order(positions), "random": rng.permutation(V),
             "reversed": np.arange(V)[::-1].copy()}[how]
    rows, bounds = _operator(rng, V)
    T0, albedo = rng.normal(size=(V, C)), rng.uniform(0.2, 0.9, (V, 3))
    want, n_want = bouncer.bounce(T0, albedo, *bouncer.assemble(rows, bounds), bounces,
                                  tolerance)
    got, n_got = bouncer.bounce(T0, albedo, *bouncer.assemble(rows, bounds, order), bounces,
                                tolerance, order)
    assert n_got == n_want and n_want == (bounces or n_want) and n_want > 1
    assert got.tobytes() == want.tobytes()
    assert np.abs(got - T0[:, :, None]).max() > 1e-3  # the bounces did add light


def test_assemble_relabels_columns_only():
    rng = np.random.default_rng(3)
    V = 120
    rows, bounds = _operator(rng, V)
    order = rng.permutation(V)
    ip0, ix0, dt0 = bouncer.assemble(rows, bounds)
    ip1, ix1, dt1 = bouncer.assemble(rows, bounds, order)
    np.testing.assert_array_equal(ip1, ip0)
    np.testing.assert_array_equal(dt1, dt0)
    np.testing.assert_array_equal(order[ix1], ix0)  # column j is stored as its place


def test_locality_order_is_a_permutation_that_keeps_neighbours_close():
    rng = np.random.default_rng(5)
    # points on a sphere, in random order: the Morton curve walks them in short steps
    P = rng.normal(size=(4000, 3))
    P /= np.linalg.norm(P, axis=1, keepdims=True)
    order = bouncer.locality_order(P)
    assert np.array_equal(np.sort(order), np.arange(len(P)))
    step = np.linalg.norm(np.diff(P[order], axis=0), axis=1).mean()
    random_step = np.linalg.norm(np.diff(P, axis=0), axis=1).mean()
    assert step < 0.1 * random_step  # 0.083 against 1.33 for random order
    assert bouncer.locality_order(np.zeros((0, 3))).shape == (0,)
    assert np.array_equal(bouncer.locality_order(np.ones((3, 3))), [0, 1, 2])  # ties


@pytest.mark.parametrize("bounces,tolerance", [(2, None), (None, 1e-7)])
def test_bounce_given_in_any_order_gives_the_same_bits(bounces, tolerance):
    """The refinement's solve (new vertices with the old ones held) in Morton and in a
    random order equals vertex order bit for bit."""
    rng = np.random.default_rng(11)
    V, C, start = 300, 4, 200
    n = V - start
    nnz = rng.integers(0, 10, n)
    indptr = np.concatenate([[0], np.cumsum(nnz)]).astype(np.int64)
    indices = rng.integers(0, V, indptr[-1]).astype(np.int32)
    data = (rng.random(indptr[-1]) / 10).astype(np.float32)
    T0, albedo = rng.normal(size=(n, C)), rng.uniform(0.2, 0.9, (V, 3))
    known = rng.normal(size=(start, C, 3)).astype(np.float32)
    want, k = bouncer.bounce_given(T0, albedo, indptr, indices, data, known, bounces, tolerance)
    assert k > 1
    for order in (bouncer.locality_order(rng.normal(size=(n, 3))), rng.permutation(n)):
        got, k2 = bouncer.bounce_given(T0, albedo, indptr, indices, data, known, bounces,
                                       tolerance, order)
        assert k2 == k and got.tobytes() == want.tobytes()
