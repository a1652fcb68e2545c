"""prt.shading.shade and the vector kinds' kernels (prt.kinds.kernels): per-vertex
T . L against float64 numpy, closed forms, py_func and bad input."""

import math

import numba
import numpy as np
import pytest

from prt import sh
from prt.errors import PrtError
from prt.kinds import half
from prt.kinds import kernels as K
from prt.kinds import vector as S
from prt.sh import zonal
from prt.shading import shade as shading
from prt.shading.shade import shade


def _reference(T, L, albedo):
    """float64 numpy oracle of L_o,c = rho_c / pi * sum_i T_(c),i L_c,i."""
    T = T.astype(np.float64)
    if T.ndim == 2:
        s = T @ L
    else:
        s = np.einsum("vic,ic->vc", T, L)
    return np.asarray(albedo, np.float64) / math.pi * s  # all float64 (float32 / pi rounds)


@pytest.mark.parametrize("dtype", [np.float32, np.float16])
@pytest.mark.parametrize("per_channel", [False, True])
@pytest.mark.parametrize("V", [1, 63, 64, 65, 1000])  # around the 64-vertex tile size
@pytest.mark.parametrize("packed", [False, True])
def test_matches_float64_reference(rng, dtype, per_channel, V, packed):
    C = 16
    shape = (V, C, 3) if per_channel else (V, C)
    T = rng.standard_normal(shape).astype(dtype)
    L = rng.standard_normal((C, 3))
    A = rng.random((V, 3)).astype(np.float32)
    got = shade(shading.prepare(T) if packed else T, L, A)
    ref = _reference(T, L, A)
    # The kernel decodes T exactly and sums in float64; beyond that, the final float32
    # store rounds by at most 2^-24 relative, and each float64 sum (the kernel's and the
    # oracle's, in whatever order BLAS takes) errs by at most (C + 3) eps_64 times the sum
    # of |terms| (C adds plus the albedo/pi products), eps_64 = 2^-53.
    scale = _reference(np.abs(T.astype(np.float64)), np.abs(L), A)
    tol = (2.0 ** -24 + 2 * (C + 3) * 2.0 ** -53) * scale
    assert got.dtype == np.float32 and got.shape == (V, 3)
    assert np.all(np.abs(got - ref) <= tol)


def _kernel_inputs(rng, per_channel, dtype, V=70, C=9):
    """Plain transfer as a kernel reads it (float16 as uint16 bits), light, albedo, out."""
    T = rng.standard_normal((V, C, 3) if per_channel else (V, C)).astype(np.float32)
    T[4, 1] = np.inf  # vertex 4: counted (Inf * L, plus Inf - Inf in sums), not raised
    T = T.astype(dtype)
    bits = T.view(np.uint16) if dtype == np.float16 else T
    L = rng.standard_normal((C, 3))
    A = rng.random((V, 3)).astype(np.float32)
    return bits, L, A


def _outs(V):
    return np.zeros((V, 3), np.float32), np.zeros((V, 3), np.float32)


_KINDS_AND_TYPES = pytest.mark.parametrize("per_channel, dtype", [
    (False, np.float32), (False, np.float16), (True, np.float32), (True, np.float16)])


@_KINDS_AND_TYPES
def test_shade_plain_kernel_matches_py_func(rng, per_channel, dtype):
    T, L, A = _kernel_inputs(rng, per_channel, dtype)
    a, b = _outs(len(T))
    assert K.shade_plain(T, L, A, 2, a) == K.shade_plain.py_func(T, L, A, 2, b) == 1
    np.testing.assert_array_equal(a, b)  # same operations in the same order
    assert not np.all(np.isfinite(a[4])) and np.all(np.isfinite(np.delete(a, 4, 0)))


