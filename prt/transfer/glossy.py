"""Glossy transfer matrices: the per-vertex kernels of glossy self-transfer.

A glossy vertex v (an object with a glossy material, :mod:`prt.geometry.material`)
stores a transfer matrix from source lighting L (C coefficients, order N) to the SH
coefficients of its *transferred incident radiance* L_T = M L (Sloan, Kautz & Snyder
2002, section 5):

* shadowed: M_ij = integral of V(w) y_i(w) y_j(w) dw over the whole sphere, with V the
  scene's visibility above the vertex's tangent plane and V = 1 below it (the BRDF's
  clamped cosine removes those directions at shading time, so an unoccluded vertex has
  M = I and shading is exact for band-limited light);
* interreflected: plus the light arriving from the diffuse surfaces the rays hit,
  M_ij += integral over hits of y_i(w) (rho_c(h) / pi) T_j,c(h) dw per channel c, with T
  the converged diffuse interreflected transfer at the hit point h (interpolated
  barycentrically; glossy surfaces send only their diffuse part into the scene).

Glossy vertices cast their ``samples`` rays uniformly over the hemisphere (pdf 1 / 2 pi:
the integrands carry no cosine). From the same rays they also get their diffuse-style
transfer vector T (cosine-weighted, for the bounces of light off their diffuse part),
and their rows of the bounce operator (weight 2 cos / S per hit instead of 1 / S).

The matrix is never summed ray by ray: M = G . Vis (:func:`prt.sh.gaunt.contract`), with
Vis the visibility's SH projection to order 2N - 1 (exact: the product of two order-N
functions is band-limited to 2N - 1). Vis and T use the precompute's control variate:
with at most half the rays blocked, Vis = sqrt(4 pi) delta_0 - (2 pi / S) sum over
blocked y(w) (an unoccluded vertex gets M = I exactly), otherwise Vis = lower(n) +
(2 pi / S) sum over free y(w), lower(n) the closed-form lower hemisphere (a vertex that
sees nothing above its horizon gets exactly the lower-hemisphere matrix).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import prange
from numpy.typing import NDArray

from prt._jit import jit, pjit
from prt.geometry.raycast import Hits
from prt.sh import gaunt, zonal
from prt.sh.basis import eval_into
from prt.transfer.hits import gathering_hit
from prt.transfer.sampler import frame_dir, minority_blocked, zonal_into


def lower_hemisphere(order: int) -> NDArray[np.float64]:
    """Funk–Hecke eigenvalues (order,) of the indicator of n . w < 0."""
    return zonal.disc(order, math.pi) - zonal.disc(order, 0.5 * math.pi)


@jit
def _project_kernel(vis, ubase, J, R, normals, rows, lam, low, order, big, scale, T, out):
    """T (G_b, C) and the visibility coefficients ``out`` (G_b, K) of the glossy
    vertices ``rows`` (local indices of the chunk) from their S uniform rays of
    visibility ``vis`` (B S,) in [0, 1] (module docstring; fractional for the face
    limit, :mod:`prt.geometry.fans`); ``scale`` = 2 pi / S, ``lam`` the clamped-cosine
    and ``low`` (big,) the lower-hemisphere eigenvalues."""
    S = ubase.shape[1]
    C = order * order
    K = big * big
    y = np.empty(K)
    for g in range(rows.shape[0]):
        b = rows[g]
        use_blocked = minority_blocked(vis, b, S)
        for i in range(K):
            out[g, i] = 0.0
        eval_into(normals[b, 0], normals[b, 1], normals[b, 2], big, y)
        if use_blocked:
            out[g, 0] = math.sqrt(4.0 * math.pi)
            zonal_into(lam, y, order, T[g])
        else:
            zonal_into(low, y, big, out[g])
            for i in range(C):
                T[g, i] = 0.0
        j = J[b]
        for k in range(S):
            a = vis[b * S + k]
            wk = -scale * (1.0 - a) if use_blocked else scale * a
            if wk == 0.0:
                continue
            x, yy, z = frame_dir(R, b, ubase, j, k)
            eval_into(x, yy, z, big, y)
            for i in range(K):
                out[g, i] += wk * y[i]
            wc = wk * ubase[j, k, 2]  # cos(theta) in the vertex frame
            for i in range(C):
                T[g, i] += wc * y[i]


def project(smp: Any, vis: np.ndarray, R: np.ndarray, J: np.ndarray, normals: np.ndarray,
            rows: np.ndarray) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Transfer vectors (G_b, C) and visibility coefficients (G_b, (2N-1)^2) float64 of
    the glossy vertices ``rows`` (int64 indices into the chunk) of a chunk whose rays
    came from :meth:`prt.transfer.sampler.Sampler.rays`; ``vis`` (B S,) float64 the
    rays' visibility in [0, 1], base order."""
    order = smp.order
    big = gaunt.product_order(order)
    T = np.empty((rows.shape[0], order * order))
    coeffs = np.empty((rows.shape[0], big * big))
    _project_kernel(vis, smp.ubase, J, R, normals, rows, smp.lam, lower_hemisphere(big),
                    order, big, 2.0 * math.pi / smp.samples, T, coeffs)
    return T, coeffs


