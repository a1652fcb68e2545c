"""prt.shade: per-vertex T . L against float64 numpy, closed forms, py_func and bad input."""

import math

import numpy as np
import pytest

from prt import sh, zonal
from prt import shade as S
from prt.errors import PrtError
from prt.shade import shade


def _reference(T, L, albedo):
    """float64 numpy oracle of L_o,c = rho_c / pi * sum_i T_(c),i L_c,i."""
    T = T.astype(np.float64)
    if T.ndim == 2:
        s = T @ L
    else:
        s = np.einsum("vic,ic->vc", T, L)
    return albedo / math.pi * s


@pytest.mark.parametrize("dtype", [np.float32, np.float16])
@pytest.mark.parametrize("per_channel", [False, True])
@pytest.mark.parametrize("V", [1, 63, 64, 65, 1000])  # around the 64-vertex tile size
def test_matches_float64_reference(rng, dtype, per_channel, V):
    C = 16
    shape = (V, C, 3) if per_channel else (V, C)
    T = rng.standard_normal(shape).astype(dtype)
    L = rng.standard_normal((C, 3))
    A = rng.random((V, 3)).astype(np.float32)
    got = shade(T, L, A)
    ref = _reference(T, L, A)
    # The kernel decodes T exactly and sums in float64; the only rounding beyond the
    # oracle's is the final float32 store (relative 2^-24) and float64 sum-order
    # differences (~C eps), so 1e-6 relative to the sum of |terms| is generous.
    scale = _reference(np.abs(T.astype(np.float64)), np.abs(L), A) + 1e-30
    assert got.dtype == np.float32 and got.shape == (V, 3)
    assert np.all(np.abs(got - ref) <= 1e-6 * scale)


def _kernel_inputs(rng, V=70, C=9):
    T = rng.standard_normal((V, C)).astype(np.float32)
    T3 = rng.standard_normal((V, C, 3)).astype(np.float32)
    L = rng.standard_normal((C, 3))
    A = rng.random((V, 3)).astype(np.float32)
    return T, T3, L, A


def test_scalar_f32_kernel_matches_py_func(rng):
    T, _, L, A = _kernel_inputs(rng)
    a, b = np.empty((len(T), 3), np.float32), np.empty((len(T), 3), np.float32)
    assert S._shade_scalar_f32(T, L, A, 2, a) == S._shade_scalar_f32.py_func(T, L, A, 2, b) == 0
    np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-7)


def test_scalar_f16_kernel_matches_py_func(rng):
    T, _, L, A = _kernel_inputs(rng)
    H = T.astype(np.float16).view(np.uint16)
    a, b = np.empty((len(T), 3), np.float32), np.empty((len(T), 3), np.float32)
    assert S._shade_scalar_f16(H, L, A, S._HALF_TABLE, 3, a) == 0
    assert S._shade_scalar_f16.py_func(H, L, A, S._HALF_TABLE, 3, b) == 0
    np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-7)


def test_channel_kernels_match_py_func(rng):
    _, T3, L, A = _kernel_inputs(rng)
    a, b = np.empty((len(T3), 3), np.float32), np.empty((len(T3), 3), np.float32)
    T3[4, 1, 2] = np.inf
    assert S._shade_channel_f32(T3, L, A, a) == S._shade_channel_f32.py_func(T3, L, A, b) == 1
    np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-7)
    H = T3.astype(np.float16).view(np.uint16)
    assert S._shade_channel_f16(H, L, A, S._HALF_TABLE, a) == 1
    assert S._shade_channel_f16.py_func(H, L, A, S._HALF_TABLE, b) == 1
    np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-7)


def test_tile_dot_matches_py_func(rng):
    C = 4
    tile = rng.standard_normal((C, S._TILE))
    L = rng.standard_normal((C, 3))
    A = rng.random((S._TILE + 5, 3)).astype(np.float32)
    a = np.zeros((S._TILE + 5, 3), np.float32)
    b = np.zeros_like(a)
    tile[1, 2] = np.nan  # vertex 5 + 2 becomes non-finite: counted, not raised
    assert S._tile_dot(tile, L, A, 5, 7, np.empty((3, S._TILE)), a) == 1
    assert S._tile_dot.py_func(tile, L, A, 5, 7, np.empty((3, S._TILE)), b) == 1
    assert np.all(np.isnan(a[7])) and np.all(np.isnan(b[7]))
    np.testing.assert_allclose(a, b, rtol=1e-6)  # NaNs compare equal here
    assert np.all(a[:5] == 0) and np.all(a[12:] == 0)  # writes only its n vertices


def test_half_table_is_exact():
    bits = np.arange(1 << 16, dtype=np.uint16)
    h = bits.view(np.float16)
    finite = np.isfinite(h)
    np.testing.assert_array_equal(S._HALF_TABLE[finite], h[finite].astype(np.float32))
    assert not np.any(np.isfinite(S._HALF_TABLE[~finite]))


def test_white_furnace_unshadowed(rng):
    """Unshadowed clamped-cosine transfer, constant radiance 1, albedo 1 -> radiance 1.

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
    out = shade(T, L, np.ones(3))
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
