"""The plan of a precompute: the validated geometry every chunk reads, the chunks of
vertices, and the key that identifies the job.

A :class:`Geometry` is plain arrays only (picklable, sent once to each worker): the scene
translated to its :func:`prt.geometry.rays.trace_origin` frame, the ray origins, the
traced faces' winding normals and the twin layer. A :class:`Plan` adds the settings and
the chunk bounds; its :attr:`Plan.key` is what a stored chunk must match to be reused
(:mod:`prt.transfer.store`). The chunk size depends only on the job, never on the thread
count, so an interrupted run can resume with other threads.
"""

from __future__ import annotations

import hashlib
import logging
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

import prt
from prt.constants import N_BASE_SETS
from prt.errors import PrtError
from prt.geometry.fans import Fans
from prt.geometry.mesh import face_areas
from prt.geometry.rays import ray_origins, trace_origin
from prt.geometry.twins import TwinLayer
from prt.settings import TransferSettings, check_seed, positive_int
from prt.transfer.sampler import sampler

log = logging.getLogger("prt")

#: Rays cast per work chunk. 2**17 rays is 3 MiB of float32 origins and directions and
#: ~20 ms of casting per thread: large enough to amortise a Python-level round trip and
#: Embree's per-call set-up (< 1%), small enough that the threads finish together
#: (the last chunk leaves one core idle for at most its length: with 2**19 rays that
#: cost ~5% of a 9M-ray interreflected bunny, measured) and an interrupted run loses
#: little.
CHUNK_RAYS = 1 << 17

#: Smallest chunk worth a thread hand-off (~50 us of Python and pool overhead each):
#: 2**15 rays take ~2 ms to cast, so the hand-off costs < 3%.
MIN_CHUNK_RAYS = 1 << 15

#: Version of how ray origins are placed (trace_origin, ray_offsets, inward_directions):
#: chunks cast from differently placed origins must not be mixed on resume.
ORIGINS_VERSION = 2


@dataclass(frozen=True, eq=False)
class MeshArrays:
    """The validated arrays of a scene mesh (world space).

    positions, normals (unit), albedo (V, 3) float64; faces (F, 3) int64;
    double_sided (F,) bool; twins :class:`prt.geometry.twins.TwinLayer`; glossy (V,)
    bool, the vertices with a glossy material (they get transfer matrices,
    :mod:`prt.transfer.glossy`).
    """

    positions: np.ndarray
    normals: np.ndarray
    faces: np.ndarray
    albedo: np.ndarray
    double_sided: np.ndarray
    twins: TwinLayer
    glossy: np.ndarray

    def hash(self) -> str:
        """sha256 (hex) of every array and the traced-face count."""
        h = hashlib.sha256()
        h.update(str(self.twins.n_traced).encode())
        # the glossy mask only when some vertex is glossy: diffuse jobs keep their keys
        extra = (self.glossy,) if self.glossy.any() else ()
        for a in (self.positions, self.normals, self.faces, self.albedo, self.double_sided,
                  self.twins.face_twin.astype(np.int64), *extra):
            h.update(str(a.shape).encode())
            h.update(np.ascontiguousarray(a).tobytes())
        return h.hexdigest()


def mesh_arrays(mesh: Any) -> MeshArrays:
    """Validate a :class:`prt.geometry.world.SceneMesh` (or any object with
    ``positions`` (V, 3), ``normals`` (V, 3) unit, ``faces`` (F, 3), ``albedo`` (V, 3),
    optionally ``double_sided`` (F,) and ``twins``; without ``twins`` every face is
    single-sided and traced)."""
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
    twins = getattr(mesh, "twins", None)
    twins = TwinLayer.none(F.shape[0]) if twins is None else twins
    if twins.n_faces != F.shape[0]:
        raise PrtError(f"the mesh's twin layer has {twins.n_faces} faces, the mesh "
                       f"{F.shape[0]}")
    n = twins.n_traced
    if np.any(two[:n] & (twins.face_twin[:n] < 0)):
        log.warning("mesh has double-sided faces without twins: their backs reflect "
                    "nothing (build it with prt.geometry.world.with_twins)")
    glossy = getattr(mesh, "glossy", None)
    glossy = np.zeros(V, np.bool_) if glossy is None else np.ascontiguousarray(glossy, np.bool_)
    if glossy.shape != (V,):
        raise PrtError(f"mesh glossy flags must be ({V},), got {glossy.shape}")
    return MeshArrays(P, N, F, A, two, twins, glossy)


