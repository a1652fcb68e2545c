"""Vector transfer: one transfer vector per vertex, shared by the three colour channels
(kind ``scalar``, plain shape (V, C): unshadowed and shadowed modes) or one per channel
(kind ``channel``, plain shape (V, C, 3): interreflected mode).

    L_o,c(v) = (rho_c(v) / pi) * sum_i T_(c),i(v) * L_c,i

Two storage forms, same results bit for bit:

* plain, the (V, C) / (V, C, 3) array as stored in a transfer file. The scalar kernels copy
  tiles of 64 vertices into a transposed L1 buffer so that the multiply-adds run across
  vertices in SIMD lanes (kernels are compiled without fastmath, so no sum may be
  reassociated); the transpose costs more than the read.
* packed (:meth:`VectorKind.pack`): a tiled structure of arrays, (V/B, C, B) for scalar and
  (V/B, C, 3, B) for per-channel transfer, B = :data:`BLOCK` vertices per tile, the last
  tile zero-padded. The innermost loop then runs over B contiguous vertices (it vectorises
  without reassociation or copy) and every byte is read once, in storage order: this is
  the form a renderer uses every frame. float32 transfer then streams at about the rate
  of a plain read of its bytes; float16 halves the bytes but not the float64 multiply-adds
  (3 per value for scalar transfer), which then bound it (``tools/bench.py``, ``shade``).

float16 transfer reaches the kernels as its uint16 bits (:mod:`prt.kinds.half`). Sums are
accumulated in float64, in increasing coefficient index i for every vertex and channel, in
both forms, so a float16 transfer loses nothing beyond its storage rounding, no realistic
lighting overflows, and the packed and plain forms agree exactly. Every kernel returns the
number of vertices whose result is non-finite (NaN/Inf in a vertex's transfer or albedo
makes its result non-finite), which proves the input clean without a second pass.
"""

import math

import numba
import numpy as np
from numba import prange

from prt._jit import jit, pjit
from prt.errors import PrtError
from prt.kinds.base import TransferKind
from prt.kinds.half import decode_half, half_to_f32
from prt.kinds.registry import register

_INV_PI = 1.0 / math.pi

#: Vertices per tile in the plain scalar kernels. The tile (C x 64 float64, 12.5 KiB at
#: order 5) stays in L1; 64 beat 32 and 256 on the development machine.
_TILE = 64

#: Vertices per tile of the packed layout: the innermost, contiguous loop of the packed
#: kernels. 64 float32 are four cache lines per coefficient; the three float64
#: accumulators (1.5 KiB) stay in L1.
BLOCK = 64


@jit
def _store(out, v, albedo, r, g, b):
    """out[v] = albedo[v]/pi * (r, g, b) in float32; returns 1 if any result is non-finite."""
    x = np.float32(albedo[v, 0] * _INV_PI * r)
    y = np.float32(albedo[v, 1] * _INV_PI * g)
    z = np.float32(albedo[v, 2] * _INV_PI * b)
    out[v, 0] = x
    out[v, 1] = y
    out[v, 2] = z
    return 0 if (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)) else 1


@jit
def _tile_dot(tile, L, albedo, v0, n, acc, out):
    """out[v0:v0+n] = albedo/pi * (tile^T L) for one tile; tile is (C, _TILE) float64.

    Returns the number of vertices whose result is non-finite.

    The innermost loop runs over the tile's vertices, which are independent, so it
    vectorises without reassociating any sum (kernels are compiled without fastmath).
    """
    C = tile.shape[0]
    B = _TILE
    for k in range(B):
        acc[0, k] = 0.0
        acc[1, k] = 0.0
        acc[2, k] = 0.0
    for i in range(C):
        l0 = L[i, 0]
        l1 = L[i, 1]
        l2 = L[i, 2]
        for k in range(B):
            t = tile[i, k]
            acc[0, k] += t * l0
            acc[1, k] += t * l1
            acc[2, k] += t * l2
    bad = 0
    for k in range(n):
        bad += _store(out, v0 + k, albedo, acc[0, k], acc[1, k], acc[2, k])
    return bad


# --------------------------------------------------------------------------- plain kernels


