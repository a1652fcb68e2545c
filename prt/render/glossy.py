"""Per-pixel shading of glossy surfaces: the view-dependent part of a frame.

A glossy vertex's light depends on the view, so it is not interpolated as a colour
(Gouraud highlights would smear across triangles). Instead the *transferred radiance*
L_T (C, 3) per glossy vertex (:meth:`prt.kinds.glossy.GlossyKind.transferred`, one
matrix-vector product per vertex per frame) is interpolated, and the BRDF is evaluated at
each camera sample's own view direction wo and interpolated shading normal n (the
barycentric blend of the vertex normals, renormalised):

    pixel += (1/spp) sum over samples s on glossy faces of
             sum_q w_sq <L_T[v_q], g(n_s, wo_s)>,    g = rho_d / pi a(n) + rho_s s(n, wo)

(:mod:`prt.sh.phong`; exact for band-limited L_T). g depends only on the camera, so it is
computed once per camera, like the visibility buffer, and folded by linearity into one
(C, 3) weight per (pixel, vertex) pair: G[p, v] = (1/spp) sum over the pixel's samples of
w_sv g_s. A frame then costs C * 3 multiply-adds per pair, ~3.5 pairs per covered
pixel, whatever the sample count. Diffuse vertices of the same scene keep the Gouraud
path (:mod:`prt.render.vbuffer`, their radiance) and the two images add.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import prange

from prt._jit import pjit_reassoc
from prt.kinds.glossy import brdf_coefficients
from prt.render.vbuffer import VisibilityBuffer, fold_pairs

#: Camera samples whose BRDF coefficients are computed at once (bounds the temporary
#: (n, C, 3) float64 array to ~100 MB at order 5).
_SAMPLE_BLOCK = 1 << 16


#: Pixels per parallel task of :func:`_frame_kernel`.
_PIXELS = 256


@pjit_reassoc
def _frame_kernel(pix, eptr, erow, eG, LT, out):
    """out[pix[p]] += sum over the pixel's pairs e of <LT[erow[e]], eG[e]> per channel.

    Three float32 dot products of length C per pair over the flat (C, 3) rows; the sums
    may be reassociated (the one kernel compiled so: it vectorises, 2x faster) and are
    float32 (~1e-6 relative over a pixel's few pairs)."""
    K = LT.shape[1] * 3
    LTf = LT.reshape(LT.shape[0], K)
    eGf = eG.reshape(eG.shape[0], K)
    n_blocks = (pix.shape[0] + _PIXELS - 1) // _PIXELS
    for blk in prange(n_blocks):
        for p in range(blk * _PIXELS, min(pix.shape[0], (blk + 1) * _PIXELS)):
            r = np.float32(0.0)
            g = np.float32(0.0)
            b = np.float32(0.0)
            for e in range(eptr[p], eptr[p + 1]):
                lt = LTf[erow[e]]
                ge = eGf[e]
                for i in range(K // 3):
                    r += lt[3 * i] * ge[3 * i]
                    g += lt[3 * i + 1] * ge[3 * i + 1]
                    b += lt[3 * i + 2] * ge[3 * i + 2]
            k = pix[p]
            out[k, 0] += r
            out[k, 1] += g
            out[k, 2] += b


class GlossyPixels:
    """The per-camera weights of the glossy samples of one visibility buffer.

    Parameters
    ----------
    vbuffer : prt.render.vbuffer.VisibilityBuffer (face ids over all faces, twins too)
    directions : (H*W*spp, 3) float, the camera's unit sample directions, in the
        buffer's sample order (:meth:`prt.geometry.camera.Camera.rays`)
    faces : (F, 3) int, normals : (V, 3) unit vertex normals, albedo : (V, 3) diffuse
    data : prt.kinds.glossy.GlossyTransfer
    order : int, the transfer's SH order

    Attributes
    ----------
    pixels : (P,) int64, flat indices of the pixels some glossy sample covers
    nbytes : int, bytes a frame reads from the weights
    """

    def __init__(self, vbuffer: VisibilityBuffer, directions: np.ndarray, faces: np.ndarray,
                 normals: np.ndarray, albedo: np.ndarray, data: Any, order: int) -> None:
        S = vbuffer.spp
        prim = vbuffer.prim.reshape(-1)
        rows = np.asarray(data.rows)
        faces = np.asarray(faces, np.int64)
        hit = np.flatnonzero(prim >= 0)
        hit = hit[rows[faces[prim[hit], 0]] >= 0]  # faces of glossy objects
        f = prim[hit]
        u = vbuffer.u.reshape(-1)[hit].astype(np.float64)
        v = vbuffer.v.reshape(-1)[hit].astype(np.float64)
        w = np.stack([1.0 - u - v, u, v], axis=1)
        corners = faces[f]
        grow = rows[corners]  # (n, 3) glossy rows of the corners
        C = order * order
        coef = np.empty((hit.shape[0], C, 3), np.float32)
        normals = np.asarray(normals, np.float64)
        albedo = np.asarray(albedo, np.float64)
        d = np.asarray(directions, np.float64).reshape(-1, 3)
        for lo in range(0, hit.shape[0], _SAMPLE_BLOCK):
            sl = slice(lo, lo + _SAMPLE_BLOCK)
            n = np.einsum("sq,sqk->sk", w[sl], normals[corners[sl]])
            n /= np.linalg.norm(n, axis=1, keepdims=True)
            r0 = grow[sl, 0]  # one object per face: its first corner's material
            coef[sl] = brdf_coefficients(n, -d[hit[sl]], albedo[corners[sl, 0]],
                                         data.specular[r0], data.exponent[r0], order)
        self.pixels, self._eptr, self._erow, eG = fold_pairs(
            hit // S, grow, (w / S).astype(np.float32), coef.reshape(hit.shape[0], 3 * C))
        self._eG = eG.reshape(-1, C, 3)

    @property
    def nbytes(self) -> int:
        return int(self._eG.nbytes + self._erow.nbytes + self._eptr.nbytes)

    def add(self, transferred: np.ndarray, img: np.ndarray) -> np.ndarray:
        """img (H, W, 3) float32 += the glossy radiance, from the transferred radiance
        (G, C, 3) float32 of this frame's lighting; returns img."""
        flat = img.reshape(-1, 3)
        _frame_kernel(self.pixels, self._eptr, self._erow, self._eG, transferred, flat)
        return img