def ray_weights(glossy: np.ndarray, J: np.ndarray, smp: Any) -> NDArray[np.float64]:
    """Per-ray weight (B S,) float64 of a gathered hit in the bounce operator: 1 / S for
    a cosine-sampled vertex, 2 cos(theta) / S for a uniform (glossy) one (the cosine over
    the pdf, pi cos / (pi S) * 2 ... = (2 pi / S) cos / pi)."""
    S = smp.samples
    w = np.full((glossy.shape[0], S), 1.0 / S)
    g = np.flatnonzero(glossy)
    if g.size:
        w[g] = (2.0 / S) * smp.ubase[J[g], :, 2]
    return w.reshape(-1)


@jit
def _hits_kernel(prim, u, v, D, W, fnormal, twin, lo, rows, S, own_face, own_slot, ptr, face,
                 bary, dirs):
    """The gathering hits of the glossy vertices ``rows`` (CSR: ptr (G_b + 1,), face
    (n,) int32, bary (n, 3) float32 summing to the hit's share, dirs (n, 3) float32).
    A ray's share W[r] goes to the face it hits; its share 1 - W[r] (face limit,
    :mod:`prt.geometry.fans`) is a hit on the vertex's own face at the vertex itself:
    face ``own_face[v]``, all of it on corner ``own_slot[v]``. Returns n."""
    n = 0
    ptr[0] = 0
    for g in range(rows.shape[0]):
        b = rows[g]
        for k in range(S):
            r = b * S + k
            p, w0, w1, w2 = gathering_hit(prim, u, v, D, fnormal, twin, r, W[r])
            if p >= 0 and W[r] > 0.0:
                face[n] = p
                bary[n, 0] = w0
                bary[n, 1] = w1
                bary[n, 2] = w2
                n = _direction(D, r, dirs, n)
            if W[r] < 1.0:
                face[n] = own_face[lo + b]
                for q in range(3):
                    bary[n, q] = 1.0 - W[r] if q == own_slot[lo + b] else 0.0
                n = _direction(D, r, dirs, n)
        ptr[g + 1] = n
    return n


@jit
def _direction(D, r, dirs, n):
    """dirs[n] = D[r]; n + 1."""
    dirs[n, 0] = D[r, 0]
    dirs[n, 1] = D[r, 1]
    dirs[n, 2] = D[r, 2]
    return n + 1