@pjit
def _shade_scalar_f32(T, L, albedo, nchunks, out):
    """Scalar float32 transfer (V, C): tiles of _TILE vertices, transposed into L1.

    Every kernel returns the number of vertices whose result is non-finite.
    """
    V, C = T.shape
    ntiles = (V + _TILE - 1) // _TILE
    per = (ntiles + nchunks - 1) // nchunks
    bad = 0
    for chunk in prange(nchunks):
        tile = np.zeros((C, _TILE))
        acc = np.empty((3, _TILE))
        for p in range(chunk * per, min(ntiles, (chunk + 1) * per)):
            v0 = p * _TILE
            n = min(_TILE, V - v0)
            for k in range(n):
                for i in range(C):
                    tile[i, k] = T[v0 + k, i]
            bad += _tile_dot(tile, L, albedo, v0, n, acc, out)
    return bad


@pjit
def _shade_scalar_f16(T, L, albedo, nchunks, out):
    """Scalar float16 transfer given as uint16 bits (V, C); decoded as it is transposed."""
    V, C = T.shape
    ntiles = (V + _TILE - 1) // _TILE
    per = (ntiles + nchunks - 1) // nchunks
    bad = 0
    for chunk in prange(nchunks):
        tile = np.zeros((C, _TILE))
        acc = np.empty((3, _TILE))
        for p in range(chunk * per, min(ntiles, (chunk + 1) * per)):
            v0 = p * _TILE
            n = min(_TILE, V - v0)
            for k in range(n):
                for i in range(C):
                    tile[i, k] = half_to_f32(T[v0 + k, i])
            bad += _tile_dot(tile, L, albedo, v0, n, acc, out)
    return bad


@pjit
def _shade_channel_f32(T, L, albedo, out):
    """Per-channel float32 transfer (V, C, 3): three independent sums per vertex."""
    V, C, _ = T.shape
    bad = 0
    for v in prange(V):
        r = 0.0
        g = 0.0
        b = 0.0
        for i in range(C):
            r += np.float64(T[v, i, 0]) * L[i, 0]
            g += np.float64(T[v, i, 1]) * L[i, 1]
            b += np.float64(T[v, i, 2]) * L[i, 2]
        bad += _store(out, v, albedo, r, g, b)
    return bad


@pjit
def _shade_channel_f16(T, C, L, albedo, nchunks, out):
    """Per-channel float16 transfer given as its flat uint16 bits (V * C * 3,): tiles of
    _TILE vertices decoded as one contiguous lane into L1, then summed per vertex."""
    C3 = 3 * C
    V = T.shape[0] // C3
    ntiles = (V + _TILE - 1) // _TILE
    per = (ntiles + nchunks - 1) // nchunks
    bad = 0
    for chunk in prange(nchunks):
        tile = np.empty(_TILE * C3, np.float32)
        for p in range(chunk * per, min(ntiles, (chunk + 1) * per)):
            v0 = p * _TILE
            n = min(_TILE, V - v0)
            decode_half(T[v0 * C3:(v0 + n) * C3], tile)
            for k in range(n):
                r = 0.0
                g = 0.0
                b = 0.0
                for i in range(C):
                    r += np.float64(tile[k * C3 + 3 * i]) * L[i, 0]
                    g += np.float64(tile[k * C3 + 3 * i + 1]) * L[i, 1]
                    b += np.float64(tile[k * C3 + 3 * i + 2]) * L[i, 2]
                bad += _store(out, v0 + k, albedo, r, g, b)
    return bad


# -------------------------------------------------------------------------- packed kernels


@jit
def _store_block(out, v0, n, albedo, a0, a1, a2):
    """_store for the first n vertices of a tile starting at v0; returns the bad count."""
    bad = 0
    for k in range(n):
        bad += _store(out, v0 + k, albedo, a0[k], a1[k], a2[k])
    return bad


@pjit
def _shade_packed_scalar_f32(P, V, L, albedo, nchunks, out):
    """Packed scalar float32 transfer (V/B, C, B): per tile and coefficient, one
    contiguous lane of B vertices times the three channels' L_i."""
    nb, C, _ = P.shape
    per = (nb + nchunks - 1) // nchunks
    bad = 0
    for chunk in prange(nchunks):
        a0 = np.empty(BLOCK)
        a1 = np.empty(BLOCK)
        a2 = np.empty(BLOCK)
        for p in range(chunk * per, min(nb, (chunk + 1) * per)):
            a0[:] = 0.0
            a1[:] = 0.0
            a2[:] = 0.0
            for i in range(C):
                l0 = L[i, 0]
                l1 = L[i, 1]
                l2 = L[i, 2]
                for k in range(BLOCK):
                    t = np.float64(P[p, i, k])
                    a0[k] += t * l0
                    a1[k] += t * l1
                    a2[k] += t * l2
            v0 = p * BLOCK
            bad += _store_block(out, v0, min(BLOCK, V - v0), albedo, a0, a1, a2)
    return bad


