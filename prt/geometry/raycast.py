"""The one Embree adapter: input checks, float32 cast, chunking, a thread pool on all cores.

Embree works in float32; this module is the only place that casts to it and, with
:mod:`prt.geometry.embree` (the ctypes binding it uses), the only one that touches
Embree. Two paths answer the same queries, chosen by the environment variable
``PRT_RAYS`` (or the ``path`` argument):

* ``packet`` (default): Embree's packet interface (``rtcOccludedK``, ``rtcIntersectK``
  at the widths :func:`prt.geometry.embree.widths` picks for the CPU: 8 with AVX2, 16
  for OCCLUDED with AVX-512) called from a numba kernel that holds no GIL
  (:mod:`prt.geometry.embree`);
* ``embreex``: embreex's ``run``, one ``rtcOccluded1`` / ``rtcIntersect1`` per ray in
  a Cython loop (also GIL-free); kept as the reference and the fallback.

Both build the scene with the same flags (``RTC_SCENE_FLAG_ROBUST``, embreex's choice;
see :data:`prt.geometry.embree.SCENE_FLAGS`) and give bit-identical answers
(tests/geometry/test_raycast_paths.py). Both release the GIL, so casting chunks from a
thread pool uses every core. Both fix tnear = 0: callers offset their ray origins off
the surface themselves (see :mod:`prt.constants`). Every check on user input happens
here, before any call into C: a mesh with no triangles, NaN/Inf (or beyond float32)
coordinates, a face index out of range; rays of the wrong shape, NaN/Inf, a zero
direction; a negative or NaN tfar.

embreex facts relied on: ``run(o, d, query='OCCLUDED')`` returns int32, 0 where the
ray is blocked and -1 where it is free; ``run(o, d, output=1)`` returns a dict with
``u``, ``v``, ``Ng``, ``tfar``, ``primID`` (-1 = miss) and ``geomID``; ``dists`` sets
each ray's tfar.

Arrays: vertices (V, 3), faces (F, 3); origins and directions (N, 3). A hit at
(prim, u, v) is the point (1 - u - v) p0 + u p1 + v p2 of triangle ``faces[prim]``.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from prt._jit import jit
from prt.errors import PrtError

#: Rays per call when a large query is split over threads.
_PIECE = 1 << 16
#: The ray-casting paths, by the name ``PRT_RAYS`` takes; the first is the default.
PATHS = ("packet", "embreex")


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


def ray_path(path: str | None = None) -> str:
    """The ray-casting path to use: ``path``, else ``$PRT_RAYS``, else ``packet``."""
    name = path if path is not None else (os.environ.get("PRT_RAYS") or PATHS[0])
    if name not in PATHS:
        raise PrtError(f"PRT_RAYS must be one of {', '.join(PATHS)}, got {name!r}")
    return name


class _PacketPath:
    """Embree packets from a GIL-free numba kernel (:mod:`prt.geometry.embree`)."""

    def __init__(self, vertices, faces):
        from prt.geometry import embree

        self._embree = embree
        self._scene = embree.Scene(vertices, faces)
        self._widths = embree.widths()

    def occluded(self, o, d, dists, out):
        tfar = np.empty(0, np.float32) if dists is None else dists
        self._embree.occluded_kernel(self._scene.handle, o, d, tfar, out, self._widths[0])

    def intersect(self, o, d, prim, u, v, t):
        self._embree.intersect_kernel(self._scene.handle, o, d, prim, u, v, t,
                                      self._widths[1])


class _EmbreexPath:
    """embreex's ``run``: one single-ray Embree call per ray."""

    def __init__(self, vertices, faces):
        from embreex import rtcore_scene
        from embreex.mesh_construction import TriangleMesh

        self._scene = rtcore_scene.EmbreeScene()
        # keep a reference: the Embree buffers point into these arrays
        self._mesh = TriangleMesh(self._scene, vertices, faces)
        # embreex commits (builds the BVH) on the first run(); do it here, once, so that
        # threads never race to commit the same scene
        self._scene.run(np.zeros((1, 3), np.float32), np.ones((1, 3), np.float32),
                        query="OCCLUDED")

    def occluded(self, o, d, dists, out):
        r = self._scene.run(o, d, dists=dists, query="OCCLUDED")
        out[:] = r == 0  # embreex: 0 blocked, -1 free

    def intersect(self, o, d, prim, u, v, t):
        r = self._scene.run(o, d, output=1)
        _copy_hits_kernel(r["primID"], r["u"], r["v"], r["tfar"], prim, u, v, t)


_PATH_CLASSES: dict[str, type[_PacketPath | _EmbreexPath]] = {"packet": _PacketPath,
                                                               "embreex": _EmbreexPath}


