"""Per-vertex sampling and projection: the rays a vertex casts and the SH projection of
what they see (numba kernels), and the closed-form unshadowed transfer.

Directions are cosine-distributed (pdf cos / pi), so each sample of integral V cos y_i dw
contributes (pi / S) V y_i. Vertex v's directions are one of
:data:`prt.constants.N_BASE_SETS` shifted Fibonacci lattices in the local frame, turned
about n by a per-vertex angle (:mod:`prt.geometry.sampling`). The projection integrates
the minority set of each vertex: when at most half its rays are blocked,
T = T_unshadowed - (pi / S) sum over blocked y(w) (the exact cosine lobe as a control
variate: a vertex that sees the whole sky gets the closed form exactly); otherwise
T = (pi / S) sum over free y(w) (a vertex that sees nothing gets exactly zero). Both are
unbiased; they differ by the quadrature error of the unshadowed integral, O(1/S) for
these stratified sets. The basis is evaluated (:func:`prt.sh.basis.eval_into`) only for
the minority rays, so the projection costs far less than the ray casting.
"""

from __future__ import annotations

import functools
import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from prt._jit import jit
from prt.constants import N_BASE_SETS
from prt.errors import PrtError
from prt.geometry.sampling import base_sets, vertex_set_into
from prt.settings import TransferSettings, check_order
from prt.sh import zonal
from prt.sh.basis import eval_into  # numba-callable basis kernel


@jit
def _rays_kernel(P, N, eps, lo, hi, cbase, ucbase, glossy, seed, O, D, R, J):
    """Origins O and directions D (float32, ((hi-lo)*S, 3)) of vertices lo..hi-1; R
    ((hi-lo), 3, 3) and J ((hi-lo),) receive each vertex's frame and base-set index.
    ``cbase`` (n_sets, S, 3) holds the cosine-weighted base sets already in cast order
    (ray b*S + c is direction cbase[J[b], c] = base[J[b], cast[J[b], c]]); vertices with
    ``glossy[v]`` take theirs from the uniform sets ``ucbase`` (same shape)."""
    S = cbase.shape[1]
    n_sets = cbase.shape[0]
    for b in range(hi - lo):
        v = lo + b
        nx, ny, nz = N[v, 0], N[v, 1], N[v, 2]
        j = vertex_set_into(seed, v, nx, ny, nz, n_sets, R[b])
        J[b] = j
        ox = P[v, 0] + eps[v] * nx
        oy = P[v, 1] + eps[v] * ny
        oz = P[v, 2] + eps[v] * nz
        src = ucbase[j] if glossy[v] else cbase[j]
        for c in range(S):
            r = b * S + c
            lx, ly, lz = src[c, 0], src[c, 1], src[c, 2]
            O[r, 0] = ox
            O[r, 1] = oy
            O[r, 2] = oz
            D[r, 0] = R[b, 0, 0] * lx + R[b, 0, 1] * ly + R[b, 0, 2] * lz
            D[r, 1] = R[b, 1, 0] * lx + R[b, 1, 1] * ly + R[b, 1, 2] * lz
            D[r, 2] = R[b, 2, 0] * lx + R[b, 2, 1] * ly + R[b, 2, 2] * lz


@jit
def minority_blocked(vis: np.ndarray, b: int, S: int) -> bool:
    """Whether at most half of vertex b's S rays are blocked (the blocked share of a
    ray being 1 - vis, ``vis`` its visibility in [0, 1]): then the blocked shares are
    the minority set to integrate (module docstring)."""
    blocked = 0.0
    for k in range(S):
        blocked += 1.0 - vis[b * S + k]
    return 2.0 * blocked <= S


@jit
def frame_dir(R: np.ndarray, b: int, base: np.ndarray, j: int, k: int) -> tuple[float, float, float]:
    """Direction k of base set j turned into vertex b's frame R[b], in float64."""
    lx, ly, lz = base[j, k, 0], base[j, k, 1], base[j, k, 2]
    x = R[b, 0, 0] * lx + R[b, 0, 1] * ly + R[b, 0, 2] * lz
    y = R[b, 1, 0] * lx + R[b, 1, 1] * ly + R[b, 1, 2] * lz
    z = R[b, 2, 0] * lx + R[b, 2, 1] * ly + R[b, 2, 2] * lz
    return x, y, z


@jit
def zonal_into(lam: np.ndarray, y: np.ndarray, bands: int, out: np.ndarray) -> None:
    """out[i] = lam_l y[i] for the coefficients i of bands l < ``bands``: a zonal
    function about the direction where ``y`` was evaluated."""
    for l in range(bands):
        for i in range(l * l, (l + 1) * (l + 1)):
            out[i] = lam[l] * y[i]