def hits(result: Hits, D: np.ndarray, W: np.ndarray, geometry: Any, lo: int, rows: np.ndarray,
         S: int) -> dict[str, np.ndarray]:
    """The gathering hits of a chunk's glossy vertices (vertices lo.. of ``geometry``):
    dict of ``hptr``, ``hface``, ``hbary``, ``hdir`` (see :func:`_hits_kernel`); ``W``
    (B S,) the rays' face-limit weights (all 1 for the vertex point), base order."""
    if rows.size:
        pick = (np.arange(result.prim.shape[0]).reshape(-1, S)[rows]).reshape(-1)
        m = int(np.count_nonzero(result.prim[pick] >= 0) + np.count_nonzero(W[pick] < 1.0))
    else:
        m = 0
    ptr = np.empty(rows.shape[0] + 1, dtype=np.int64)
    face = np.empty(m, np.int32)
    bary = np.empty((m, 3), np.float32)
    dirs = np.empty((m, 3), np.float32)
    fans = geometry.fans
    if fans is None:  # every weight is 1: no hit on the vertex's own face
        own_face = own_slot = np.zeros(geometry.positions.shape[0], np.int64)
    else:
        first = np.minimum(fans.ptr[:-1], max(fans.face.shape[0] - 1, 0))
        own_face, own_slot = fans.face[first], fans.slot[first]
    n = _hits_kernel(result.prim, result.u, result.v, D, W, geometry.fnormal,
                     geometry.face_twin, lo, rows, S, own_face, own_slot, ptr, face, bary,
                     dirs)
    return {"hptr": ptr, "hface": face[:n].copy(), "hbary": bary[:n].copy(),
            "hdir": dirs[:n].copy()}


@pjit
def _gather_kernel(ptr, face, bary, dirs, faces, total, albedo, order, scale, M):
    """M[g, i, j, c] += scale * sum over hits of y_i(w) sum_q bary_q rho_c(u_q) / pi
    * total[u_q, j, c] (u_q the hit face's vertices), for every glossy row g: one matrix
    product Y^T X per row, Y (hits, C) the basis at the hit directions and X (hits, 3C)
    the light each hit sends (a BLAS call: 2x the hand loop)."""
    C = order * order
    inv_pi = 1.0 / math.pi
    for g in prange(ptr.shape[0] - 1):
        n = ptr[g + 1] - ptr[g]
        Y = np.empty((C, n))
        X = np.zeros((n, 3 * C))
        y = np.empty(C)
        for a in range(n):
            h = ptr[g] + a
            eval_into(np.float64(dirs[h, 0]), np.float64(dirs[h, 1]),
                      np.float64(dirs[h, 2]), order, y)
            for i in range(C):
                Y[i, a] = y[i]
            for q in range(3):
                vq = faces[face[h], q]
                wq = np.float64(bary[h, q]) * inv_pi
                for j in range(C):
                    for c in range(3):
                        X[a, 3 * j + c] += wq * albedo[vq, c] * total[vq, j, c]
        if n == 0:
            continue
        P = np.dot(Y, X)
        for i in range(C):
            for j in range(C):
                for c in range(3):
                    M[g, i, j, c] += scale * P[i, 3 * j + c]


def interreflect(M: np.ndarray, hit_lists: Any, faces: np.ndarray, total: np.ndarray, albedo: np.ndarray,
                 order: int, samples: int) -> NDArray[np.float64]:
    """Add the interreflected light to shadowed matrices: (G, C, C) float64 ``M`` ->
    (G, C, C, 3) float64 per channel. ``hit_lists``: the per-chunk :func:`hits` dicts
    in glossy-row order; ``total`` (V, C, 3) the converged diffuse transfer, ``albedo``
    (V, 3) the diffuse albedo."""
    out = np.repeat(M[..., None], 3, axis=3)
    ptr = [np.zeros(1, np.int64)]
    at = 0
    for h in hit_lists:
        ptr.append(h["hptr"][1:] + at)
        at += h["hface"].shape[0]
    cat = {k: np.concatenate([h[k] for h in hit_lists]) if hit_lists else
           np.empty((0, 3) if k != "hface" else 0, np.float32 if k != "hface" else np.int32)
           for k in ("hface", "hbary", "hdir")}
    _gather_kernel(np.concatenate(ptr), cat["hface"], cat["hbary"], cat["hdir"],
                   np.ascontiguousarray(faces), np.ascontiguousarray(total, np.float64),
                   np.ascontiguousarray(albedo, np.float64), order,
                   2.0 * math.pi / samples, out)
    return out
