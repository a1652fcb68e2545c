"""Per-vertex shading: the dot product of SH transfer with SH lighting (numba).

For every vertex v and colour channel c (ARCHITECTURE.md, "Transfer"):

    L_o,c(v) = (rho_c(v) / pi) * sum_i T_(c),i(v) * L_c,i

where T is the transfer of incident irradiance (no albedo), either scalar, shape (V, C),
shared by the three channels (unshadowed and shadowed modes), or per channel, shape
(V, C, 3) (interreflected mode); L is the (C, 3) radiance coefficients of the lighting
(index i = l*(l+1) + m, see ``prt.sh``) and rho the linear-RGB vertex albedo. The result is
outgoing radiance in the units of the environment map.

Two storage forms, same results bit for bit:

* plain, the (V, C) / (V, C, 3) array as stored in a transfer file. The scalar kernels copy
  tiles of 64 vertices into a transposed L1 buffer so that the multiply-adds run across
  vertices in SIMD lanes (kernels are compiled without fastmath, so no sum may be
  reassociated); the transpose costs more than the read.
* packed, made once by :func:`prepare` (``PackedTransfer``): a tiled structure of arrays,
  (V/B, C, B) for scalar and (V/B, C, 3, B) for per-channel transfer, B = ``BLOCK``
  vertices per tile, the last tile zero-padded. The innermost loop then runs over B
  contiguous vertices (it vectorises without reassociation or copy) and every byte is read
  once, in storage order: this is the form a renderer uses every frame. float32 transfer
  then streams at about the rate of a plain read of its bytes; float16 halves the bytes
  but not the float64 multiply-adds (3 per value for scalar transfer), which then bound
  it (see ``tools/bench.py``, stage ``shade``).

Transfer may be stored as float32 or float16 (half the bytes). numba has no float16 type on
the CPU, so float16 transfer is passed to the kernels as its raw uint16 bits and decoded
exactly with 32-bit integer bit arithmetic and one exact power-of-two multiply, which
vectorise over contiguous lanes (:func:`_half_to_f32`): every one of the 65536 bit
patterns, subnormals, signed zeros, Inf and NaN payloads included, gives the float32 bits
numpy's ``astype`` gives.

Sums are accumulated in float64, in increasing coefficient index i for every vertex and
channel, in both forms, so a float16 transfer loses nothing beyond its storage rounding, no
realistic lighting overflows, and the packed and plain forms agree exactly. The public
:func:`shade` validates; the ``_shade_*`` kernels only compute.
"""

import math

import numba
import numpy as np
from llvmlite import ir
from numba import prange, types
from numba.extending import intrinsic

from prt._jit import jit, pjit
from prt.errors import PrtError

__all__ = ["BLOCK", "PackedTransfer", "prepare", "shade", "transfer_bytes"]

_INV_PI = 1.0 / math.pi

#: Vertices per tile in the plain scalar kernels. The tile (C x 64 float64, 12.5 KiB at
#: order 5) stays in L1; 64 beat 32 and 256 on the development machine.
_TILE = 64

#: Vertices per tile of the packed layout (``prepare``): the innermost, contiguous loop of
#: the packed kernels. 64 float32 are four cache lines per coefficient; the three float64
#: accumulators (1.5 KiB) stay in L1.
BLOCK = 64