@jit
def _base_order_kernel(x, J, cast, ucast, glossy, out):
    """out[b*S + cast[J[b], c]] = x[b*S + c] (ucast where glossy[b]): per-ray results
    (rows of x (B*S, m)) from cast order back to base order."""
    S = cast.shape[1]
    for b in range(J.shape[0]):
        j = J[b]
        order = ucast if glossy[b] else cast
        for c in range(S):
            dst = b * S + order[j, c]
            for q in range(x.shape[1]):
                out[dst, q] = x[b * S + c, q]


def _in_cast_order(base, cast):
    """base (n_sets, S, 3) with each set's directions in its cast order (n_sets, S)
    (C-contiguous, so the ray kernel reads them in sequence)."""
    return np.ascontiguousarray(np.take_along_axis(base, cast[..., None], axis=1))


def cast_order(base: np.ndarray, cells: int = 8) -> NDArray[np.int64]:
    """The order (n_sets, S) int64 in which each base set's directions are cast: along a
    Morton curve over a cells x cells grid of the local (x, y) disk, so that consecutive
    rays (one Embree packet) point close together. Embree traverses such a packet as a
    bundle: OCCLUDED on the bunny runs ~5% faster at 64 rays per vertex, ~12% at 256 and
    ~35% at 4096 than in lattice order, whose neighbours are a golden angle apart. Only
    the casting order changes: results return to base order
    (:meth:`Sampler.to_base_order`) before anything sums them, so transfer is bit for
    bit the same."""
    ij = np.clip(((base[..., :2] + 1.0) * 0.5 * cells).astype(np.int64), 0, cells - 1)
    code = np.zeros(base.shape[:2], dtype=np.int64)
    for bit in range(int(cells - 1).bit_length()):
        code |= (((ij[..., 0] >> bit) & 1) << (2 * bit)
                 | ((ij[..., 1] >> bit) & 1) << (2 * bit + 1))
    return np.ascontiguousarray(np.argsort(code, axis=1, kind="stable"))


@jit
def _project_kernel(vis, base, J, R, normals, lam, control, order, scale, out):
    """SH projection of each vertex's samples (B = out.shape[0] vertices, S each).

    ``vis`` (B S,) float64 in [0, 1] is each ray's visibility: 0 or 1 for the point
    itself, the face-limit weight W(w) where the ray is free
    (:mod:`prt.geometry.fans`). Integrates the minority set: with little blocked,
    out = lam_l y_lm(n) - scale * sum of (1 - vis) y(w) (the closed-form cosine lobe
    about ``normals[b]``, Funk–Hecke eigenvalues ``lam`` (order,), as a control variate:
    exact when nothing is blocked); otherwise out = scale * sum of vis y(w) (exactly
    zero when everything is blocked). For 0/1 visibilities these are the sums over
    the blocked and the free rays, bit for bit. Directions w = R[b] base[J[b], k] are
    rebuilt in float64. ``control`` False forces the plain visible-ray sum (used to
    measure the quadrature error alone).
    """
    S = base.shape[1]
    C = order * order
    y = np.empty(C)
    for b in range(out.shape[0]):
        use_blocked = control and minority_blocked(vis, b, S)
        if use_blocked:
            eval_into(normals[b, 0], normals[b, 1], normals[b, 2], order, y)
            zonal_into(lam, y, order, out[b])
        else:
            for i in range(C):
                out[b, i] = 0.0
        j = J[b]
        for k in range(S):
            a = vis[b * S + k]
            wk = -scale * (1.0 - a) if use_blocked else scale * a
            if wk == 0.0:
                continue
            x, yy, z = frame_dir(R, b, base, j, k)
            eval_into(x, yy, z, order, y)
            for i in range(C):
                out[b, i] += wk * y[i]


def unshadowed(normals: ArrayLike, order: int) -> NDArray[np.float64]:
    """Closed-form unshadowed transfer lambda_l y_lm(n), (V, C) float64."""
    order = check_order(order)
    return zonal.directional(zonal.clamped_cosine(order), np.asarray(normals, np.float64))


