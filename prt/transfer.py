"""Per-vertex SH transfer vectors: unshadowed, shadowed and interreflected.

For vertex v with unit normal n the transfer of incident radiance is
T_i(v) = integral of V(v, w) max(n . w, 0) y_i(w) dw (shape (V, C), no albedo; Sloan,
Kautz & Snyder, "Precomputed radiance transfer for real-time rendering in dynamic,
low-frequency lighting environments", SIGGRAPH 2002). Outgoing radiance is
L_o(v) = (rho(v) / pi) sum_i T_i(v) L_i (docs/ARCHITECTURE.md, Transfer).

* **unshadowed** (V = 1): the closed form lambda_l y_lm(n) with the clamped-cosine
  Funk–Hecke eigenvalues lambda_l (:func:`prt.zonal.clamped_cosine`).
* **shadowed**: V from Embree OCCLUDED queries against the whole scene.
* **interreflected**: T = T_0 + T_1 + ..., per colour channel c (shape (V, C, 3)), with
  T_0 the shadowed transfer and T_(b+1)(v) = integral over the directions that hit
  something of max(n . w, 0) (rho_c(h) / pi) T_b(h) dw, h the hit point, where T_b(h)
  and rho(h) are interpolated barycentrically from the hit triangle's vertices. The
  bounce operator B (V x V, sparse) is built once from INTERSECT hits and applied per
  bounce: T_(b+1) = B (rho_c * T_b), all three channels in one pass over B.

Estimator. Directions are cosine-distributed (pdf cos / pi), so each sample of
integral V cos y_i dw contributes (pi / S) V y_i and each hit of the bounce integral
contributes (1 / S) rho T(h). Vertex v's directions are one of
:data:`prt.constants.N_BASE_SETS` shifted Fibonacci lattices in the local frame, turned
about n by a per-vertex angle (:mod:`prt.sampling`). The projection integrates the
minority set of each vertex: when at most half its rays are blocked,
T = T_unshadowed - (pi / S) sum over blocked y(w) (the exact cosine lobe as a control
variate: a vertex that sees the whole sky gets the closed form exactly); otherwise
T = (pi / S) sum over free y(w) (a vertex that sees nothing gets exactly zero). Both
are unbiased; they differ by the quadrature error of the unshadowed integral, O(1/S)
for these stratified sets. The basis is evaluated (``prt.sh.eval_into``) only for the
minority rays, so the projection costs far less than the ray casting.

Rays start at p + eps (n + t) (embreex fixes tnear = 0; eps from :mod:`prt.constants`;
t the unit tangent into the vertex's own faces, :func:`inward_directions`, so that a
vertex on a seam with another surface does not start on it), in a frame centred on the
scene when it is far from the origin (:func:`trace_origin`). Every
traced face (``faces[:n_traced_faces]``) occludes. A ray that reaches the back of a
single-sided face gathers nothing (that side reflects no light, as Mitsuba's one-sided
diffuse BSDF). A double-sided surface is two one-sided layers
(:func:`prt.scene.with_twins`): twin vertices (negated normals) carry the back's own
transfer and cast rays into their own hemisphere like any vertex; twin faces are not
traced (no coincident triangles), and a ray reaching the back of traced face f gathers
from its twin ``face_twin[f]`` with the barycentrics remapped for the reversed
winding: weights (1-u-v, u, v) on (a, b, c) become (1-u-v, v, u) on (a', c', b').

Work is split in chunks of about :data:`prt.constants.CHUNK_RAYS` rays, run on a thread
pool (all kernels and Embree release the GIL), each chunk optionally checkpointed to a
folder so an interrupted run resumes without recomputing finished chunks. Results are
bit-identical for a given seed whatever the threads, chunk completion order or
interruptions.
"""

import hashlib
import json
import logging
import math
import threading
import time
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numba import prange

import prt
from prt import atomic, sh
from prt._jit import jit, pjit
from prt.constants import (
    CHUNK_RAYS,
    FLOAT32_EPS,
    MIN_CHUNK_RAYS,
    N_BASE_SETS,
    RAY_OFFSET_EDGE_FACTOR,
    RAY_OFFSET_FACTOR,
    RAY_OFFSET_FLOOR_ULPS,
)
from prt.errors import PrtError
from prt.mesh import diagonal
from prt.sampling import base_sets, check_seed, vertex_set_into
from prt.sh import eval_into  # numba-callable basis kernel

log = logging.getLogger("prt")

MODES = ("unshadowed", "shadowed", "interreflected")

#: Upper limit on bounces when iterating to a tolerance: a closed room of albedo 0.99
#: needs ~1400 bounces to converge to 1e-6; 10000 only guards against rho >= 1 loops.
MAX_BOUNCES = 10000


