"""Per-vertex shading: the dot product of SH transfer with SH lighting (numba).

For every vertex v and colour channel c (ARCHITECTURE.md, "Transfer"):

    L_o,c(v) = (rho_c(v) / pi) * sum_i T_(c),i(v) * L_c,i

where T is the transfer of incident irradiance (no albedo), either scalar, shape (V, C),
shared by the three channels (unshadowed and shadowed modes), or per channel, shape
(V, C, 3) (interreflected mode); L is the (C, 3) radiance coefficients of the lighting
(index i = l*(l+1) + m, see ``prt.sh``) and rho the linear-RGB vertex albedo. The result is
outgoing radiance in the units of the environment map.

The work is memory-bound by design: each transfer value is read exactly once, in storage
order, and used for 3 (scalar) or 1 (per-channel) multiply-adds. The scalar kernels copy
tiles of 64 vertices into a transposed L1 buffer so that the multiply-adds run across
vertices in SIMD lanes; without that (no fastmath, so no reassociated sums) the scalar
case is bound by arithmetic, not memory. Transfer may be stored as float32 or float16
(half the bytes). numba has no float16 type on the CPU, so float16 transfer is passed to
the kernels as its raw uint16 bits and decoded exactly through a 65536-entry table
(``_HALF_TABLE``).

Sums are accumulated in float64, so a float16 transfer loses nothing beyond its storage
rounding and no realistic lighting overflows. The public :func:`shade` validates; the
``_shade_*`` kernels only compute.
"""

import math

import numba
import numpy as np
from numba import prange

from prt._jit import jit, pjit
from prt.errors import PrtError

__all__ = ["shade", "transfer_bytes"]

_INV_PI = 1.0 / math.pi

#: Every float16 bit pattern decoded to float32 (256 KiB, stays in L2): numba has no
#: float16 type on the CPU, so half transfer is read as uint16 bits and looked up here.
#: The decode is exact (float32 holds every float16 value); Inf/NaN stay non-finite.
_HALF_TABLE = np.arange(1 << 16, dtype=np.uint16).view(np.float16).astype(np.float32)

#: Vertices per tile in the scalar kernels. The tile (C x 64 float64, 12.5 KiB at
#: order 5) stays in L1; 64 beat 32 and 256 on the development machine.
_TILE = 64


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
def _shade_scalar_f16(T, L, albedo, table, nchunks, out):
    """Scalar float16 transfer given as uint16 bits (V, C); decoded through ``table``."""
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
                    tile[i, k] = table[T[v0 + k, i]]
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
def _shade_channel_f16(T, L, albedo, table, out):
    """Per-channel float16 transfer given as uint16 bits (V, C, 3)."""
    V, C, _ = T.shape
    bad = 0
    for v in prange(V):
        r = 0.0
        g = 0.0
        b = 0.0
        for i in range(C):
            r += np.float64(table[T[v, i, 0]]) * L[i, 0]
            g += np.float64(table[T[v, i, 1]]) * L[i, 1]
            b += np.float64(table[T[v, i, 2]]) * L[i, 2]
        bad += _store(out, v, albedo, r, g, b)
    return bad


def transfer_bytes(transfer) -> int:
    """Bytes one :func:`shade` call streams from ``transfer`` (its ``nbytes``)."""
    return int(np.asarray(transfer).nbytes)


def _check_transfer(transfer):
    if not isinstance(transfer, np.ndarray):
        raise PrtError(f"transfer must be a numpy array, got {type(transfer).__name__}")
    if transfer.dtype not in (np.float32, np.float16):
        raise PrtError(f"transfer dtype must be float32 or float16, got {transfer.dtype}"
                       " (convert once with .astype(np.float32), not per frame)")
    if transfer.ndim not in (2, 3) or (transfer.ndim == 3 and transfer.shape[2] != 3):
        raise PrtError(f"transfer must have shape (V, C) or (V, C, 3), got {transfer.shape}")
    C = transfer.shape[1]
    if C < 1 or math.isqrt(C) ** 2 != C:
        raise PrtError(f"transfer has {C} coefficients per vertex; expected order**2")
    if not transfer.flags.c_contiguous:
        raise PrtError("transfer must be C-contiguous (it is streamed in storage order);"
                       " use np.ascontiguousarray once, not per frame")


def shade(transfer, light, albedo, out=None):
    """Outgoing radiance at every vertex: ``(albedo/pi) * transfer . light``.

    Parameters
    ----------
    transfer : (V, C) or (V, C, 3) float32 or float16 ndarray, C-contiguous
        Transfer of incident irradiance per vertex (no albedo), C = order**2 coefficients
        in ``prt.sh`` order (i = l*(l+1) + m). (V, C) is shared by the R, G, B channels;
        (V, C, 3) holds one transfer vector per channel.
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

    # One chunk of tiles per thread: the work per tile is uniform, and more chunks measured
    # slower (each allocates its tile).
    nchunks = max(1, min(numba.get_num_threads(), (V + _TILE - 1) // _TILE))
    if transfer.ndim == 2 and transfer.dtype == np.float32:
        bad = _shade_scalar_f32(transfer, light, albedo, nchunks, out)
    elif transfer.ndim == 2:
        bad = _shade_scalar_f16(transfer.view(np.uint16), light, albedo, _HALF_TABLE,
                                nchunks, out)
    elif transfer.dtype == np.float32:
        bad = _shade_channel_f32(transfer, light, albedo, out)
    else:
        bad = _shade_channel_f16(transfer.view(np.uint16), light, albedo, _HALF_TABLE, out)

    if bad:
        raise PrtError(f"shading produced NaN/Inf at {bad} of {V} vertices: the transfer or "
                       "albedo contains NaN or Inf there (corrupt transfer file?), or the "
                       "radiance exceeds float32")
    return out
