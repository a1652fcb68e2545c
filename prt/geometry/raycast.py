"""The one embreex adapter: float32 cast, chunking, a thread pool on all cores.

Embree works in float32; this module is the only place that casts to it and the only
one that imports embreex. embreex releases the GIL inside ``run``, so casting chunks
from a thread pool uses every core. embreex fixes tnear = 0: callers offset their ray
origins off the surface themselves (see :mod:`prt.constants`).

embreex facts relied on: ``run(o, d, query='OCCLUDED')`` returns int32, 0 where the
ray is blocked and -1 where it is free; ``run(o, d, output=1)`` returns a dict with
``u``, ``v``, ``Ng``, ``tfar``, ``primID`` (-1 = miss) and ``geomID``; ``dists`` sets
each ray's tfar.

Arrays: vertices (V, 3), faces (F, 3); origins and directions (N, 3). A hit at
(prim, u, v) is the point (1 - u - v) p0 + u p1 + v p2 of triangle ``faces[prim]``.
"""

import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from prt._jit import jit
from prt.errors import PrtError

#: Rays per embreex call when a large query is split over threads.
_PIECE = 1 << 16


@dataclass(frozen=True)
class Hits:
    """Closest hits of N rays.

    Attributes
    ----------
    prim : (N,) int32, face index, -1 for a miss
    u, v : (N,) float32, barycentric coordinates of vertices 1 and 2 of the face
    t : (N,) float32, ray parameter of the hit (distance for unit directions); inf
        for a miss
    """

    prim: np.ndarray
    u: np.ndarray
    v: np.ndarray
    t: np.ndarray


@jit
def _copy_hits_kernel(p, ru, rv, rt, prim, u, v, t):
    """One pass from embreex's output (p, ru, rv, rt) into prim, u, v, t, with u = v =
    0 and t = inf at misses (p < 0); no float64 temporaries."""
    for i in range(p.shape[0]):
        prim[i] = p[i]
        if p[i] < 0:
            u[i] = 0.0
            v[i] = 0.0
            t[i] = np.inf
        else:
            u[i] = ru[i]
            v[i] = rv[i]
            t[i] = rt[i]