@dataclass
class TransferResult:
    """Output of :func:`compute`.

    Attributes
    ----------
    coeffs : (V, C) float32 (unshadowed, shadowed) or (V, C, 3) float32
        (interreflected, per linear RGB channel); C = order**2, ordered l*(l+1)+m.
    order, samples, seed : int
    mode : str
    bounces : int, bounces actually applied (0 for the direct modes)
    rays : int, rays cast by this call (0 for unshadowed; a resumed run counts only
        the chunks it computed)
    seconds : float, wall time of the ray casting and projection
    """

    coeffs: np.ndarray
    order: int
    mode: str
    samples: int
    bounces: int
    seed: int
    rays: int
    seconds: float


# --------------------------------------------------------------------------- kernels


@jit
def _rays_kernel(P, N, eps, lo, hi, base, seed, O, D, R, J):
    """Origins O and directions D (float32, ((hi-lo)*S, 3)) of vertices lo..hi-1; R
    ((hi-lo), 3, 3) and J ((hi-lo),) receive each vertex's frame and base-set index."""
    S = base.shape[1]
    n_sets = base.shape[0]
    for b in range(hi - lo):
        v = lo + b
        nx, ny, nz = N[v, 0], N[v, 1], N[v, 2]
        j = vertex_set_into(seed, v, nx, ny, nz, n_sets, R[b])
        J[b] = j
        ox = P[v, 0] + eps[v] * nx
        oy = P[v, 1] + eps[v] * ny
        oz = P[v, 2] + eps[v] * nz
        for k in range(S):
            r = b * S + k
            lx, ly, lz = base[j, k, 0], base[j, k, 1], base[j, k, 2]
            O[r, 0] = ox
            O[r, 1] = oy
            O[r, 2] = oz
            D[r, 0] = R[b, 0, 0] * lx + R[b, 0, 1] * ly + R[b, 0, 2] * lz
            D[r, 1] = R[b, 1, 0] * lx + R[b, 1, 1] * ly + R[b, 1, 2] * lz
            D[r, 2] = R[b, 2, 0] * lx + R[b, 2, 1] * ly + R[b, 2, 2] * lz


@jit
def _project_kernel(free, base, J, R, normals, lam, control, order, scale, out):
    """SH projection of each vertex's samples (B = out.shape[0] vertices, S each).

    Integrates the minority set: with few blocked rays, out = lam_l y_lm(n) - scale *
    sum over blocked y(w) (the closed-form cosine lobe about ``normals[b]``, Funk–Hecke
    eigenvalues ``lam`` (order,), as a control variate: exact when nothing is
    blocked); otherwise out =
    scale * sum over free y(w) (exactly zero when everything is blocked). Directions
    w = R[b] base[J[b], k] are rebuilt in float64. ``control`` False forces the plain
    free-ray sum (used to measure the quadrature error alone).
    """
    S = base.shape[1]
    C = order * order
    y = np.empty(C)
    for b in range(out.shape[0]):
        n_blocked = 0
        for k in range(S):
            if not free[b * S + k]:
                n_blocked += 1
        use_blocked = control and 2 * n_blocked <= S
        sign = -scale if use_blocked else scale
        if use_blocked:
            eval_into(normals[b, 0], normals[b, 1], normals[b, 2], order, y)
            for l in range(order):
                for i in range(l * l, (l + 1) * (l + 1)):
                    out[b, i] = lam[l] * y[i]
        else:
            for i in range(C):
                out[b, i] = 0.0
        j = J[b]
        for k in range(S):
            if free[b * S + k] == use_blocked:
                continue
            lx, ly, lz = base[j, k, 0], base[j, k, 1], base[j, k, 2]
            x = R[b, 0, 0] * lx + R[b, 0, 1] * ly + R[b, 0, 2] * lz
            yy = R[b, 1, 0] * lx + R[b, 1, 1] * ly + R[b, 1, 2] * lz
            z = R[b, 2, 0] * lx + R[b, 2, 1] * ly + R[b, 2, 2] * lz
            eval_into(x, yy, z, order, y)
            for i in range(C):
                out[b, i] += sign * y[i]