@intrinsic
def _half_bits_to_f32(typingctx, h):
    """float32 value of the float16 bit pattern ``h`` (uint16), in 32-bit integer lanes.

    numba types integer arithmetic as int64, which halves the SIMD width of a decode
    loop, so the bit arithmetic is written here in 32-bit LLVM IR, branch-free (one
    select), so that loops over contiguous lanes vectorise:

    * sign moved from bit 15 to bit 31, exponent and mantissa shifted left by 13: read as
      float32, that is the half value times 2^-112 exactly (half subnormals become float32
      subnormals, whose scale matches), so one multiply by 2^112 gives the value: exact,
      as the product is representable (a power-of-two scaling into the normal range);
    * Inf/NaN (exponent 31): exponent field set to 255, the NaN payload kept as numpy
      keeps it.

    Subnormal halves rely on IEEE subnormal arithmetic (MXCSR DAZ off, the default that
    numpy, numba and Embree leave alone); ``test_shade`` checks all 65536 patterns.
    """
    if h != types.uint16:
        return None

    def codegen(context, builder, signature, args):
        i32, f32 = ir.IntType(32), ir.FloatType()

        def c(v):
            return ir.Constant(i32, v)

        x = builder.zext(args[0], i32)
        em = builder.and_(x, c(0x7FFF))
        sign = builder.shl(builder.and_(x, c(0x8000)), c(16))
        o = builder.or_(builder.shl(em, c(13)), sign)
        value = builder.fmul(builder.bitcast(o, f32), ir.Constant(f32, 2.0 ** 112))
        special = builder.icmp_unsigned(">=", em, c(0x7C00))
        inf_nan = builder.bitcast(builder.or_(o, c(0x7F800000)), f32)
        return builder.select(special, inf_nan, value)

    return types.float32(types.uint16), codegen


@jit
def _half_to_f32(h):
    """float32 value of float16 bits ``h`` (uint16); exact for all 65536 patterns.

    A jitted wrapper of :func:`_half_bits_to_f32` so that the kernels' ``py_func`` (and
    tests) can call it from Python too.
    """
    return _half_bits_to_f32(h)


@jit
def _decode_half(bits, out):
    """out[k] = float32 value of the float16 bit patterns bits[k] (1-D uint16 -> float32)."""
    for k in range(bits.shape[0]):
        out[k] = _half_to_f32(bits[k])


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
                    tile[i, k] = _half_to_f32(T[v0 + k, i])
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
            _decode_half(T[v0 * C3:(v0 + n) * C3], tile)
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
                    t = np.float64(_half_to_f32(P[p, i, k]))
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
                    a0[k] += np.float64(_half_to_f32(P[p, i, 0, k])) * l0
                for k in range(BLOCK):
                    a1[k] += np.float64(_half_to_f32(P[p, i, 1, k])) * l1
                for k in range(BLOCK):
                    a2[k] += np.float64(_half_to_f32(P[p, i, 2, k])) * l2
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


# ------------------------------------------------------------------------------ public API


class PackedTransfer:
    """Transfer in the tiled layout the packed kernels stream (made by :func:`prepare`).

    Attributes
    ----------
    data : (V/B, C, B) or (V/B, C, 3, B) float32 or float16 ndarray, read-only
        Tile p, coefficient i, [channel c,] lane k holds T_(c),i of vertex p*B + k, with
        B = ``BLOCK``; lanes past the last vertex are zero.
    n_vertices : int, V
    n_coeffs : int, C = order**2
    channels : int, 1 (scalar transfer, shared by R, G, B) or 3 (per-channel)
    dtype : numpy.dtype, float32 or float16, the storage type of the source transfer
    shape : tuple, the plain shape, (V, C) or (V, C, 3)
    nbytes : int, bytes one :func:`shade` call streams (``data.nbytes``, padding included)
    """

    __slots__ = ("data", "n_vertices", "n_coeffs", "channels")

    def __init__(self, data, n_vertices, n_coeffs, channels):
        self.data = data
        self.n_vertices = int(n_vertices)
        self.n_coeffs = int(n_coeffs)
        self.channels = int(channels)

    @property
    def dtype(self):
        return self.data.dtype

    @property
    def shape(self):
        V, C = self.n_vertices, self.n_coeffs
        return (V, C) if self.channels == 1 else (V, C, 3)

    @property
    def nbytes(self):
        return int(self.data.nbytes)

    def unpack(self):
        """The plain (V, C) or (V, C, 3) array (a new C-contiguous copy)."""
        nb = self.data.shape[0]
        if self.channels == 1:
            plain = self.data.transpose(0, 2, 1).reshape(nb * BLOCK, self.n_coeffs)
        else:
            plain = self.data.transpose(0, 3, 1, 2).reshape(nb * BLOCK, self.n_coeffs, 3)
        return np.ascontiguousarray(plain[: self.n_vertices])

    def __repr__(self):
        return (f"PackedTransfer(shape={self.shape}, dtype={self.dtype.name}, "
                f"block={BLOCK}, nbytes={self.nbytes})")