def default_threads():
    """Number of worker threads: the CPUs this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


class RayScene:
    """An Embree scene of one triangle mesh.

    Parameters
    ----------
    vertices : (V, 3) float, world units
    faces : (F, 3) int, indices into vertices
    threads : int, optional, worker threads for large queries (default: all CPUs)
    """

    def __init__(self, vertices, faces, threads=None):
        from embreex import rtcore_scene
        from embreex.mesh_construction import TriangleMesh

        v = np.asarray(vertices)
        f = np.asarray(faces)
        if v.ndim != 2 or v.shape[1] != 3 or v.shape[0] == 0:
            raise PrtError(f"ray scene vertices must have shape (V, 3), V > 0, got {v.shape}")
        if f.ndim != 2 or f.shape[1] != 3 or f.shape[0] == 0:
            raise PrtError(f"ray scene faces must have shape (F, 3), F > 0, got {f.shape}")
        if not np.all(np.isfinite(v)):
            raise PrtError("ray scene vertices contain NaN/Inf")
        if not np.issubdtype(f.dtype, np.integer) or f.min() < 0 or f.max() >= v.shape[0]:
            raise PrtError(f"ray scene faces must be integer indices in [0, {v.shape[0]})")
        self.n_faces = int(f.shape[0])
        self._vertices = np.ascontiguousarray(v, dtype=np.float32)
        self._faces = np.ascontiguousarray(f, dtype=np.int32)
        self._scene = rtcore_scene.EmbreeScene()
        # keep a reference: the Embree buffers point into these arrays
        self._mesh = TriangleMesh(self._scene, self._vertices, self._faces)
        # embreex commits (builds the BVH) on the first run(); do it here, once, so that
        # threads never race to commit the same scene
        self._scene.run(np.zeros((1, 3), np.float32), np.ones((1, 3), np.float32),
                        query="OCCLUDED")
        self.threads = default_threads() if threads is None else max(1, int(threads))
        self._pool = None

    # ------------------------------------------------------------------ validation

    @staticmethod
    def _rays(origins, directions):
        o = np.asarray(origins)
        d = np.asarray(directions)
        if o.ndim != 2 or o.shape[1] != 3 or d.shape != o.shape:
            raise PrtError(f"ray origins and directions must both have shape (N, 3), "
                           f"got {o.shape} and {d.shape}")
        o = np.ascontiguousarray(o, dtype=np.float32)
        d = np.ascontiguousarray(d, dtype=np.float32)
        if not (np.all(np.isfinite(o)) and np.all(np.isfinite(d))):
            raise PrtError("ray origins or directions contain NaN/Inf")
        return o, d

    def _map(self, fn, n, parallel):
        """Run fn(start, stop) over pieces of [0, n); threads when worth it."""
        if not parallel or self.threads == 1 or n <= _PIECE:
            fn(0, n)
            return
        if self._pool is None:
            self._pool = ThreadPoolExecutor(self.threads, thread_name_prefix="prt-ray")
        piece = max(_PIECE // 4, -(-n // (4 * self.threads)))
        futures = [self._pool.submit(fn, s, min(n, s + piece)) for s in range(0, n, piece)]
        for fut in futures:
            fut.result()

    # --------------------------------------------------------------------- queries

    def occluded(self, origins, directions, tfar=None, parallel=True, validate=True):
        """Whether each ray hits any triangle with 0 <= t < tfar.

        Parameters
        ----------
        origins, directions : (N, 3) float, world units; directions need not be unit
            (t is then measured in units of |d|)
        tfar : None, float or (N,) float; default: unbounded
        parallel : bool, split over the thread pool (callers already running on
            worker threads pass False)
        validate : bool, check shapes and finiteness (a full pass over the rays);
            internal callers that generate C-contiguous float32 rays themselves
            pass False

        Returns
        -------
        (N,) bool, True where blocked.
        """
        o, d = self._rays(origins, directions) if validate else (origins, directions)
        n = o.shape[0]
        dists = None
        if tfar is not None:
            # a writable copy: embreex refuses read-only buffers
            dists = np.array(np.broadcast_to(np.asarray(tfar, dtype=np.float32), (n,)))
            if np.any(np.isnan(dists)) or np.any(dists < 0):
                raise PrtError("tfar must be non-negative and not NaN")
        out = np.empty(n, dtype=bool)

        def run(s, e):
            if e > s:
                r = self._scene.run(o[s:e], d[s:e], dists=None if dists is None
                                    else dists[s:e], query="OCCLUDED")
                out[s:e] = r == 0  # embreex: 0 blocked, -1 free

        self._map(run, n, parallel)
        return out

    def intersect(self, origins, directions, parallel=True, validate=True):
        """Closest hit of each ray (t >= 0).

        Parameters
        ----------
        origins, directions : (N, 3) float, world units
        parallel, validate : bool, as for :meth:`occluded`

        Returns
        -------
        Hits with (N,) arrays prim, u, v, t.
        """
        o, d = self._rays(origins, directions) if validate else (origins, directions)
        n = o.shape[0]
        prim = np.empty(n, dtype=np.int32)
        u = np.empty(n, dtype=np.float32)
        v = np.empty(n, dtype=np.float32)
        t = np.empty(n, dtype=np.float32)

        def run(s, e):
            if e > s:
                r = self._scene.run(o[s:e], d[s:e], output=1)
                _copy_hits_kernel(r["primID"], r["u"], r["v"], r["tfar"], prim[s:e],
                                  u[s:e], v[s:e], t[s:e])

        self._map(run, n, parallel)
        return Hits(prim, u, v, t)

    def close(self):
        """Stop the worker threads (also done when the scene is garbage collected)."""
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None

    def __del__(self):
        pool = getattr(self, "_pool", None)
        if pool is not None:
            pool.shutdown(wait=False)