@jit
def _hit_rows_kernel(prim, u, v, D, faces, fnormal, twin, S, slot, indptr, cols, vals):
    """Rows of the bounce operator for the B = len(indptr) - 1 vertices of a chunk.

    For each hit that may gather (front of a face, or back of a face with a twin,
    ``twin[p] >= 0``) the three vertices of the gathering face get weight bary / S;
    equal columns are merged, in the order of their first hit (deterministic).
    ``slot`` (V,) int64 is a workspace that must hold -1 everywhere on entry, and does
    again on return (each row resets what it used: no O(V) pass per chunk). Writes
    indptr (B+1,) and the first indptr[B] entries of cols/vals; returns nnz.
    """
    B = indptr.shape[0] - 1
    nnz = 0
    indptr[0] = 0
    inv_s = 1.0 / S
    for b in range(B):
        start = nnz
        for k in range(S):
            r = b * S + k
            p = np.int64(prim[r])
            if p < 0:
                continue
            facing = (D[r, 0] * fnormal[p, 0] + D[r, 1] * fnormal[p, 1]
                      + D[r, 2] * fnormal[p, 2])
            back = facing >= 0.0
            if back and twin[p] < 0:
                continue  # back of a single-sided face: reflects nothing, still blocks
            # float32 barycentrics can stray ~1e-7 outside the triangle: clamp and
            # renormalise so the weights stay a convex combination (energy bound)
            bu = max(np.float64(u[r]), 0.0)
            bv = max(np.float64(v[r]), 0.0)
            b0 = max(1.0 - bu - bv, 0.0)
            scale = inv_s / (b0 + bu + bv)
            b0 *= scale
            bu *= scale
            bv *= scale
            if back:
                # the twin (a', c', b') of (a, b, c): b' = faces[t, 2] takes u, c' takes v
                p = twin[p]
                bu, bv = bv, bu
            for q in range(3):
                col = faces[p, q]
                wt = b0 if q == 0 else (bu if q == 1 else bv)
                at = slot[col]
                if at < 0:
                    slot[col] = nnz
                    cols[nnz] = col
                    vals[nnz] = wt
                    nnz += 1
                else:
                    vals[at] += wt
        for q in range(start, nnz):
            slot[cols[q]] = -1
        indptr[b + 1] = nnz
    return nnz


@pjit
def _bounce_init_kernel(T0, rho, total, lit):
    """total[v, 3 i + c] = T0[v, i] and lit[v, 3 i + c] = rho[v, c] T0[v, i]: the
    direct transfer per channel, (V, 3C) float64 (channel fastest, like the output),
    and the albedo-weighted transfer the first bounce gathers (float32)."""
    C = T0.shape[1]
    for v in prange(T0.shape[0]):
        for i in range(C):
            for c in range(3):
                total[v, 3 * i + c] = T0[v, i]
                lit[v, 3 * i + c] = rho[v, c] * T0[v, i]


#: Rows per parallel task of the bounce kernel (one accumulator allocation each).
_ROW_BLOCK = 64