class Sampler:
    """The base direction sets for one (samples, order) and the per-chunk kernels."""

    def __init__(self, samples: int, order: int) -> None:
        self.samples = samples
        self.order = order
        self.base = base_sets(samples, N_BASE_SETS)
        self.cast = cast_order(self.base)
        self.cbase = _in_cast_order(self.base, self.cast)
        self.lam = zonal.clamped_cosine(order)

    @functools.cached_property
    def ubase(self) -> NDArray[np.float64]:
        """The uniform-hemisphere sets of glossy vertices (:mod:`prt.transfer.glossy`)."""
        return base_sets(self.samples, N_BASE_SETS, "uniform")

    @functools.cached_property
    def ucast(self) -> NDArray[np.int64]:
        """The cast order of :attr:`ubase` (:func:`cast_order`)."""
        return cast_order(self.ubase)

    @functools.cached_property
    def ucbase(self) -> NDArray[np.float64]:
        """:attr:`ubase` in its cast order (as :attr:`cbase` is :attr:`base` in
        :attr:`cast`)."""
        return _in_cast_order(self.ubase, self.ucast)

    def rays(self, P: np.ndarray, N: np.ndarray, eps: np.ndarray, lo: int, hi: int, seed: int,
             glossy: np.ndarray | None = None
             ) -> tuple[NDArray[np.float32], NDArray[np.float32], NDArray[np.float64],
                        NDArray[np.int64]]:
        """Ray origins O and directions D ((hi-lo)*S, 3) float32 of vertices lo..hi-1
        (origins P + eps N; each vertex's rays in :func:`cast_order`, see
        :meth:`to_base_order`), each vertex's frame R (hi-lo, 3, 3) and base set J.
        ``glossy`` (V,) bool, optional: vertices that cast uniform-hemisphere rays."""
        B, S = hi - lo, self.samples
        O = np.empty((B * S, 3), dtype=np.float32)
        D = np.empty((B * S, 3), dtype=np.float32)
        R = np.empty((B, 3, 3))
        J = np.empty(B, dtype=np.int64)
        if glossy is None or not glossy[lo:hi].any():
            glossy, ucbase = np.zeros(hi, dtype=np.bool_), self.cbase
        else:
            ucbase = self.ucbase
        _rays_kernel(P, N, eps, lo, hi, self.cbase, ucbase, glossy, seed, O, D, R, J)
        return O, D, R, J

    def to_base_order(self, x: np.ndarray, J: np.ndarray, glossy: np.ndarray | None = None) -> np.ndarray:
        """Per-ray values x ((B*S,) or (B*S, m), in cast order, as :meth:`rays` made
        them) in base order: entry b*S + k belongs to base direction k of vertex b (what
        the projections and the bounce rows read). ``glossy`` (B,) bool: the chunk's
        vertices that cast uniform rays."""
        ucast = self.cast
        if glossy is None or not glossy.any():
            glossy = np.zeros(J.shape[0], dtype=np.bool_)
        else:
            ucast = self.ucast
        out = np.empty_like(x)
        _base_order_kernel(x.reshape(x.shape[0], -1), J, self.cast, ucast,
                           np.ascontiguousarray(glossy, dtype=np.bool_),
                           out.reshape(x.shape[0], -1))
        return out

    def project(self, vis: np.ndarray, R: np.ndarray, J: np.ndarray,
                normals: np.ndarray) -> NDArray[np.float64]:
        """(B, C) transfer of B vertices with unit ``normals`` (B, 3) from ``vis``
        ((B*S,) float64 visibility in [0, 1], base order: :func:`_project_kernel`)."""
        out = np.empty((R.shape[0], self.order * self.order))
        _project_kernel(vis, self.base, J, R, normals, self.lam, True, self.order,
                        math.pi / self.samples, out)
        return out


def unshadowed_mc(normals: ArrayLike, order: int, samples: int, seed: int = 0) -> NDArray[np.float64]:
    """Monte Carlo unshadowed transfer with the precompute's own directions, (V, C).

    The same sampler and projection as the shadowed mode with every ray unblocked:
    comparing it with :func:`unshadowed` measures the quadrature error alone.
    """
    N = np.ascontiguousarray(normals, dtype=np.float64)
    if N.ndim != 2 or N.shape[1] != 3:
        raise PrtError(f"normals must have shape (V, 3), got {N.shape}")
    st = TransferSettings(order=order, mode="unshadowed", samples=samples, seed=seed)
    order, samples, seed = st.order, st.samples, st.seed
    smp = sampler(samples, order)
    V = N.shape[0]
    _, _, R, J = smp.rays(np.zeros_like(N), N, np.zeros(V), 0, V, seed)
    # every ray free, no control variate: the plain estimate (pi/S) sum y(w)
    out = np.empty((V, order * order))
    _project_kernel(np.ones(V * samples), smp.base, J, R, N, smp.lam, False,
                    order, math.pi / samples, out)
    return out


@functools.lru_cache(maxsize=8)
def sampler(samples: int, order: int) -> Sampler:
    """The :class:`Sampler` of (samples, order), built once per process."""
    return Sampler(samples, order)