def default_threads() -> int:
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
    path : str, optional, ``packet`` or ``embreex`` (default: :func:`ray_path`)
    """

    def __init__(self, vertices: ArrayLike, faces: ArrayLike, threads: int | None = None,
                 path: str | None = None) -> None:
        self.path = ray_path(path)
        v = np.asarray(vertices)
        f = np.asarray(faces)
        if v.ndim != 2 or v.shape[1] != 3 or v.shape[0] == 0:
            raise PrtError(f"ray scene vertices must have shape (V, 3), V > 0, got {v.shape}")
        if f.ndim != 2 or f.shape[1] != 3 or f.shape[0] == 0:
            raise PrtError(f"ray scene faces must have shape (F, 3), F > 0, got {f.shape}")
        if not np.issubdtype(v.dtype, np.number) or np.iscomplexobj(v):
            raise PrtError(f"ray scene vertices must be real numbers, got {v.dtype}")
        if v.shape[0] > np.iinfo(np.int32).max:
            raise PrtError(f"ray scene has {v.shape[0]} vertices, more than Embree's "
                           f"32-bit indices address")
        with np.errstate(over="ignore", invalid="ignore"):
            v32 = np.ascontiguousarray(v, dtype=np.float32)
        # after the cast: a finite float64 beyond float32's range becomes inf
        if not np.all(np.isfinite(v32)):
            raise PrtError("ray scene vertices contain NaN/Inf (or values beyond float32)")
        if not np.issubdtype(f.dtype, np.integer) or f.min() < 0 or f.max() >= v.shape[0]:
            raise PrtError(f"ray scene faces must be integer indices in [0, {v.shape[0]})")
        self.n_faces = int(f.shape[0])
        self._paths = _PATH_CLASSES[self.path](v32, np.ascontiguousarray(f, dtype=np.int32))
        self.threads = default_threads() if threads is None else max(1, int(threads))
        self._pool: ThreadPoolExecutor | None = None

    # ------------------------------------------------------------------ validation

    @staticmethod
    def _rays(origins: ArrayLike, directions: ArrayLike
              ) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        o = np.asarray(origins)
        d = np.asarray(directions)
        if o.ndim != 2 or o.shape[1] != 3 or d.shape != o.shape:
            raise PrtError(f"ray origins and directions must both have shape (N, 3), "
                           f"got {o.shape} and {d.shape}")
        if not (np.issubdtype(o.dtype, np.number) and np.issubdtype(d.dtype, np.number)) or (
                np.iscomplexobj(o) or np.iscomplexobj(d)):
            raise PrtError(f"ray origins and directions must be real numbers, got "
                           f"{o.dtype} and {d.dtype}")
        with np.errstate(over="ignore", invalid="ignore"):
            o = np.ascontiguousarray(o, dtype=np.float32)
            d = np.ascontiguousarray(d, dtype=np.float32)
        if not (np.all(np.isfinite(o)) and np.all(np.isfinite(d))):
            raise PrtError("ray origins or directions contain NaN/Inf (or values beyond "
                           "float32)")
        zero = np.flatnonzero(~np.any(d != 0, axis=1))
        if zero.size:
            raise PrtError(f"ray directions must be non-zero: {zero.size} rays have "
                           f"direction (0, 0, 0), the first is ray {zero[0]}")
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

    def occluded(self, origins: ArrayLike, directions: ArrayLike, tfar: ArrayLike | None = None,
                 parallel: bool = True, validate: bool = True) -> NDArray[np.bool_]:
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
        o, d = self._rays(origins, directions) if validate else (
            np.asarray(origins), np.asarray(directions))
        n = o.shape[0]
        dists = None
        if tfar is not None:
            # a writable copy: embreex refuses read-only buffers
            try:
                dists = np.array(np.broadcast_to(np.asarray(tfar, dtype=np.float32), (n,)))
            except (TypeError, ValueError):
                raise PrtError(f"tfar must be a number or an array of shape ({n},), got "
                               f"{np.shape(tfar)}") from None
            if np.any(np.isnan(dists)) or np.any(dists < 0):
                raise PrtError("tfar must be non-negative and not NaN")
        out = np.empty(n, dtype=bool)

        def run(s, e):
            if e > s:
                self._paths.occluded(o[s:e], d[s:e], None if dists is None else dists[s:e],
                                     out[s:e])

        self._map(run, n, parallel)
        return out

    def intersect(self, origins: ArrayLike, directions: ArrayLike, parallel: bool = True,
                  validate: bool = True) -> Hits:
        """Closest hit of each ray (t >= 0).

        Parameters
        ----------
        origins, directions : (N, 3) float, world units
        parallel, validate : bool, as for :meth:`occluded`

        Returns
        -------
        Hits with (N,) arrays prim, u, v, t.
        """
        o, d = self._rays(origins, directions) if validate else (
            np.asarray(origins), np.asarray(directions))
        n = o.shape[0]
        prim = np.empty(n, dtype=np.int32)
        u = np.empty(n, dtype=np.float32)
        v = np.empty(n, dtype=np.float32)
        t = np.empty(n, dtype=np.float32)

        def run(s, e):
            if e > s:
                self._paths.intersect(o[s:e], d[s:e], prim[s:e], u[s:e], v[s:e], t[s:e])

        self._map(run, n, parallel)
        return Hits(prim, u, v, t)

    def close(self) -> None:
        """Stop the worker threads (also done when the scene is garbage collected)."""
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None

    def __del__(self) -> None:
        pool = getattr(self, "_pool", None)
        if pool is not None:
            pool.shutdown(wait=False)