@pjit
def _shade_packed_scalar_f16(P, V, L, albedo, nchunks, out):
    """Packed scalar float16 transfer as uint16 bits (V/B, C, B), decoded lane by lane."""
    nb, C, _ = P.shape
    per = (nb + nchunks - 1) // nchunks
    bad = 0
    for chunk in prange(nchunks):
        a0 = np.empty(BLOCK)
        a1 = np.empty(BLOCK)
        a2 = np.empty(BLOCK)
        for p in range(chunk * per, min(nb, (chunk + 1) * per)):
            a0[:] = 0.0
            a1[:] = 0.0
            a2[:] = 0.0
            for i in range(C):
                l0 = L[i, 0]
                l1 = L[i, 1]
                l2 = L[i, 2]
                for k in range(BLOCK):
                    t = np.float64(half_to_f32(P[p, i, k]))
                    a0[k] += t * l0
                    a1[k] += t * l1
                    a2[k] += t * l2
            v0 = p * BLOCK
            bad += _store_block(out, v0, min(BLOCK, V - v0), albedo, a0, a1, a2)
    return bad


@pjit
def _shade_packed_channel_f32(P, V, L, albedo, nchunks, out):
    """Packed per-channel float32 transfer (V/B, C, 3, B): one lane per channel."""
    nb, C, _, _ = P.shape
    per = (nb + nchunks - 1) // nchunks
    bad = 0
    for chunk in prange(nchunks):
        a0 = np.empty(BLOCK)
        a1 = np.empty(BLOCK)
        a2 = np.empty(BLOCK)
        for p in range(chunk * per, min(nb, (chunk + 1) * per)):
            a0[:] = 0.0
            a1[:] = 0.0
            a2[:] = 0.0
            for i in range(C):
                l0 = L[i, 0]
                l1 = L[i, 1]
                l2 = L[i, 2]
                for k in range(BLOCK):
                    a0[k] += np.float64(P[p, i, 0, k]) * l0
                for k in range(BLOCK):
                    a1[k] += np.float64(P[p, i, 1, k]) * l1
                for k in range(BLOCK):
                    a2[k] += np.float64(P[p, i, 2, k]) * l2
            v0 = p * BLOCK
            bad += _store_block(out, v0, min(BLOCK, V - v0), albedo, a0, a1, a2)
    return bad


@pjit
def _shade_packed_channel_f16(P, V, L, albedo, nchunks, out):
    """Packed per-channel float16 transfer as uint16 bits (V/B, C, 3, B)."""
    nb, C, _, _ = P.shape
    per = (nb + nchunks - 1) // nchunks
    bad = 0
    for chunk in prange(nchunks):
        a0 = np.empty(BLOCK)
        a1 = np.empty(BLOCK)
        a2 = np.empty(BLOCK)
        for p in range(chunk * per, min(nb, (chunk + 1) * per)):
            a0[:] = 0.0
            a1[:] = 0.0
            a2[:] = 0.0
            for i in range(C):
                l0 = L[i, 0]
                l1 = L[i, 1]
                l2 = L[i, 2]
                for k in range(BLOCK):
                    a0[k] += np.float64(half_to_f32(P[p, i, 0, k])) * l0
                for k in range(BLOCK):
                    a1[k] += np.float64(half_to_f32(P[p, i, 1, k])) * l1
                for k in range(BLOCK):
                    a2[k] += np.float64(half_to_f32(P[p, i, 2, k])) * l2
            v0 = p * BLOCK
            bad += _store_block(out, v0, min(BLOCK, V - v0), albedo, a0, a1, a2)
    return bad


@pjit
def _pack_scalar(T, P):
    """P[p, i, k] = T[p*B + k, i] for every vertex (P zero-filled, so padding stays 0)."""
    nb, C, B = P.shape
    V = T.shape[0]
    for p in prange(nb):
        for k in range(min(B, V - p * B)):
            for i in range(C):
                P[p, i, k] = T[p * B + k, i]