@_KINDS_AND_TYPES
def test_shade_packed_kernel_matches_py_func(rng, per_channel, dtype):
    T, L, A = _kernel_inputs(rng, per_channel, dtype)
    P = shading.prepare(T.view(dtype)).data.view(T.dtype)
    a, b = _outs(len(T))
    assert K.shade_packed(P, len(T), L, A, 2, a) == 1
    assert K.shade_packed.py_func(P, len(T), L, A, 2, b) == 1
    np.testing.assert_array_equal(a, b)
    assert not np.all(np.isfinite(a[4]))


@_KINDS_AND_TYPES
def test_pack_kernel_matches_py_func(rng, per_channel, dtype):
    T, _, _ = _kernel_inputs(rng, per_channel, dtype)
    shape = (2, 9, 3, K.BLOCK) if per_channel else (2, 9, K.BLOCK)
    a, b = np.zeros(shape, T.dtype), np.zeros(shape, T.dtype)
    K.pack(T, a)
    K.pack.py_func(T, b)
    np.testing.assert_array_equal(a, b)
    assert np.all(a[1, ..., 70 - K.BLOCK:] == 0)  # padding lanes untouched
    np.testing.assert_array_equal(S.SCALAR.unpack(a, 70, 9) if not per_channel
                                  else S.CHANNEL.unpack(a, 70, 9), T)


@pytest.mark.parametrize("per_channel", [False, True])
def test_gather_tile_kernel_matches_py_func(rng, per_channel):
    """A partial tile (n = 21: one group of 16 and 5 single vertices) from a
    non-contiguous view, into a tile seen as (C*K, B)."""
    T = rng.standard_normal((100, 8, 3) if per_channel else (100, 8)).astype(np.float32)
    T = T[::2]  # every other vertex: strided rows
    CK = 8 * (3 if per_channel else 1)
    a, b = np.full((CK, K.BLOCK), -1.0, np.float32), np.full((CK, K.BLOCK), -1.0, np.float32)
    K.gather_tile(T, 7, 21, a)
    K.gather_tile.py_func(T, 7, 21, b)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(a[:, :21], T[7:28].reshape(21, CK).T)
    assert np.all(a[:, 21:] == -1.0)  # columns past n untouched


@_KINDS_AND_TYPES
def test_tile_dot_kernel_matches_py_func(rng, per_channel, dtype):
    C = 4
    tile = rng.standard_normal((C, 3, K.BLOCK) if per_channel else (C, K.BLOCK))
    tile = tile.astype(dtype)
    tile[1, ..., 2] = np.nan  # vertex 2 becomes NaN in every channel
    bits = tile.view(np.uint16) if dtype == np.float16 else tile
    L = rng.standard_normal((C, 3))
    a = K.tile_dot(bits, L, np.full((3, K.BLOCK), 7.0))  # acc is reset first
    b = K.tile_dot.py_func(bits, L, np.full((3, K.BLOCK), 7.0))
    np.testing.assert_array_equal(a, b)  # NaNs compare equal here
    assert np.all(np.isnan(a[:, 2])) and np.sum(np.isnan(a)) == 3
    t = tile.astype(np.float64)
    lane = (lambda c: t[:, c]) if per_channel else (lambda c: t)
    want = np.zeros((3, K.BLOCK))
    for i in range(C):  # the float64 sum, i increasing
        for c in range(3):
            want[c] += lane(c)[i] * L[i, c]
    np.testing.assert_array_equal(a, want)


def test_store_tile_kernel_matches_py_func(rng):
    acc = rng.standard_normal((3, K.BLOCK))
    acc[1, 2] = np.nan  # vertex 5 + 2 becomes non-finite: counted, not raised
    A = rng.random((K.BLOCK + 5, 3)).astype(np.float32)
    a, b = _outs(K.BLOCK + 5)
    assert K.store_tile(a, 5, 7, A, acc) == K.store_tile.py_func(b, 5, 7, A, acc) == 1
    assert np.isnan(a[7, 1]) and np.isnan(b[7, 1])
    # Python computes albedo/pi in float32 (numpy's float32 scalar times a Python float),
    # the kernel in float64: equal only to float32 rounding.
    np.testing.assert_allclose(a, b, rtol=1e-6)  # NaNs compare equal here
    assert np.all(a[:5] == 0) and np.all(a[12:] == 0)  # writes only its n vertices
    want = (A[5:12].astype(np.float64) * (1.0 / math.pi) * acc[:, :7].T).astype(np.float32)
    np.testing.assert_array_equal(a[5:12], want)