@pjit
def _bounce_kernel(indptr, indices, data, lit, rho, active, total, lit_next, peak):
    """One bounce of all channels through the CSR operator B (V x V).

    For each row r: cur = sum_e data[e] lit[indices[e]] over (3C,) (channel c = k % 3),
    summed in float64; on active channels total[r] += cur, lit_next[r] = rho[r, c] cur
    (0 elsewhere) and peak[r] = (max |cur_c|, max |total_c|) per channel, (V, 2, 3),
    for the tolerance test. ``lit`` and ``lit_next`` are float32 (the gathered rows are
    the memory traffic; float32 rounding, 6e-8 relative per bounce, is far below the
    Monte Carlo error), ``total`` float64. Each nonzero is read once for all 3C values;
    blocks of rows run in parallel, each row summed in a fixed order, so the result
    does not depend on the thread count."""
    V, K = lit.shape
    C = K // 3
    for blk in prange((V + _ROW_BLOCK - 1) // _ROW_BLOCK):
        acc = np.empty(K)  # private to the block: the compiler sees no aliasing
        for r in range(blk * _ROW_BLOCK, min(V, (blk + 1) * _ROW_BLOCK)):
            for k in range(K):
                acc[k] = 0.0
            for e in range(indptr[r], indptr[r + 1]):
                j = indices[e]
                wt = np.float64(data[e])
                for k in range(K):
                    acc[k] += wt * lit[j, k]
            for c in range(3):
                pc = 0.0
                pt = 0.0
                if active[c]:
                    rc = rho[r, c]
                    for i in range(C):
                        k = 3 * i + c
                        t = total[r, k] + acc[k]
                        total[r, k] = t
                        pc = max(pc, abs(acc[k]))
                        pt = max(pt, abs(t))
                        lit_next[r, k] = rc * acc[k]
                else:
                    for i in range(C):
                        lit_next[r, 3 * i + c] = 0.0
                peak[r, 0, c] = pc
                peak[r, 1, c] = pt


# ------------------------------------------------------------------- validation


def _positive_int(value, name):
    try:
        v = int(value)
    except (TypeError, ValueError):
        raise PrtError(f"{name} must be a positive integer, got {value!r}") from None
    if v != value or v < 1:
        raise PrtError(f"{name} must be a positive integer, got {value!r}")
    return v


def check_settings(order, mode, samples, bounces, tolerance, seed):
    """Validate transfer settings; returns them normalised (PrtError on nonsense)."""
    order = sh.check_order(order)
    if mode not in MODES:
        raise PrtError(f"mode must be one of {', '.join(MODES)}, got {mode!r}")
    samples = _positive_int(samples, "samples")
    try:
        b = int(bounces)
    except (TypeError, ValueError):
        b = -1
    if b != bounces or b < 0:
        raise PrtError(f"bounces must be a non-negative integer, got {bounces!r}")
    if b > MAX_BOUNCES:  # the tolerance mode's own limit; 1e9 bounces would run for days
        raise PrtError(f"bounces must be at most {MAX_BOUNCES}, got {bounces!r} (use "
                       f"--tolerance to iterate to convergence)")
    if tolerance is not None:
        try:
            tol = float(tolerance)
        except (TypeError, ValueError):
            tol = float("nan")
        if not (tol > 0.0 and math.isfinite(tol)):
            raise PrtError(f"tolerance must be a positive number, got {tolerance!r}")
        tolerance = tol
    return order, mode, samples, b, tolerance, check_seed(seed)


def _mesh_arrays(mesh):
    """Validated float64/int arrays of a SceneMesh-like object: positions, normals,
    faces, albedo, double_sided, face_twin (F,) int64 and n_traced_faces (a mesh
    without ``face_twin`` / ``n_traced_faces`` has no twins: every face single-sided
    for gathering, every face traced)."""
    P = np.ascontiguousarray(mesh.positions, dtype=np.float64)
    N = np.ascontiguousarray(mesh.normals, dtype=np.float64)
    F = np.ascontiguousarray(mesh.faces, dtype=np.int64)
    A = np.ascontiguousarray(mesh.albedo, dtype=np.float64)
    two = np.ascontiguousarray(getattr(mesh, "double_sided", np.zeros(F.shape[0], bool)),
                               dtype=np.bool_)
    V = P.shape[0]
    if P.ndim != 2 or P.shape[1] != 3 or V == 0:
        raise PrtError(f"mesh positions must have shape (V, 3), V > 0, got {P.shape}")
    if N.shape != P.shape or A.shape != P.shape:
        raise PrtError(f"mesh normals {N.shape} and albedo {A.shape} must match positions "
                       f"{P.shape}")
    if F.ndim != 2 or F.shape[1] != 3 or F.shape[0] == 0 or two.shape != (F.shape[0],):
        raise PrtError(f"mesh faces must be (F, 3), F > 0, with one double-sided flag each; "
                       f"got {F.shape} and {two.shape}")
    for name, a in (("positions", P), ("normals", N), ("albedo", A)):
        if not np.all(np.isfinite(a)):
            raise PrtError(f"mesh {name} contain NaN/Inf")
    if np.max(np.abs(np.linalg.norm(N, axis=1) - 1.0)) > 1e-6:
        raise PrtError("mesh normals must be unit vectors")
    if F.min() < 0 or F.max() >= V:
        raise PrtError(f"mesh face indices must be in [0, {V})")
    n_f = F.shape[0]
    twin = getattr(mesh, "face_twin", None)
    twin = (np.full(n_f, -1, np.int64) if twin is None
            else np.ascontiguousarray(twin, dtype=np.int64))
    n_traced = getattr(mesh, "n_traced_faces", None)
    n_traced = n_f if n_traced is None else int(n_traced)
    if not 0 < n_traced <= n_f:
        raise PrtError(f"mesh n_traced_faces must be in [1, {n_f}], got {n_traced}")
    if twin.shape != (n_f,) or twin.min() < -1 or twin.max() >= n_f:
        raise PrtError(f"mesh face_twin must be (F,) = ({n_f},) indices in [-1, {n_f})")
    has = np.flatnonzero(twin >= 0)
    if (np.any(twin[has] == has) or np.any(twin[twin[has]] != has)
            or np.any(twin[n_traced:] < 0) or np.any(twin[n_traced:] >= n_traced)
            or np.any((twin[:n_traced] >= 0) & (twin[:n_traced] < n_traced))):
        raise PrtError("mesh face_twin must pair traced faces with untraced twins in both "
                       "directions (face_twin[face_twin[f]] == f)")
    if np.any(two[:n_traced] & (twin[:n_traced] < 0)):
        log.warning("mesh has double-sided faces without twins: their backs reflect "
                    "nothing (build it with prt.scene.with_twins)")
    return P, N, F, A, two, twin, n_traced


def ray_offsets(positions, faces=None):
    """Per-vertex origin offset eps (V,) in world units (see :mod:`prt.constants`).

    ``RAY_OFFSET_FACTOR`` times the scene diagonal, but (with ``faces``) at most
    ``RAY_OFFSET_EDGE_FACTOR`` times the vertex's longest incident edge, and at least
    ``RAY_OFFSET_FLOOR_ULPS`` float32 ulps of the vertex's largest coordinate.
    """
    P = np.asarray(positions, dtype=np.float64)
    floor = RAY_OFFSET_FLOOR_ULPS * FLOAT32_EPS * np.max(np.abs(P), axis=1)
    eps = np.full(P.shape[0], RAY_OFFSET_FACTOR * diagonal(P))
    if faces is not None:
        F = np.asarray(faces, dtype=np.int64)
        edge = np.zeros(P.shape[0])
        for a, b in ((0, 1), (1, 2), (2, 0)):
            length = np.linalg.norm(P[F[:, a]] - P[F[:, b]], axis=1)
            np.maximum.at(edge, F[:, a], length)
            np.maximum.at(edge, F[:, b], length)
        local = RAY_OFFSET_EDGE_FACTOR * edge
        eps = np.where(local > 0.0, np.minimum(eps, local), eps)  # a lone point: no edges
    return np.maximum(eps, floor)


def inward_directions(positions, faces, normals):
    """Per-vertex unit tangent (V, 3) pointing into the vertex's own faces (0 if none).

    The sum over incident faces of (centroid - vertex), minus its normal component. At a
    hard edge or a mesh boundary, where two surfaces meet (a Cornell-box wall on its
    floor, a box on the ground, a crease-split corner), ``p + eps n`` lies exactly in the
    plane of the other surface, on its triangles: Embree (tnear = 0) then reports a hit
    at t = 0 for every ray, and the vertex came out fully shadowed (black seams). Moving
    the origin a further ``eps`` into the vertex's own faces takes it off that plane, on
    the correct side of it; in the interior of a smooth surface the nudge is a harmless
    ``eps``-sized shift within the surface.
    """
    P = np.asarray(positions, dtype=np.float64)
    F = np.asarray(faces, dtype=np.int64)
    N = np.asarray(normals, dtype=np.float64)
    acc = np.zeros_like(P)
    size = np.zeros(P.shape[0])
    centroid = P[F].mean(axis=1)
    for k in range(3):
        arm = centroid - P[F[:, k]]
        np.add.at(acc, F[:, k], arm)
        np.add.at(size, F[:, k], np.linalg.norm(arm, axis=1))
    acc -= np.sum(acc * N, axis=1, keepdims=True) * N
    norm = np.linalg.norm(acc, axis=1)
    # a full symmetric fan (the inside of a regular grid) sums to rounding noise: no
    # direction to normalise, no nudge
    keep = norm > 1e-6 * size
    return np.where(keep[:, None], acc / np.where(keep, norm, 1.0)[:, None], 0.0)


def trace_origin(positions):
    """The point (3,) float64 a scene is ray traced about: its bounding-box centre when
    that is far from the world origin, else the origin itself (zeros).

    Transfer (and a camera's view) is invariant under translation, but Embree works in
    float32, whose spacing grows with |p|: a scene whose centre is farther from the
    origin than its own diagonal (a building in map coordinates, an object translated by
    1e6) would need ray offsets of many float32 ulps of |p| (the floor in
    :func:`ray_offsets`), larger than its contact shadows or the whole scene. Such a
    scene is traced with ``positions - trace_origin(positions)``; scenes near the origin
    are traced bit for bit as they are.
    """
    P = np.asarray(positions, dtype=np.float64)
    centre = 0.5 * (P.min(axis=0) + P.max(axis=0))
    if np.linalg.norm(centre) > diagonal(P):
        return centre
    return np.zeros(3)


def unshadowed(normals, order):
    """Closed-form unshadowed transfer lambda_l y_lm(n), (V, C) float64."""
    from prt import zonal

    order = sh.check_order(order)
    return zonal.directional(zonal.clamped_cosine(order), np.asarray(normals, np.float64))


class _Sampler:
    """The base direction sets for one (samples, order) and the per-chunk kernels."""

    def __init__(self, samples, order):
        from prt import zonal

        self.samples = samples
        self.order = order
        self.base = base_sets(samples, N_BASE_SETS)
        self.lam = zonal.clamped_cosine(order)

    def rays(self, P, N, eps, lo, hi, seed):
        B, S = hi - lo, self.samples
        O = np.empty((B * S, 3), dtype=np.float32)
        D = np.empty((B * S, 3), dtype=np.float32)
        R = np.empty((B, 3, 3))
        J = np.empty(B, dtype=np.int64)
        _rays_kernel(P, N, eps, lo, hi, self.base, seed, O, D, R, J)
        return O, D, R, J

    def project(self, free, R, J, normals):
        """(B, C) transfer of B vertices with unit ``normals`` (B, 3) from ``free``."""
        out = np.empty((R.shape[0], self.order * self.order))
        _project_kernel(free, self.base, J, R, normals, self.lam, True, self.order,
                        math.pi / self.samples, out)
        return out


def unshadowed_mc(normals, order, samples, seed=0):
    """Monte Carlo unshadowed transfer with the precompute's own directions, (V, C).

    The same sampler and projection as the shadowed mode with every ray unblocked:
    comparing it with :func:`unshadowed` measures the quadrature error alone.
    """
    N = np.ascontiguousarray(normals, dtype=np.float64)
    if N.ndim != 2 or N.shape[1] != 3:
        raise PrtError(f"normals must have shape (V, 3), got {N.shape}")
    order, _, samples, _, _, seed = check_settings(order, "unshadowed", samples, 0, None, seed)
    smp = _Sampler(samples, order)
    V = N.shape[0]
    _, _, R, J = smp.rays(np.zeros_like(N), N, np.zeros(V), 0, V, seed)
    # every ray free, no control variate: the plain estimate (pi/S) sum y(w)
    out = np.empty((V, order * order))
    _project_kernel(np.ones(V * samples, dtype=np.bool_), smp.base, J, R, N, smp.lam, False,
                    order, math.pi / samples, out)
    return out


def vertex_rays(mesh, lo, hi, samples, seed=0):
    """The exact float32 rays the precompute casts for vertices lo..hi-1.

    Returns origins, directions ((hi-lo)*samples, 3) float32, vertex-major, in world
    coordinates (the precompute itself traces a scene far from the origin about its
    centre, :func:`trace_origin`). Used by the benchmark to time raw Embree on the same
    rays.
    """
    P, N, F = _mesh_arrays(mesh)[:3]
    smp = _Sampler(_positive_int(samples, "samples"), 1)
    eps = ray_offsets(P, F)
    P_orig = P + eps[:, None] * inward_directions(P, F, N)
    O, D, _, _ = smp.rays(P_orig, N, eps, int(lo), int(hi), check_seed(seed))
    return O, D


# ------------------------------------------------------------------- checkpoints


class _Checkpoint:
    """A folder of finished chunks, valid only for one exact job (its key)."""

    def __init__(self, folder, key, resume):
        self.folder = Path(folder)
        self.key = key
        manifest = self.folder / "manifest.json"
        ok = False
        if resume and manifest.is_file():
            try:
                ok = json.loads(manifest.read_text()) == key
            except (OSError, ValueError):
                ok = False
            if not ok:
                log.warning("checkpoint %s is for another job; starting over", self.folder)
        if not ok:
            self.clear()
            try:
                self.folder.mkdir(parents=True, exist_ok=True)
            except OSError as exc:  # checked before any ray is cast, not after hours
                raise PrtError(f"cannot create checkpoint folder {str(self.folder)!r}: "
                               f"{exc.strerror or exc} (is the output folder writable?)"
                               ) from None
            atomic.write_text(manifest, json.dumps(key, sort_keys=True))

    def _file(self, i):
        return self.folder / f"chunk_{i:06d}.npz"

    def load(self, i):
        f = self._file(i)
        if not f.is_file():
            return None
        try:
            with np.load(f, allow_pickle=False) as z:
                return {k: z[k] for k in z.files}
        except Exception:  # a damaged chunk is recomputed, never trusted
            return None

    def save(self, i, arrays):
        with atomic.atomic_path(self._file(i)) as tmp:
            with open(tmp, "wb") as fh:
                np.savez(fh, **arrays)

    def clear(self):
        if self.folder.is_dir():
            for f in self.folder.glob("chunk_*.npz"):
                f.unlink()
            for f in self.folder.glob("manifest.json"):
                f.unlink()
            try:
                self.folder.rmdir()
            except OSError:
                pass  # someone else's files are in there: leave them

    @staticmethod
    def job_key(P, N, F, A, two, twin, n_traced, order, mode, samples, seed, chunk):
        h = hashlib.sha256()
        h.update(str(n_traced).encode())
        for a in (P, N, F, A, two, twin):
            h.update(str(a.shape).encode())
            h.update(np.ascontiguousarray(a).tobytes())
        return {"prt_version": prt.__version__, "mesh": h.hexdigest(), "order": order,
                "mode": mode, "samples": samples, "seed": seed, "chunk": chunk,
                "n_sets": N_BASE_SETS,
                # how ray origins are placed (trace_origin, ray_offsets, inward_directions):
                # chunks cast from differently placed origins must not be mixed on resume
                "origins": 2}


# --------------------------------------------------------------------- compute


def compute(mesh, order=5, mode="shadowed", samples=256, bounces=2, tolerance=None, seed=0,
            threads=None, checkpoint=None, resume=False, progress=None, chunk_rays=None):
    """Transfer vectors of every vertex of a scene mesh.

    Parameters
    ----------
    mesh : SceneMesh (prt.scene) or any object with ``positions`` (V, 3), ``normals``
        (V, 3) unit, ``faces`` (F, 3), ``albedo`` (V, 3) linear RGB and
        ``double_sided`` (F,) bool, all in world space; optionally ``face_twin`` (F,)
        and ``n_traced_faces`` (see :class:`prt.scene.SceneMesh`; without them there
        are no twins and every face is traced).
    order : int, SH order n (C = n**2 coefficients)
    mode : "unshadowed" | "shadowed" | "interreflected"
    samples : int, rays per vertex (ignored by unshadowed, which is exact)
    bounces : int >= 0, interreflection bounces (when ``tolerance`` is None)
    tolerance : float, optional: instead of a fixed count, bounce until a bounce adds at
        most ``tolerance`` times the largest accumulated coefficient (per channel)
    seed : int >= 0
    threads : int, optional, worker threads (default: all CPUs)
    checkpoint : path, optional, a folder for per-chunk checkpoints (removed on success)
    resume : bool, reuse the finished chunks of an interrupted identical job
    progress : callable(rays_done_now), optional, called in the calling thread after
        each chunk; it may raise (e.g. KeyboardInterrupt) to stop the run
    chunk_rays : int, optional, rays per chunk (default: :func:`chunk_vertices`)

    Returns
    -------
    TransferResult
    """
    order, mode, samples, bounces, tolerance, seed = check_settings(
        order, mode, samples, bounces, tolerance, seed)
    P, N, F, A, two, twin, n_traced = _mesh_arrays(mesh)
    if mode == "unshadowed":
        t0 = time.perf_counter()
        T = unshadowed(N, order)
        return TransferResult(T.astype(np.float32), order, mode, samples, 0, seed, 0,
                              time.perf_counter() - t0)
    from prt.raycast import RayScene, default_threads

    threads = default_threads() if threads is None else _positive_int(threads, "threads")
    per_chunk = chunk_vertices(P.shape[0], samples, chunk_rays)
    V = P.shape[0]
    bounds = [(lo, min(V, lo + per_chunk)) for lo in range(0, V, per_chunk)]
    ckpt = None
    if checkpoint is not None:
        key = _Checkpoint.job_key(P, N, F, A, two, twin, n_traced, order, mode, samples,
                                  seed, per_chunk)
        ckpt = _Checkpoint(checkpoint, key, resume)

    t0 = time.perf_counter()
    smp = _Sampler(samples, order)
    P = P - trace_origin(P)
    eps = ray_offsets(P, F)
    # origins p + eps (n + t): off the surface and off any surface meeting it at an edge
    P_orig = P + eps[:, None] * inward_directions(P, F, N)
    scene = RayScene(P, F[:n_traced], threads=1)  # twins are never traced
    interreflect = mode == "interreflected"
    Ft = F[:n_traced]
    fnormal = np.cross(P[Ft[:, 1]] - P[Ft[:, 0]], P[Ft[:, 2]] - P[Ft[:, 0]])
    C = order * order
    local = threading.local()  # per-thread workspace of the row kernel

    def work(i):
        lo, hi = bounds[i]
        O, D, R, J = smp.rays(P_orig, N, eps, lo, hi, seed)
        if interreflect:
            hits = scene.intersect(O, D, parallel=False, validate=False)
            free = hits.prim < 0
            Tc = smp.project(free, R, J, N[lo:hi])
            if getattr(local, "slot", None) is None:
                local.slot = np.full(V, -1, dtype=np.int64)
            indptr = np.empty(hi - lo + 1, dtype=np.int64)
            cols = np.empty(3 * (free.shape[0] - int(np.count_nonzero(free))), np.int32)
            vals = np.empty(cols.shape[0])
            nnz = _hit_rows_kernel(hits.prim, hits.u, hits.v, D, F, fnormal, twin, samples,
                                   local.slot, indptr, cols, vals)
            res = {"T": Tc, "indptr": indptr, "indices": cols[:nnz].copy(),
                   "data": vals[:nnz].astype(np.float32)}
        else:
            free = ~scene.occluded(O, D, parallel=False, validate=False)
            res = {"T": smp.project(free, R, J, N[lo:hi])}
        if ckpt is not None:
            ckpt.save(i, res)
        return res

    T0 = np.empty((V, C))
    rows = [None] * len(bounds) if interreflect else None
    todo = []
    for i in range(len(bounds)):
        got = ckpt.load(i) if ckpt is not None else None
        lo, hi = bounds[i]
        if got is not None and (got.get("T", np.empty(0)).shape != (hi - lo, C) or (
                interreflect and not {"indptr", "indices", "data"} <= set(got))):
            got = None  # not what this job writes: recompute it
        if got is None:
            todo.append(i)
            continue
        _store(i, got, bounds, T0, rows)
        if progress is not None:
            progress((bounds[i][1] - bounds[i][0]) * samples)
    if todo:
        pool = ThreadPoolExecutor(threads, thread_name_prefix="prt-transfer")
        try:
            pending = {}
            it = iter(todo)
            for i in it:  # a bounded window keeps memory flat however many chunks
                pending[pool.submit(work, i)] = i
                if len(pending) >= 2 * threads:
                    break
            while pending:
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for fut in done:
                    i = pending.pop(fut)
                    _store(i, fut.result(), bounds, T0, rows)
                    nxt = next(it, None)
                    if nxt is not None:
                        pending[pool.submit(work, nxt)] = nxt
                    if progress is not None:
                        progress((bounds[i][1] - bounds[i][0]) * samples)
        finally:
            pool.shutdown(wait=True, cancel_futures=True)

    if not interreflect:
        coeffs = T0.astype(np.float32)
        applied = 0
    else:
        indptr, indices, data = _assemble(rows, bounds)
        coeffs, applied = _bounce(T0, A, indptr, indices, data, bounces, tolerance)
    seconds = time.perf_counter() - t0
    if ckpt is not None:
        ckpt.clear()
    rays = sum((bounds[i][1] - bounds[i][0]) * samples for i in todo)
    return TransferResult(coeffs, order, mode, samples, applied, seed, rays, seconds)


def chunk_vertices(n_vertices, samples, chunk_rays=None):
    """Vertices per work chunk: about ``chunk_rays`` (default CHUNK_RAYS) rays, but at
    least 16 chunks so every thread of a small job has work to the end, and no chunk
    below MIN_CHUNK_RAYS rays. It depends only on the job, never on the thread count,
    as the checkpoint key requires."""
    if chunk_rays is not None:
        return max(1, int(chunk_rays) // samples)
    per = min(CHUNK_RAYS // samples, -(-n_vertices // 16))
    return max(1, per, -(-MIN_CHUNK_RAYS // samples))


def _store(i, res, bounds, T0, rows):
    lo, hi = bounds[i]
    T0[lo:hi] = res["T"]
    if rows is not None:
        rows[i] = (res["indptr"], res["indices"], res["data"])


def _assemble(rows, bounds):
    """Concatenate per-chunk CSR rows into one (V x V) operator."""
    nnz = sum(r[1].shape[0] for r in rows)
    V = bounds[-1][1]
    indptr = np.empty(V + 1, dtype=np.int64)
    indices = np.empty(nnz, dtype=np.int32)
    data = np.empty(nnz, dtype=np.float32)
    at = 0
    indptr[0] = 0
    for (lo, hi), (ip, ix, dt) in zip(bounds, rows, strict=True):
        n = ix.shape[0]
        indptr[lo + 1:hi + 1] = at + ip[1:]
        indices[at:at + n] = ix
        data[at:at + n] = dt
        at += n
    return indptr, indices, data


def _bounce(T0, albedo, indptr, indices, data, bounces, tolerance):
    """Sum of bounces per channel: (V, C, 3) float32 and the bounces applied.

    The three channels are bounced together (one pass over the operator per bounce;
    a float64 total and two float32 bounce buffers, (V, 3C) each); with a tolerance
    each channel stops accumulating at its own convergence, exactly as if it were
    bounced alone (channels never mix)."""
    V, C = T0.shape
    rho = np.ascontiguousarray(albedo, dtype=np.float64)
    total = np.empty((V, 3 * C))
    lit = np.empty((V, 3 * C), dtype=np.float32)
    nxt = np.empty((V, 3 * C), dtype=np.float32)
    peak = np.empty((V, 2, 3))
    _bounce_init_kernel(np.ascontiguousarray(T0), rho, total, lit)
    active = np.ones(3, dtype=np.bool_)
    done = np.zeros(3, dtype=np.int64)  # bounces applied per channel
    b = 0
    while np.any(active) and (tolerance is not None or b < bounces):
        _bounce_kernel(indptr, indices, data, lit, rho, active, total, nxt, peak)
        lit, nxt = nxt, lit
        b += 1
        done[active] = b
        if tolerance is None:
            continue
        cur_max, total_max = peak.max(axis=0)
        for c in range(3):
            if not active[c]:
                continue
            if cur_max[c] <= tolerance * max(total_max[c], 1e-300):
                active[c] = False
            elif b >= MAX_BOUNCES:
                log.warning("interreflection did not reach tolerance %g in %d bounces "
                            "(channel %d)", tolerance, MAX_BOUNCES, c)
                active[c] = False
    return total.reshape(V, C, 3).astype(np.float32), int(done.max())
