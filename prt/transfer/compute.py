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

import time
from dataclasses import dataclass

import numpy as np

from prt.errors import ParamError
from prt.settings import TransferSettings
from prt.transfer import bounce as bouncer
from prt.transfer.estimators import ESTIMATORS, RESULT_KEYS
from prt.transfer.executor import ThreadExecutor
from prt.transfer.plan import Plan, mesh_arrays
from prt.transfer.sampler import unshadowed
from prt.transfer.store import ChunkStore


@dataclass
class TransferResult:
    """Output of :func:`compute`.

    Attributes
    ----------
    coeffs : (V, C) float32 (kind ``scalar``: unshadowed, shadowed) or (V, C, 3) float32
        (kind ``channel``: interreflected, per linear RGB channel); C = order**2, ordered
        l*(l+1)+m
    settings : prt.settings.TransferSettings, what was computed
    bounces : int, bounces actually applied (0 for the direct modes)
    rays : int, rays cast by this call (0 for unshadowed; a resumed run counts only
        the chunks it computed)
    seconds : float, wall time of the ray casting, projection and bounces
    """

    coeffs: np.ndarray
    settings: TransferSettings
    bounces: int
    rays: int
    seconds: float

    @property
    def kind(self):
        """The transfer kind of ``coeffs`` (:mod:`prt.kinds`)."""
        return self.settings.kind


def compute(mesh, settings=None, *, executor=None, threads=None, checkpoint=None,
            resume=False, progress=None, chunk_rays=None, finish=None):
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

    Returns
    -------
    TransferResult
    """
    settings = TransferSettings() if settings is None else settings
    arrays = mesh_arrays(mesh)
    t0 = time.perf_counter()
    if settings.mode == "unshadowed":
        T = unshadowed(arrays.normals, settings.order).astype(np.float32)
        result = TransferResult(T, settings, 0, 0, time.perf_counter() - t0)
        if finish is not None:
            finish(result)
        return result
    if executor is not None and threads is not None:
        raise ParamError("threads", "and executor exclude each other: the executor has its own")
    executor = ThreadExecutor(threads) if executor is None else executor
    plan = Plan.make(arrays, settings, chunk_rays)
    store = None if checkpoint is None else ChunkStore(checkpoint, plan.key, resume)

    t0 = time.perf_counter()
    V, C = arrays.positions.shape[0], settings.order ** 2
    T0 = np.empty((V, C))
    rows = [None] * len(plan.bounds)
    keys = RESULT_KEYS[settings.mode]
    todo = []
    for i, (lo, hi) in enumerate(plan.bounds):
        got = None if store is None else store.load(i, lo, hi, keys, V, C)
        if got is None:
            todo.append(i)  # missing, damaged or another job's: compute it
            continue
        _collect(i, got, plan, T0, rows)
        if progress is not None:
            progress(plan.rays(i))
    for i, res in executor.run(ESTIMATORS[settings.mode], (plan.geometry, settings),
                               [plan.bounds[i] for i in todo]):
        i = todo[i]
        if store is not None:
            store.save(i, *plan.bounds[i], res)
        _collect(i, res, plan, T0, rows)
        if progress is not None:
            progress(plan.rays(i))

    if settings.mode == "interreflected":
        indptr, indices, data = bouncer.assemble(rows, plan.bounds)
        coeffs, applied = bouncer.bounce(T0, arrays.albedo, indptr, indices, data,
                                         settings.bounces, settings.tolerance)
    else:
        coeffs, applied = T0.astype(np.float32), 0
    seconds = time.perf_counter() - t0
    result = TransferResult(coeffs, settings, applied, sum(plan.rays(i) for i in todo),
                            seconds)
    if finish is not None:
        finish(result)
    if store is not None:
        store.clear()
    return result


def _collect(i, res, plan, T0, rows):
    lo, hi = plan.bounds[i]
    T0[lo:hi] = res["T"]
    if "indptr" in res:
        rows[i] = (res["indptr"], res["indices"], res["data"])
