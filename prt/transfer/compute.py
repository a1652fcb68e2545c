"""Per-vertex SH transfer of a scene mesh: the orchestrator of the precompute.

For vertex v with unit normal n the transfer of incident radiance is
T_i(v) = integral of V(v, w) max(n . w, 0) y_i(w) dw (shape (V, C), no albedo; Sloan,
Kautz & Snyder, "Precomputed radiance transfer for real-time rendering in dynamic,
low-frequency lighting environments", SIGGRAPH 2002). Outgoing radiance is
L_o(v) = (rho(v) / pi) sum_i T_i(v) L_i (docs/ARCHITECTURE.md, Transfer).

* **unshadowed** (V = 1): the closed form lambda_l y_lm(n) with the clamped-cosine
  Funk–Hecke eigenvalues lambda_l (:func:`prt.transfer.sampler.unshadowed`).
* **shadowed**: V from Embree OCCLUDED queries against the whole scene.
* **interreflected**: per colour channel (V, C, 3), the direct transfer plus every
  bounce of light from the scene's diffuse surfaces (:mod:`prt.transfer.bounce`).

:func:`compute` is short on purpose: it plans the work (:mod:`prt.transfer.plan`),
takes finished chunks from the store (:mod:`prt.transfer.store`), runs the rest of the
mode's estimator (:mod:`prt.transfer.estimators`) on an executor
(:mod:`prt.transfer.executor`), and for interreflection runs the bounce solver. Results
are bit-identical for a given seed whatever the executor, the threads, the chunk
completion order or interruptions. Sampling, ray origins and the twin layer are
described in :mod:`prt.transfer.sampler`, :mod:`prt.geometry.rays` and
:mod:`prt.geometry.twins`.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from prt.errors import ParamError, PrtError
from prt.geometry.world import Surface
from prt.kinds import registry
from prt.kinds.glossy import GlossyTransfer
from prt.settings import MAX_ORDER, TransferSettings, nonneg_int
from prt.sh import gaunt, phong
from prt.transfer import bounce as bouncer
from prt.transfer import glossy as glossy_kernels
from prt.transfer.estimators import ESTIMATORS, result_keys
from prt.transfer.executor import Executor, ThreadExecutor
from prt.transfer.plan import Plan, mesh_arrays
from prt.transfer.sampler import unshadowed
from prt.transfer.store import ChunkStore
from prt.types import PathLike

log = logging.getLogger("prt")


@dataclass
class TransferResult:
    """Output of :func:`compute`.

    Attributes
    ----------
    coeffs : (V, C) float32 (kind ``scalar``: unshadowed, shadowed) or (V, C, 3) float32
        (kind ``channel``: interreflected, per linear RGB channel); C = order**2, ordered
        l*(l+1)+m; for a mesh with glossy vertices a
        :class:`prt.kinds.glossy.GlossyTransfer` (kinds ``glossy``, ``glossy_channel``)
    settings : prt.settings.TransferSettings, what was computed
    bounces : int, bounces actually applied (0 for the direct modes)
    rays : int, rays cast by this call (0 for unshadowed; a resumed run counts only
        the chunks it computed)
    seconds : float, wall time of the ray casting, projection and bounces
    """

    coeffs: Any  # an array, or a structured transfer (GlossyTransfer)
    settings: TransferSettings
    bounces: int
    rays: int
    seconds: float

    @property
    def kind(self) -> str:
        """The transfer kind of ``coeffs`` (:mod:`prt.kinds`): the mode's, or the glossy
        kind a structured transfer names."""
        named = getattr(self.coeffs, "kind", None)
        return named if isinstance(named, str) else self.settings.kind


def compute(mesh: Surface, settings: TransferSettings | None = None, *, executor: Executor | None = None,
            threads: int | None = None, checkpoint: PathLike | None = None, resume: bool = False,
            progress: Callable[[int], object] | None = None, chunk_rays: int | None = None,
            finish: Callable[[TransferResult], object] | None = None, start: int = 0,
            known: Any = None) -> TransferResult:
    """Transfer vectors of every vertex of a scene mesh.

    Parameters
    ----------
    mesh : prt.geometry.world.SceneMesh, or any object with ``positions`` (V, 3),
        ``normals`` (V, 3) unit, ``faces`` (F, 3), ``albedo`` (V, 3) linear RGB and
        optionally ``double_sided`` (F,) and ``twins``, all in world space
    settings : prt.settings.TransferSettings, optional (default: shadowed, order 5,
        256 samples, seed 0; interreflection converged to the default tolerance)
    executor : prt.transfer.executor.Executor, optional (default: a ThreadExecutor of
        ``threads`` threads, all CPUs when None; give one or the other)
    checkpoint : path, optional, a folder for the finished chunks (removed on success,
        after ``finish``)
    resume : bool, reuse the finished chunks of an interrupted identical job (a chunk is
        validated before use, :mod:`prt.transfer.store`)
    progress : callable(rays_done_now), optional, called in the calling thread after
        each chunk; it may raise (e.g. KeyboardInterrupt) to stop the run
    chunk_rays : int, optional, rays per chunk (default:
        :func:`prt.transfer.plan.chunk_vertices`)
    finish : callable(TransferResult), optional, writes the result durably (e.g.
        :func:`prt.io.transferfile.save`); the checkpoint is removed only after it
        returns, so a failed final write (a full disk) loses no finished chunk
    start : int, estimate only vertices start..V-1; the whole mesh still occludes and
        reflects, and ``coeffs`` holds V - start vertices (adaptive refinement,
        :mod:`prt.transfer.refine`, computes its new vertices so)
    known : array, the plain transfer of vertices 0..start-1 (the mode's kind), which
        the interreflected mode gathers light from; required there when start > 0

    Returns
    -------
    TransferResult
    """
    settings = TransferSettings() if settings is None else settings
    arrays = mesh_arrays(mesh)
    start = _start(start, known, arrays, settings)
    t0 = time.perf_counter()
    if settings.mode == "unshadowed":
        T = unshadowed(arrays.normals[start:], settings.order)
        coeffs = _with_matrices(mesh, arrays, settings, T.astype(np.float32), None, start)
        result = TransferResult(coeffs, settings, 0, 0, time.perf_counter() - t0)
        if finish is not None:
            finish(result)
        return result
    if executor is not None and threads is not None:
        raise ParamError("threads", "and executor exclude each other: the executor has its own")
    executor = ThreadExecutor(threads) if executor is None else executor
    plan = Plan.make(arrays, settings, chunk_rays, start)
    store = None if checkpoint is None else ChunkStore(checkpoint, plan.key, resume)

    t0 = time.perf_counter()
    V, C = arrays.positions.shape[0], settings.order ** 2
    T0 = np.empty((V - start, C))
    parts: list[Any] = [None] * len(plan.bounds)  # each chunk's arrays, filled below
    todo = []
    for i, (lo, hi) in enumerate(plan.bounds):
        n_glossy = int(np.count_nonzero(arrays.glossy[lo:hi]))
        keys = result_keys(settings.mode, n_glossy > 0)
        got = None if store is None else store.load(
            i, lo, hi, keys, V, C, n_glossy=n_glossy, n_faces=arrays.faces.shape[0])
        if got is None:
            todo.append(i)  # missing, damaged or another job's: compute it
            continue
        _collect(i, got, plan, T0, parts, start)
        if progress is not None:
            progress(plan.rays(i))
    for batch in executor.batches(ESTIMATORS[settings.mode], (plan.geometry, settings),
                                  [plan.bounds[i] for i in todo]):
        batch = [(todo[j], res) for j, res in batch]
        if store is not None:  # chunks that arrived together: one durable write
            store.save_many([(i, *plan.bounds[i], res) for i, res in batch])
        for i, res in batch:
            _collect(i, res, plan, T0, parts, start)
            if progress is not None:
                progress(plan.rays(i))

    if settings.mode == "interreflected":
        rows = [(p["indptr"], p["indices"], p["data"]) for p in parts]
        bounds = [(lo - start, hi - start) for lo, hi in plan.bounds]
        if start:  # the new vertices bounced along a Morton curve, as below
            indptr, indices, data = bouncer.assemble(rows, bounds)
            coeffs, applied = bouncer.bounce_given(
                T0, arrays.albedo, indptr, indices, data, _vector(known), settings.bounces,
                settings.tolerance, bouncer.locality_order(arrays.positions[start:]))
        else:  # bounced along a Morton curve: cached gathers, the same bits
            order = bouncer.locality_order(arrays.positions)
            indptr, indices, data = bouncer.assemble(rows, bounds, order)
            coeffs, applied = bouncer.bounce(T0, arrays.albedo, indptr, indices, data,
                                             settings.bounces, settings.tolerance, order)
    else:
        coeffs, applied = T0.astype(np.float32), 0
    coeffs = _with_matrices(mesh, arrays, settings, coeffs, parts, start, known)
    seconds = time.perf_counter() - t0
    result = TransferResult(coeffs, settings, applied, sum(plan.rays(i) for i in todo),
                            seconds)
    if finish is not None:
        finish(result)
    if store is not None:
        store.clear()
    return result


def _warn_sharp(mesh, g, order):
    """Warn once per glossy exponent that the order cannot hold: which order keeps 99% of
    the lobe's energy (:func:`prt.sh.phong.energy_order`)."""
    exponent = np.asarray(mesh.exponent)[g]
    names = list(getattr(mesh, "names", []))
    ids = np.asarray(getattr(mesh, "object_id", np.zeros(len(mesh.exponent), int)))[g]
    for e in np.unique(exponent):
        need = phong.energy_order(float(e))
        if need is not None and need <= order:
            continue
        who = sorted({names[i] if i < len(names) else str(i) for i in ids[exponent == e]})
        log.warning("glossy exponent %g (%s) is too sharp for order %d, which keeps %.0f%% of "
                    "the lobe's energy: order %s keeps 99%%", e, ", ".join(who), order,
                    100 * phong.lobe_energy(float(e), order),
                    need if need is not None else f"above {MAX_ORDER}")


def _start(start, known, arrays, settings):
    """Validate ``start`` (0 <= start < V) and, for interreflection, ``known``."""
    V = arrays.positions.shape[0]
    start = nonneg_int(start, "start", V - 1)
    if start and settings.mode == "interreflected":
        want = registry.get(settings.kind).plain_shape(start, settings.order ** 2)
        if known is None or np.shape(_vector(known)) != want:
            raise ParamError("known", f"must be the {want} transfer of the first {start} "
                             f"vertices, got {None if known is None else np.shape(known)}")
    return start


def _vector(known):
    """The vector part of a transfer (the whole of a vector kind's plain array): what
    diffuse bounces gather from (:class:`prt.kinds.glossy.GlossyTransfer` has one)."""
    return getattr(known, "vector", known)


def _collect(i, res, plan, T0, parts, start=0):
    lo, hi = plan.bounds[i]
    T0[lo - start:hi - start] = res["T"]
    parts[i] = {k: v for k, v in res.items() if k != "T"}


def _with_matrices(mesh, arrays, settings, vector, parts, start=0, known=None):
    """``vector`` (the transfer of vertices start..V-1) unchanged for a diffuse scene;
    with glossy vertices among them, the :class:`prt.kinds.glossy.GlossyTransfer` of
    their matrices (:mod:`prt.transfer.glossy`): the identity when unshadowed (``parts``
    None), else the Gaunt contraction of the chunks' visibility, plus the interreflected
    light gathered from the converged diffuse transfer of every vertex (``known``'s for
    vertices 0..start-1)."""
    V = arrays.glossy.shape[0]
    g = start + np.flatnonzero(arrays.glossy[start:])
    if not np.any(arrays.glossy):
        return vector
    order, C = settings.order, settings.order ** 2
    if g.size:
        _warn_sharp(mesh, g, order)
    M: np.ndarray
    if parts is None:
        M = np.broadcast_to(np.eye(C, dtype=np.float32), (g.size, C, C)).copy()
    else:
        with_vis = [p for p in parts if "vis" in p]
        vis = (np.concatenate([p["vis"] for p in with_vis]) if with_vis
               else np.empty((0, gaunt.product_order(order) ** 2)))
        M = gaunt.contract(vis, order)
        if settings.mode == "interreflected":
            total = vector if not start else np.concatenate([_vector(known), vector])
            M = glossy_kernels.interreflect(M, with_vis, arrays.faces, total, arrays.albedo,
                                            order, settings.samples)
        M = M.astype(np.float32)
    rows = np.full(V - start, -1, dtype=np.int32)
    rows[g - start] = np.arange(g.size, dtype=np.int32)
    specular, exponent = _material(mesh, V)
    return GlossyTransfer(vector, M, rows, arrays.normals[g].astype(np.float32),
                          specular[g], exponent[g])


def _material(mesh, V):
    """The mesh's glossy parameters: specular (V, 3) and exponent (V,) float32."""
    specular = np.asarray(getattr(mesh, "specular", None), dtype=np.float32)
    exponent = np.asarray(getattr(mesh, "exponent", None), dtype=np.float32)
    if specular.shape != (V, 3) or exponent.shape != (V,):
        raise PrtError(f"a mesh with glossy vertices needs specular ({V}, 3) and exponent "
                       f"({V},), got {specular.shape} and {exponent.shape}")
    if not (np.all(np.isfinite(specular)) and np.all(np.isfinite(exponent))
            and specular.min() >= 0 and specular.max() <= 1 and exponent.min() >= 0):
        raise PrtError("mesh specular must be finite in [0, 1] and exponents finite >= 0")
    return specular, exponent