@pjit
def _pack_channel(T, P):
    """P[p, i, c, k] = T[p*B + k, i, c] for every vertex (P zero-filled)."""
    nb, C, _, B = P.shape
    V = T.shape[0]
    for p in prange(nb):
        for k in range(min(B, V - p * B)):
            for i in range(C):
                for c in range(3):
                    P[p, i, c, k] = T[p * B + k, i, c]


def _nchunks(n):
    # One chunk of tiles per thread: the work per tile is uniform, and more chunks measured
    # slower (each allocates its buffers).
    return max(1, min(numba.get_num_threads(), n))


def _bits(a):
    """The array numba reads: float16 as its uint16 bits (numba has no float16)."""
    return a.view(np.uint16) if a.dtype == np.float16 else a


class VectorKind(TransferKind):
    """Transfer vectors per vertex: ``channels`` 1 (kind ``scalar``) or 3 (``channel``)."""

    members = ("coeffs",)

    def __init__(self, name, channels):
        self.name = name
        self.channels = channels
        self.shape_rule = "(V, C)" if channels == 1 else "(V, C, 3)"

    def matches(self, shape):
        shape = tuple(shape)
        if self.channels == 1:
            return len(shape) == 2
        return len(shape) == 3 and shape[2] == 3

    def plain_shape(self, n_vertices, n_coeffs):
        return (n_vertices, n_coeffs) if self.channels == 1 else (n_vertices, n_coeffs, 3)

    def check(self, coeffs):
        if not isinstance(coeffs, np.ndarray):
            raise PrtError(f"transfer must be a numpy array, got {type(coeffs).__name__}")
        if coeffs.dtype not in (np.float32, np.float16):
            raise PrtError(f"transfer dtype must be float32 or float16, got {coeffs.dtype}"
                           " (convert once with .astype(np.float32), not per frame)")
        if not self.matches(coeffs.shape):
            raise PrtError(f"{self.name} transfer must have shape {self.shape_rule}, got "
                           f"{coeffs.shape}")
        C = coeffs.shape[1]
        if C < 1 or math.isqrt(C) ** 2 != C:
            raise PrtError(f"transfer has {C} coefficients per vertex; expected order**2")
        return coeffs.shape[0], C

    def pack(self, coeffs):
        V, C = self.check(coeffs)
        nb = -(-V // BLOCK)
        shape = (nb, C, BLOCK) if self.channels == 1 else (nb, C, 3, BLOCK)
        data = np.zeros(shape, coeffs.dtype)
        # Bits, not values: a float16 array is copied as uint16.
        (_pack_scalar if self.channels == 1 else _pack_channel)(_bits(coeffs), _bits(data))
        data.flags.writeable = False  # shared by every frame; mutate the source and re-pack
        return data

    def unpack(self, data, n_vertices, n_coeffs):
        nb = data.shape[0]
        if self.channels == 1:
            plain = data.transpose(0, 2, 1).reshape(nb * BLOCK, n_coeffs)
        else:
            plain = data.transpose(0, 3, 1, 2).reshape(nb * BLOCK, n_coeffs, 3)
        return np.ascontiguousarray(plain[:n_vertices])

    def shade(self, data, n_vertices, light, albedo, out, packed):
        T = _bits(data)
        half = data.dtype == np.float16
        if packed:
            n = _nchunks(T.shape[0])
            if self.channels == 1:
                kernel = _shade_packed_scalar_f16 if half else _shade_packed_scalar_f32
            else:
                kernel = _shade_packed_channel_f16 if half else _shade_packed_channel_f32
            return kernel(T, n_vertices, light, albedo, n, out)
        n = _nchunks(-(-n_vertices // _TILE))
        if self.channels == 1:
            return (_shade_scalar_f16 if half else _shade_scalar_f32)(T, light, albedo, n, out)
        if not half:
            return _shade_channel_f32(T, light, albedo, out)
        return _shade_channel_f16(T.reshape(-1), T.shape[1], light, albedo, n, out)

    def to_members(self, coeffs):
        return {"coeffs": coeffs}

    def from_members(self, read):
        return read("coeffs")


SCALAR = register(VectorKind("scalar", 1))
CHANNEL = register(VectorKind("channel", 3))