@numba.njit
def _decode_all(bits, out):
    for k in range(bits.shape[0]):
        out[k] = half.to_f32(bits[k])


def test_half_decode_is_exact_for_every_bit_pattern():
    """All 65536 float16 patterns decode to numpy's float32 bits: normals, subnormals,
    both zeros, both infinities and every NaN payload."""
    bits = np.arange(1 << 16, dtype=np.uint16)
    want = bits.view(np.float16).astype(np.float32).view(np.uint32)
    got = np.empty(1 << 16, np.float32)
    _decode_all(bits, got)  # the compiled load every kernel uses (the uint16 overload)
    np.testing.assert_array_equal(got.view(np.uint32), want)
    py = np.empty(1 << 16, np.float32)
    _decode_all.py_func(bits, py)  # to_f32's Python body: the compiled scalar decode
    # ... whose float32 result is boxed as a Python float, which quiets signalling NaNs
    # (bit 22): only the compiled path keeps every payload, so compare NaNs as NaNs here.
    nan = np.isnan(bits.view(np.float16))
    np.testing.assert_array_equal(py.view(np.uint32)[~nan], want[~nan])
    assert np.all(np.isnan(py[nan]))
    assert half.half_to_f32(np.uint16(0x8000)) == 0.0 and math.copysign(
        1.0, half.half_to_f32(np.uint16(0x8000))) == -1.0
    assert half.half_to_f32(np.uint16(0x0001)) == 2.0 ** -24  # smallest subnormal