@dataclass(frozen=True, eq=False)
class Geometry:
    """What every chunk estimator reads: plain arrays, in the traced frame.

    Attributes
    ----------
    key : str, the mesh hash (:meth:`MeshArrays.hash`); estimators cache their Embree
        scene under it
    positions : (V, 3) float64, translated by -trace_origin
    normals : (V, 3) float64, unit
    origins : (V, 3) float64, p + eps t (the nudge into the vertex's own faces); rays
        start at origins + eps n
    eps : (V,) float64, per-vertex ray offsets
    faces : (F, 3) int64, all faces, twins included
    traced_faces : (F_traced, 3) int64, the faces put into Embree
    fnormal : (F_traced, 3) float64, winding normals (unnormalised) of the traced faces
    face_twin : (F,) int32, the twin layer
    glossy : (V,) bool, vertices that get transfer matrices
    fans : :class:`prt.geometry.fans.Fans` or None, the faces around each vertex when
        vertex transfer is the face limit (``vertex_transfer = "face_limit"``), None for
        the transfer of the vertex point
    """

    key: str
    positions: np.ndarray
    normals: np.ndarray
    origins: np.ndarray
    eps: np.ndarray
    faces: np.ndarray
    traced_faces: np.ndarray
    fnormal: np.ndarray
    face_twin: np.ndarray
    glossy: np.ndarray
    fans: Fans | None = None

    @classmethod
    def of(cls, arrays: MeshArrays, vertex_transfer: str = "point") -> Geometry:
        """The geometry of ``arrays``, with the vertex fans for ``"face_limit"``."""
        P = arrays.positions - trace_origin(arrays.positions)
        origins, eps = ray_origins(P, arrays.faces, arrays.normals)
        traced = np.ascontiguousarray(arrays.faces[:arrays.twins.n_traced])
        return cls(key=arrays.hash(), positions=P, normals=arrays.normals, origins=origins,
                   eps=eps, faces=arrays.faces, traced_faces=traced,
                   fnormal=face_areas(P, traced)[1], face_twin=arrays.twins.face_twin,
                   glossy=arrays.glossy,
                   fans=(Fans.of(P, arrays.faces, arrays.normals)
                         if vertex_transfer == "face_limit" else None))


def chunk_vertices(n_vertices: int, samples: int, chunk_rays: int | None = None) -> int:
    """Vertices per work chunk: about ``chunk_rays`` (default CHUNK_RAYS) rays, but at
    least 16 chunks so every thread of a small job has work to the end, and no chunk
    below MIN_CHUNK_RAYS rays. It depends only on the job, never on the thread count,
    as the chunk key requires."""
    if chunk_rays is not None:
        return max(1, positive_int(chunk_rays, "chunk_rays") // samples)
    per = min(CHUNK_RAYS // samples, -(-n_vertices // 16))
    return max(1, per, -(-MIN_CHUNK_RAYS // samples))


@dataclass(frozen=True, eq=False)
class Plan:
    """The chunks of one precompute.

    Attributes
    ----------
    geometry : Geometry
    settings : prt.settings.TransferSettings
    bounds : list of (lo, hi), the vertex range of each chunk, in order
    key : dict, JSON-serialisable identity of the job (mesh hash, settings that change
        the chunks, chunk size, sampling and origin versions)
    """

    geometry: Geometry
    settings: TransferSettings
    bounds: list[tuple[int, int]]
    key: dict[str, Any]

    @classmethod
    def make(cls, arrays: MeshArrays, settings: TransferSettings, chunk_rays: int | None = None,
             start: int = 0) -> Plan:
        """The plan estimating vertices start..V-1 (all by default) of ``arrays``."""
        V = arrays.positions.shape[0]
        per = chunk_vertices(V - start, settings.samples, chunk_rays)
        geometry = Geometry.of(arrays, settings.vertex_transfer)
        key = {"prt_version": prt.__version__, "mesh": geometry.key,
               "order": settings.order, "mode": settings.mode, "samples": settings.samples,
               "seed": settings.seed, "chunk": per, "n_sets": N_BASE_SETS,
               "origins": ORIGINS_VERSION}
        if start:
            key["start"] = start
        if settings.vertex_transfer != "point":  # the point's chunks keep their keys
            key["vertex_transfer"] = settings.vertex_transfer
        bounds = [(lo, min(V, lo + per)) for lo in range(start, V, per)]
        return cls(geometry, settings, bounds, key)

    def rays(self, i: int) -> int:
        """Rays cast by chunk i."""
        lo, hi = self.bounds[i]
        return (hi - lo) * self.settings.samples


def vertex_rays(mesh: Any, lo: int, hi: int, samples: int,
                seed: int = 0) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """The exact float32 rays the precompute casts for vertices lo..hi-1 (uniform over the
    hemisphere for the vertices of glossy objects, ``mesh.glossy``).

    Returns origins, directions ((hi-lo)*samples, 3) float32, vertex-major, each vertex's
    rays in the order they are cast (:func:`prt.transfer.sampler.cast_order`), in world
    coordinates (the precompute itself traces a scene far from the origin about its
    centre, :func:`prt.geometry.rays.trace_origin`). Used by the benchmark to time raw
    Embree on the same rays.
    """
    a = mesh_arrays(mesh)
    origins, eps = ray_origins(a.positions, a.faces, a.normals)
    smp = sampler(positive_int(samples, "samples"), 1)
    O, D, _, _ = smp.rays(origins, a.normals, eps, int(lo), int(hi), check_seed(seed),
                          a.glossy)
    return O, D
