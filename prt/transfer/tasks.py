"""What a Dask worker runs for the precompute (:mod:`prt.transfer.distributed` is the
client side): the task that computes a batch of chunks with the mode's estimator, the
identity a worker must share with the client (prt version, conventions, the libraries
that decide the bits), and the errors a task sends back.

Nothing here imports dask at module level: the task imports ``distributed`` when it runs
(on a worker, where it is installed).
"""

from __future__ import annotations

import dataclasses
import functools
import importlib.metadata
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

import prt
from prt.constants import N_BASE_SETS
from prt.errors import PrtError

#: Event topic of the task starts (chunk index and worker), for retries and workers seen.
TOPIC = "prt-chunk-start"


def identity() -> dict[str, Any]:
    """What decides the bits of a chunk on this process: prt's version, its conventions
    (base sets, ray-origin placement, transfer file format, face-limit weights) and the versions of the
    libraries whose arithmetic a chunk uses. Workers must match the client exactly."""
    from prt.geometry.fans import FANS_VERSION
    from prt.io.transferfile import FORMAT_VERSION
    from prt.transfer.plan import ORIGINS_VERSION

    return {"prt": prt.__version__,
            "conventions": f"sets {N_BASE_SETS}, origins {ORIGINS_VERSION}, "
                           f"format {FORMAT_VERSION}, fans {FANS_VERSION}",
            **_library_versions()}


@functools.cache
def _library_versions():
    """numpy, numba and embreex versions (read once: the metadata scan takes ms, and
    every task checks them)."""
    def version(dist):
        try:
            return importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            return "missing"

    return {name: version(name) for name in ("numpy", "numba", "embreex")}


def describe(ident: dict[str, Any]) -> str:
    """``prt 0.1.0 (sets 16, origins 2, format 3, fans 1; numpy ..., numba ..., embreex ...)``."""
    libs = ", ".join(f"{k} {ident.get(k)}" for k in ("numpy", "numba", "embreex"))
    return f"prt {ident.get('prt')} ({ident.get('conventions')}; {libs})"


class WorkerRefused(PrtError):
    """A worker runs another prt (version, conventions or libraries)."""

    def __init__(self, worker: str, theirs: dict[str, Any], ours: dict[str, Any]) -> None:
        super().__init__(worker, theirs, ours)
        self.message = (f"worker {worker} runs {describe(theirs)}, this client "
                        f"{describe(ours)}: install the same prt on every worker")

    def __str__(self) -> str:
        return self.message


class ChunkOutOfMemory(PrtError):
    """Chunk ``i`` ran out of memory (raised on the worker, named on the client)."""

    def __init__(self, i: int, worker: str, limit: int) -> None:
        super().__init__(i, worker, limit)
        self.i, self.worker, self.limit = i, worker, limit


class Results:
    """The results of one task, ``[(i, result, seconds), ...]``, as one object.

    Dask walks lists, tuples and dicts that hold arrays element by element (a header,
    frames and a ``sizeof`` per element, on the worker and again on the client); one
    opaque object is pickled in one go (protocol 5: its arrays travel out of band, not
    copied), which the profile of a worker showed is cheaper per task. Its ``sizeof``
    (what Dask counts against the worker's memory limit) is the bytes of its arrays.
    """

    __slots__ = ("items", "nbytes")

    def __init__(self, items: list[tuple[int, Any, float]]) -> None:
        self.items = items
        self.nbytes = sum(_nbytes(res) for _, res, _ in items)

    def __sizeof__(self) -> int:
        return self.nbytes + 64

    def __reduce__(self) -> tuple[Any, ...]:
        return (Results, (self.items,))


def _nbytes(res):
    if isinstance(res, np.ndarray):
        return res.nbytes
    if isinstance(res, dict):
        return sum(_nbytes(v) for v in res.values())
    if isinstance(res, list | tuple):
        return sum(_nbytes(v) for v in res)
    return 0


def run_chunks(shared: Sequence[Any], fn: Callable[..., Any], batch: Sequence[tuple[int, Sequence[Any]]],
               expect: dict[str, Any]) -> Results:
    """The task on a worker: :class:`Results` ``[(i, fn(*shared, *args), seconds)]`` for
    the chunks ``batch`` = [(i, args), ...], after checking the worker's identity.

    The start of the task is logged to the scheduler (:data:`TOPIC`: its chunks and the
    worker) before its work, so the client knows which chunks were running where, and
    counts a chunk started twice (its first worker died) as retried. One event per task,
    not per chunk: every message costs CPU in the worker, the scheduler and the client,
    on the cores the chunks need."""
    from distributed import get_worker

    worker = get_worker()
    mine = identity()
    if mine != expect:
        raise WorkerRefused(worker.address, mine, expect)
    shared = _aligned(shared)
    worker.log_event(TOPIC, {"chunks": [i for i, _ in batch], "worker": worker.address})
    out = []
    for i, args in batch:
        t0 = time.perf_counter()
        try:
            res = fn(*shared, *args)
        except MemoryError:
            raise ChunkOutOfMemory(i, worker.address,
                                   worker.memory_manager.memory_limit) from None
        out.append((i, res, time.perf_counter() - t0))
    return Results(out)


def warm_up() -> float:
    """Load, on this worker, what the first chunk of a run would otherwise wait for: the
    estimators' modules and their compiled kernels (numba's on-disk cache, per process),
    by computing shadowed and interreflected chunks of a tetrahedron (the kernels are
    the same for every mesh and size). Sent to every worker at connect, so the workers
    do it while the client is still reading the scene and planning. Returns its seconds.
    """
    from types import SimpleNamespace

    from prt.settings import TransferSettings
    from prt.transfer.estimators import ESTIMATORS
    from prt.transfer.plan import Plan, mesh_arrays

    t0 = time.perf_counter()
    p = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], dtype=np.float64)
    tetra = SimpleNamespace(positions=p, normals=p / np.sqrt(3.0),
                            faces=np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]),
                            albedo=np.full((4, 3), 0.5))
    for mode in ("shadowed", "interreflected"):
        st = TransferSettings(mode=mode, samples=16, bounces=1)
        plan = Plan.make(mesh_arrays(tetra), st)
        fn: Callable[..., Any] = ESTIMATORS[mode]
        fn(*_aligned((plan.geometry, st)), 0, 4)
    with _ALIGNED_LOCK:
        _ALIGNED.clear()
    return time.perf_counter() - t0


#: id of the shared tuple on this worker -> (that tuple, its aligned copy)
_ALIGNED: dict[int, tuple[Any, Any]] = {}
_ALIGNED_LOCK = threading.Lock()


def _aligned(shared):
    """``shared`` with every array (also inside dataclasses such as the Geometry)
    aligned and C-contiguous, made once per shared tuple and worker. Dask hands a worker
    arrays straight from its receive buffer at any byte offset; numba compiles, and runs,
    slower code for unaligned arrays (measured: a worker's chunks took ~10% longer)."""
    with _ALIGNED_LOCK:
        got = _ALIGNED.get(id(shared))
        if got is None or got[0] is not shared:
            _ALIGNED.clear()  # one precompute at a time per worker, like ray_scene
            got = _ALIGNED[id(shared)] = (shared, tuple(_align(x) for x in shared))
        return got[1]


def _align(x):
    if isinstance(x, np.ndarray):
        return np.require(x, requirements=("A", "C"))
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        changed = {}
        for f in dataclasses.fields(x):  # arrays, and dataclasses of arrays (Fans)
            a = getattr(x, f.name)
            b = _align(a)
            if b is not a:
                changed[f.name] = b
        return dataclasses.replace(x, **changed) if changed else x
    return x