@pytest.mark.parametrize("packed", [False, True])
def test_white_furnace_unshadowed(rng, packed):
    """Unshadowed clamped-cosine transfer, constant radiance 1, albedo 1 -> radiance 1, in
    both forms.

    T_i(n) = A_l y_i(n) with A_0 = pi; constant light L(w) = 1 has L_0 = sqrt(4 pi) and
    nothing else, so L_o = (1/pi) pi y_00 sqrt(4 pi) = 1 exactly (float32 storage of T
    limits it to ~1e-7).
    """
    order = 3
    n = rng.normal(size=(500, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    T = zonal.directional(zonal.clamped_cosine(order), n).astype(np.float32)
    L = np.zeros((order * order, 3))
    L[0] = math.sqrt(4 * math.pi)
    out = shade(shading.prepare(T) if packed else T, L, np.ones(3))
    np.testing.assert_allclose(out, 1.0, rtol=1e-6)


def test_directional_cosine_lobe(rng):
    """Light = SH of a clamped-cosine lobe about d: T . L = sum_l A_l^2 (2l+1)/(4pi) P_l(n.d).

    The Funk–Hecke product of two zonal functions about n and d; with order 3 the sum is
    a closed-form polynomial in t = n.d, compared to float32 accuracy.
    """
    order = 3
    A = zonal.clamped_cosine(order)
    d = np.array([0.0, 0.6, 0.8])
    n = rng.normal(size=(200, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    T = zonal.directional(A, n).astype(np.float32)
    L = np.repeat(zonal.directional(A, d)[:, None], 3, axis=1)
    t = n @ d
    P = [np.ones_like(t), t, 0.5 * (3 * t * t - 1)]
    expect = sum(A[l] ** 2 * (2 * l + 1) / (4 * math.pi) * P[l] for l in range(order))
    out = shade(T, L, np.full(3, 0.5))
    np.testing.assert_allclose(out, 0.5 / math.pi * expect[:, None] * np.ones(3),
                               rtol=1e-5, atol=1e-6)


def test_out_is_reused_and_returned(rng):
    T = rng.standard_normal((10, 4)).astype(np.float32)
    out = np.empty((10, 3), np.float32)
    assert shade(T, np.ones((4, 3)), np.ones(3), out=out) is out


@pytest.mark.parametrize("transfer, match", [
    (np.zeros((4, 9)), "dtype"),
    (np.zeros((4, 8), np.float32), "order"),
    (np.zeros((4, 9, 2), np.float32), "shape"),
    (np.zeros((4, 18), np.float32)[:, ::2], "contiguous"),
    ([[0.0]], "numpy array"),
])
def test_bad_transfer(transfer, match):
    with pytest.raises(PrtError, match=match):
        shade(transfer, np.zeros((9, 3)), np.ones(3))


def test_bad_light_albedo_out():
    T = np.zeros((4, 9), np.float32)
    with pytest.raises(PrtError, match="light must have shape"):
        shade(T, np.zeros((4, 3)), np.ones(3))
    with pytest.raises(PrtError, match="NaN"):
        shade(T, np.full((9, 3), np.nan), np.ones(3))
    with pytest.raises(PrtError, match="albedo must have shape"):
        shade(T, np.zeros((9, 3)), np.ones((3, 3)))
    with pytest.raises(PrtError, match="out must be"):
        shade(T, np.zeros((9, 3)), np.ones(3), out=np.empty((4, 3)))


@pytest.mark.parametrize("dtype", [np.float32, np.float16])
@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_transfer_is_caught_even_under_zero_light(dtype, bad):
    T = np.ones((100, 9), dtype)
    T[37, 4] = bad
    L = np.zeros((9, 3))  # Inf * 0 = NaN still propagates
    with pytest.raises(PrtError, match="1 of 100 vertices"):
        shade(T, L, np.ones(3))
    A = np.ones((100, 3))
    A[3, 1] = bad
    with pytest.raises(PrtError, match="albedo"):
        shade(np.ones((100, 9), dtype), np.ones((9, 3)), A)


def test_sh_layout_is_used_unchanged(rng):
    """shade is a plain dot product in prt.sh order: T = y(n) picks L reconstructed at n."""
    order = 4
    n = rng.normal(size=(50, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    T = sh.evaluate(n, order).astype(np.float32)
    L = rng.standard_normal((order * order, 3))
    np.testing.assert_allclose(shade(T, L, np.full(3, math.pi)),
                               sh.evaluate(n, order) @ L, rtol=1e-5, atol=1e-5)


def test_float32_overflow_is_reported():
    T = np.ones((3, 1), np.float32)
    with pytest.raises(PrtError, match="exceeds float32"):
        shade(T, np.full((1, 3), 1e300), np.ones(3))


# ------------------------------------------------------------------------ packed layout


@pytest.mark.parametrize("dtype", [np.float32, np.float16])
@pytest.mark.parametrize("per_channel", [False, True])
@pytest.mark.parametrize("V", [1, S.BLOCK - 1, S.BLOCK, S.BLOCK + 1, 1000])
def test_packed_equals_plain_bit_for_bit(rng, dtype, per_channel, V):
    """Both forms sum T_i L_i in float64 in increasing i per vertex and channel, without
    reassociation, so the float32 results are identical, not merely close."""
    C = 25
    shape = (V, C, 3) if per_channel else (V, C)
    T = (rng.standard_normal(shape) * 10.0 ** rng.integers(-6, 3, shape)).astype(dtype)
    L = rng.standard_normal((C, 3))
    A = rng.random((V, 3)).astype(np.float32)
    P = shading.prepare(T)
    assert P.shape == shape and P.dtype == dtype and P.n_vertices == V and P.n_coeffs == C
    assert P.kind.name == ("channel" if per_channel else "scalar")
    nb = -(-V // S.BLOCK)
    assert P.data.shape == ((nb, C, 3, S.BLOCK) if per_channel else (nb, C, S.BLOCK))
    assert P.nbytes == shading.transfer_bytes(P) == nb * S.BLOCK * T.itemsize * T[0].size
    np.testing.assert_array_equal(P.unpack(), T)
    plain, packed = shade(T, L, A), shade(P, L, A)
    np.testing.assert_array_equal(packed.view(np.uint32), plain.view(np.uint32))


def test_packed_layout_is_tiled_soa():
    V, C = 70, 4
    T = (np.arange(V)[:, None] * 10 + np.arange(C)).astype(np.float32)  # 10 v + i
    P = shading.prepare(T)
    assert P.data[1, 3, 5] == 10 * (S.BLOCK + 5) + 3  # tile 1, coefficient 3, lane 5
    assert np.all(P.data[1, :, V - S.BLOCK:] == 0)  # padding lanes are zero
    T3 = np.stack([T, T + 0.25, T + 0.5], axis=2)
    assert shading.prepare(T3).data[1, 3, 2, 5] == 10 * (S.BLOCK + 5) + 3.5
    assert not P.data.flags.writeable
    assert shading.prepare(P) is P


def test_prepare_accepts_any_layout_once(rng):
    T = rng.standard_normal((100, 18)).astype(np.float32)[:, ::2]  # non-contiguous view
    L = rng.standard_normal((9, 3))
    np.testing.assert_array_equal(shade(shading.prepare(T), L, np.ones(3)),
                                  shade(np.ascontiguousarray(T), L, np.ones(3)))
    with pytest.raises(PrtError, match="dtype"):
        shading.prepare(np.zeros((4, 9)))
    with pytest.raises(PrtError, match="light must have shape"):
        shade(shading.prepare(T), np.zeros((4, 3)), np.ones(3))


@pytest.mark.parametrize("per_channel", [False, True])
@pytest.mark.parametrize("dtype", [np.float32, np.float16])
@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_packed_non_finite_is_caught_even_under_zero_light(per_channel, dtype, bad):
    shape = (100, 9, 3) if per_channel else (100, 9)
    T = np.ones(shape, dtype)
    T[37, 4] = bad
    with pytest.raises(PrtError, match="1 of 100 vertices"):
        shade(shading.prepare(T), np.zeros((9, 3)), np.ones(3))
    A = np.ones((100, 3))
    A[99, 1] = bad  # in the last, padded tile
    with pytest.raises(PrtError, match="1 of 100 vertices"):
        shade(shading.prepare(np.ones(shape, dtype)), np.ones((9, 3)), A)


@pytest.mark.parametrize("per_channel", [False, True])
def test_every_finite_half_through_the_parallel_kernels(per_channel):
    """All 63488 finite float16 patterns (subnormals and signed zeros included) as transfer,
    decoded in the worker threads of both forms, against numpy's decode in float64.

    One coefficient with L_0 = pi and albedo 1 makes L_o = float32(t) exactly (t times
    pi / pi in float64 rounds back to the float32 t), so the check is exact.
    """
    bits = np.arange(1 << 16, dtype=np.uint16)
    h = bits.view(np.float16)
    h = h[np.isfinite(h)]
    T = np.repeat(h[:, None], 3, axis=1)[:, None, :] if per_channel else h[:, None]
    L = np.full((1, 3), math.pi)
    want = np.repeat(h.astype(np.float32)[:, None], 3, axis=1)
    for X in (T, shading.prepare(T)):
        got = shade(X, L, np.ones(3))
        np.testing.assert_array_equal(got, want)  # -0.0 sums to +0.0 (0.0 + -0.0): equal
        nz = want != 0
        assert np.all(np.signbit(got[nz]) == np.signbit(want[nz]))