def prepare(transfer):
    """Pack a transfer once (at load time) into the layout every frame streams fastest.

    Parameters
    ----------
    transfer : (V, C) or (V, C, 3) float32 or float16 ndarray, or PackedTransfer
        As :func:`shade` takes it; a PackedTransfer is returned unchanged. Any memory
        layout is accepted here (this is the one copy).

    Returns
    -------
    PackedTransfer
        Same values and dtype, tiled as (V/B, C, B) or (V/B, C, 3, B), B = ``BLOCK``,
        zero-padded to a whole tile. :func:`shade` gives bit-for-bit the same result for
        it as for ``transfer``.
    """
    if isinstance(transfer, PackedTransfer):
        return transfer
    _check_transfer(transfer, need_contiguous=False)
    V, C = transfer.shape[:2]
    nb = -(-V // BLOCK)
    shape = (nb, C, BLOCK) if transfer.ndim == 2 else (nb, C, 3, BLOCK)
    data = np.zeros(shape, transfer.dtype)
    # Bits, not values: a float16 array is copied as uint16 (numba has no float16).
    bits = np.uint16 if transfer.dtype == np.float16 else np.float32
    (_pack_scalar if transfer.ndim == 2 else _pack_channel)(transfer.view(bits), data.view(bits))
    data.flags.writeable = False  # shared by every frame; mutate the source and re-pack
    return PackedTransfer(data, V, C, 1 if transfer.ndim == 2 else 3)


def transfer_bytes(transfer) -> int:
    """Bytes one :func:`shade` call streams from ``transfer`` (its ``nbytes``)."""
    if isinstance(transfer, PackedTransfer):
        return transfer.nbytes
    return int(np.asarray(transfer).nbytes)


def _check_transfer(transfer, need_contiguous=True):
    if not isinstance(transfer, np.ndarray):
        raise PrtError(f"transfer must be a numpy array or PackedTransfer, got "
                       f"{type(transfer).__name__}")
    if transfer.dtype not in (np.float32, np.float16):
        raise PrtError(f"transfer dtype must be float32 or float16, got {transfer.dtype}"
                       " (convert once with .astype(np.float32), not per frame)")
    if transfer.ndim not in (2, 3) or (transfer.ndim == 3 and transfer.shape[2] != 3):
        raise PrtError(f"transfer must have shape (V, C) or (V, C, 3), got {transfer.shape}")
    C = transfer.shape[1]
    if C < 1 or math.isqrt(C) ** 2 != C:
        raise PrtError(f"transfer has {C} coefficients per vertex; expected order**2")
    if need_contiguous and not transfer.flags.c_contiguous:
        raise PrtError("transfer must be C-contiguous (it is streamed in storage order);"
                       " use np.ascontiguousarray or prt.shade.prepare once, not per frame")


def shade(transfer, light, albedo, out=None):
    """Outgoing radiance at every vertex: ``(albedo/pi) * transfer . light``.

    Parameters
    ----------
    transfer : (V, C) or (V, C, 3) float32 or float16 ndarray, C-contiguous, or PackedTransfer
        Transfer of incident irradiance per vertex (no albedo), C = order**2 coefficients
        in ``prt.sh`` order (i = l*(l+1) + m). (V, C) is shared by the R, G, B channels;
        (V, C, 3) holds one transfer vector per channel. A :class:`PackedTransfer` from
        :func:`prepare` gives the same result, faster (the form to use every frame).
    light : (C, 3) array_like, float
        Radiance coefficients of the lighting, L_i = integral of L(w) y_i(w) dw, same
        order as ``transfer`` (truncate or zero-pad a lighting of another order first).
    albedo : (V, 3) or (3,) array_like, float
        Linear-RGB diffuse albedo rho per vertex (or one for all), usually in [0, 1].
    out : (V, 3) float32 ndarray, C-contiguous, optional
        Where to write the result (reused across frames to avoid allocation).

    Returns
    -------
    (V, 3) float32 ndarray
        Outgoing radiance L_o per vertex and channel, in the environment map's units.

    Raises
    ------
    PrtError
        On wrong shapes, dtypes, non-contiguous transfer, or non-finite input.

    Notes
    -----
    Finiteness of ``transfer`` and ``albedo`` is checked on the output, inside the
    kernels as each result is stored: any NaN or Inf in a vertex's transfer or albedo
    makes that vertex's result non-finite (Inf * 0 is NaN), so counting non-finite
    results proves the (V, C) input clean without a second pass over it (which would
    double the cost of this memory-bound call).
    """
    packed = isinstance(transfer, PackedTransfer)
    if packed:
        V, C = transfer.n_vertices, transfer.n_coeffs
    else:
        _check_transfer(transfer)
        V, C = transfer.shape[:2]
    light = np.asarray(light, dtype=np.float64)
    if light.shape != (C, 3):
        raise PrtError(f"light must have shape ({C}, 3) to match the transfer's {C} "
                       f"coefficients, got {light.shape}")
    if not np.all(np.isfinite(light)):
        raise PrtError("light coefficients contain NaN or Inf")
    light = np.ascontiguousarray(light)
    albedo = np.asarray(albedo, dtype=np.float32)
    if albedo.shape == (3,):
        albedo = np.broadcast_to(albedo, (V, 3))
    if albedo.shape != (V, 3):
        raise PrtError(f"albedo must have shape ({V}, 3) or (3,), got {albedo.shape}")
    albedo = np.ascontiguousarray(albedo)
    if out is None:
        out = np.empty((V, 3), dtype=np.float32)
    elif (not isinstance(out, np.ndarray) or out.shape != (V, 3) or out.dtype != np.float32
          or not out.flags.c_contiguous or not out.flags.writeable):
        raise PrtError(f"out must be a writeable C-contiguous ({V}, 3) float32 array")

    if packed:
        bad = _shade_packed(transfer, light, albedo, out)
    else:
        bad = _shade_plain(transfer, light, albedo, out)
    if bad:
        raise PrtError(f"shading produced NaN/Inf at {bad} of {V} vertices: the transfer or "
                       "albedo contains NaN or Inf there (corrupt transfer file?), or the "
                       "radiance exceeds float32")
    return out


def _nchunks(n):
    # One chunk of tiles per thread: the work per tile is uniform, and more chunks measured
    # slower (each allocates its buffers).
    return max(1, min(numba.get_num_threads(), n))


def _shade_plain(T, light, albedo, out):
    V = T.shape[0]
    if T.ndim == 2 and T.dtype == np.float32:
        return _shade_scalar_f32(T, light, albedo, _nchunks(-(-V // _TILE)), out)
    if T.ndim == 2:
        return _shade_scalar_f16(T.view(np.uint16), light, albedo, _nchunks(-(-V // _TILE)),
                                 out)
    if T.dtype == np.float32:
        return _shade_channel_f32(T, light, albedo, out)
    return _shade_channel_f16(T.view(np.uint16).reshape(-1), T.shape[1], light, albedo,
                              _nchunks(-(-V // _TILE)), out)


def _shade_packed(pt, light, albedo, out):
    P, V = pt.data, pt.n_vertices
    n = _nchunks(P.shape[0])
    if pt.channels == 1 and P.dtype == np.float32:
        return _shade_packed_scalar_f32(P, V, light, albedo, n, out)
    if pt.channels == 1:
        return _shade_packed_scalar_f16(P.view(np.uint16), V, light, albedo, n, out)
    if P.dtype == np.float32:
        return _shade_packed_channel_f32(P, V, light, albedo, n, out)
    return _shade_packed_channel_f16(P.view(np.uint16), V, light, albedo, n, out)
