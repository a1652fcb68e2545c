"""Chunks of the precompute as tasks of a Dask cluster (``dask.distributed``).

:class:`DaskExecutor` implements :class:`prt.transfer.executor.Executor` on a
``LocalCluster`` of N worker processes (``local:N``) or on a running scheduler
(``tcp://HOST:PORT``). Each task calls the very estimator object the local executor
calls (:data:`prt.transfer.estimators.ESTIMATORS`, pickled by reference), on the same
chunk bounds, so the result is the local one bit for bit, for every mode and kind,
whatever the number of workers or the order in which tasks finish.

* **The mesh**: the shared arguments (the :class:`prt.transfer.plan.Geometry` and the
  settings) are scattered once to every worker (``broadcast``: the scheduler copies them
  along a tree, worker to worker) and every task refers to that one copy; a worker that
  joins later fetches it from a peer. Scattering needs no file system that every worker
  sees, and a worker that dies leaves the copies of the others. Each worker builds its
  Embree scene once per mesh (:func:`prt.transfer.estimators.ray_scene`, keyed by the
  mesh hash).
* **Streaming**: results come back as tasks finish, at most a window of tasks in flight
  (4 per worker thread); the chunks of one task arrive as one batch
  (:meth:`DaskExecutor.batches`), which the caller checkpoints in one durable write.
* **Faults**: a task of a worker that dies is retried elsewhere by the scheduler (counted
  in :attr:`DaskExecutor.retried`); every worker gone for ``lost_after`` seconds raises
  :class:`WorkersLost`; an unreachable scheduler is a :class:`prt.errors.PrtError`
  after ``connect_timeout``; workers whose :func:`identity` (prt version, conventions,
  the libraries that decide the bits) differs from the client's are refused, at connect
  and again by every task (a worker may join later); a task out of memory (a
  ``MemoryError``, or a worker killed by its memory limit) names its chunk and size.

What runs on the workers (the task, the identity, the errors it sends back) is
:mod:`prt.transfer.tasks`. ``dask`` is imported only when an executor is made: prt works
without it.
"""

from __future__ import annotations

import contextlib
import logging
import queue
import threading
import time
import uuid
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import CancelledError
from typing import Any

from prt.errors import PrtError
from prt.settings import TransferSettings, check_cluster, positive_float
from prt.transfer.executor import Executor
from prt.transfer.tasks import (
    TOPIC,
    ChunkOutOfMemory,
    WorkerRefused,
    identity,
    run_chunks,
    warm_up,
)

log = logging.getLogger("prt")

#: Seconds to reach a scheduler before giving up (a typo'd host fails this fast).
CONNECT_TIMEOUT = 10.0

#: Seconds a cluster may have no worker at all before the run stops (a restarting
#: worker of a nanny is back in 2-5 s; a cluster whose workers are all gone is not).
LOST_AFTER = 30.0

#: Tasks in flight per worker thread: enough to cover the round trip of a result
#: (the scheduler hands a worker its next task before the client has seen the last),
#: few enough that finished results do not pile up on the workers.
WINDOW_PER_THREAD = 4

#: Seconds of work one task aims at (several chunks when chunks are short). Each task
#: costs the client, the scheduler and the worker a few ms of CPU on the cores the chunks
#: need: on 2 cores (bunny scene, 1024 rays, warm `local:2` against 2 threads, 4 rounds)
#: 0.25 s tasks with the guided end below ran 0.74-0.75 (shadowed) and 0.87
#: (interreflected) of the threaded rate, against 0.66-0.67 and 0.81 with 0.1 s tasks
#: ending at a quarter of what is left per thread (twice as many tasks); 0.5 s ran the
#: same as 0.25 s, 2 s worse (too few tasks to balance the end).
TASK_SECONDS = 0.25

#: Most chunks in one task.
MAX_BATCH = 64

#: Times a task is sent when its result or the mesh keeps vanishing with its workers.
MAX_ATTEMPTS = 4


#: Dask configuration of the ``local:N`` clusters prt starts. Tasks go to the workers
#: as soon as they are submitted (prt's window bounds them): a worker never waits on a
#: scheduler round trip between tasks. And no diagnostics that cost CPU on the cores the
#: chunks need, for a dashboard nobody can see (it is off): the workers' statistical
#: profiler (a thread sampling every 10 ms), the 20 ms event-loop tick and the 0.5 s
#: system monitor of every worker and the scheduler (measured on an idle local:2: 10%
#: of a core together, 4% without them).
LOCAL_CONFIG = {"distributed.scheduler.worker-saturation": "inf",
                "distributed.worker.profile.enabled": False,
                "distributed.admin.tick.interval": "1s",
                "distributed.admin.system-monitor.interval": "5s",
                # Dask sets glibc's trim threshold in its workers to return memory to the
                # OS sooner; setting it turns off glibc's adaptive mmap threshold, so every
                # large temporary array of a chunk is a fresh mmap and page faults
                "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None}


#: The scheduler's HTTP server of a ``local:N`` cluster: on 127.0.0.1 (Dask binds
#: 0.0.0.0 for a port given alone), a free port, and no dashboard behind it.
LOCAL_HTTP = {"dashboard_address": "127.0.0.1:0", "scheduler_kwargs": {"dashboard": False}}


class WorkersLost(PrtError):
    """Every worker of the cluster is gone: the run cannot go on (resume it later)."""


def _distributed():
    try:
        import distributed
    except ImportError:
        raise PrtError("a cluster needs dask.distributed, which is not installed: "
                       "pip install 'prt[distributed]'") from None
    return distributed


def _size(n):
    return "no limit" if not n else f"{n / 2**30:.2f} GiB"


class DaskExecutor(Executor):
    """Tasks on a Dask cluster: ``local:N`` or ``tcp://HOST:PORT`` (:func:`check_cluster`).

    ``local:N`` starts a ``LocalCluster`` of N single-threaded worker processes on
    127.0.0.1 (its HTTP endpoint on a free port of 127.0.0.1, no dashboard), owned and
    closed by this executor; an address connects to
    a running scheduler. Use it as a context manager (or call :meth:`close`).

    Parameters
    ----------
    cluster : str, ``local:N`` or a scheduler address
    connect_timeout : float, seconds to reach the scheduler (and, when it has no worker
        yet, for a first worker to join)
    lost_after : float, seconds without any worker before :class:`WorkersLost`

    Attributes
    ----------
    workers_seen : set of str, addresses of the workers that started a task
    retried : int, chunks started again after their worker died, summed over runs
    """

    def __init__(self, cluster: str, *, connect_timeout: float = CONNECT_TIMEOUT,
                 lost_after: float = LOST_AFTER) -> None:
        self.spec = check_cluster(cluster)
        self.connect_timeout = positive_float(connect_timeout, "connect_timeout")
        self.lost_after = positive_float(lost_after, "lost_after")
        dd = _distributed()
        self.workers_seen: set[str] = set()
        self.retried = 0
        self._where: dict[int, str] = {}  # chunk -> worker of its latest start (this run)
        self._starts: dict[int, int] = {}  # chunk -> starts (this run)
        self._lock = threading.Lock()
        self._idle_since: float | None = None  # since when the cluster has had no worker
        self._cluster = None
        self._warm: list[Any] = []  # the workers' warm-up tasks (kept until they are done)
        address = self.spec
        if self.spec.startswith("local:"):
            import dask

            with dask.config.set(LOCAL_CONFIG):
                self._cluster = dd.LocalCluster(
                    n_workers=int(self.spec[6:]), threads_per_worker=1, processes=True,
                    host="127.0.0.1", silence_logs=logging.ERROR, **LOCAL_HTTP)
            address = self._cluster.scheduler_address
        self.address = address
        try:
            # results of a local cluster come straight from the workers, not through the
            # scheduler (one hop through loopback, not two); on a remote cluster Dask's
            # own setting decides (distributed.client.direct-to-workers)
            self.client = dd.Client(address, timeout=self.connect_timeout,
                                    set_as_default=False,
                                    direct_to_workers=True if self._cluster else None)
        except (OSError, TimeoutError) as exc:
            self._close_cluster()
            raise PrtError(f"cannot reach the Dask scheduler at {address} within "
                           f"{self.connect_timeout:g} s ({type(exc).__name__}): is "
                           f"'dask scheduler' running there, and the port open?") from None
        try:
            self._check_workers()
        except BaseException:
            self.close()
            raise
        # every worker loads its kernels now, while the client reads the scene and plans
        # (not in the first chunk, with the whole run waiting on it); nothing waits here
        self._warm = [self.client.submit(warm_up, key=f"prt-warm-{uuid.uuid4().hex[:12]}",
                                         workers=[w], allow_other_workers=False, pure=False)
                      for w in self.client.nthreads()]

    # ------------------------------------------------------------------ connection

    def _check_workers(self):
        """Wait for a first worker, then refuse the cluster if any worker differs."""
        try:
            self.client.wait_for_workers(1, timeout=self.connect_timeout)
        except TimeoutError:
            raise PrtError(f"no Dask worker joined the scheduler at {self.address} within "
                           f"{self.connect_timeout:g} s: start workers with "
                           f"'dask worker {self.address}'") from None
        ours = identity()
        for worker, theirs in sorted(self.client.run(identity).items()):
            if theirs != ours:
                raise WorkerRefused(worker, theirs, ours)

    def worker_threads(self) -> int:
        """Worker threads of the cluster now."""
        return sum(self.client.nthreads().values())

    def close(self) -> None:
        """Disconnect (and stop the ``local:N`` cluster this executor started)."""
        self._warm = []
        with contextlib.suppress(Exception):
            self.client.close()
        self._close_cluster()

    def _close_cluster(self):
        if self._cluster is not None:
            with contextlib.suppress(Exception):
                self._cluster.close()
            self._cluster = None

    def __enter__(self) -> DaskExecutor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ running

    def _started(self, event):
        """Topic handler (client event loop): one task start on a worker."""
        msg = event[1]
        with self._lock:
            for i in msg["chunks"]:
                self._starts[i] = self._starts.get(i, 0) + 1
                if self._starts[i] > 1:
                    self.retried += 1
                self._where[i] = msg["worker"]
            self.workers_seen.add(msg["worker"])

    def in_flight(self) -> dict[int, str]:
        """``{chunk: worker}`` of the tasks started in this run and not yet returned."""
        with self._lock:
            return dict(self._where)

    def batches(self, fn: Callable[..., Any], shared: Sequence[Any],
                tasks: Sequence[Sequence[Any]]) -> Iterator[list[tuple[int, Any]]]:
        """The chunks of each finished task as one list (checkpointed together)."""
        client = self.client
        expect = identity()
        scatter = lambda: client.scatter([tuple(shared)], broadcast=True, hash=False)[0]  # noqa: E731
        box = [scatter()]  # the shared arguments on the cluster (scattered again if lost)
        with self._lock:
            self._where.clear()
            self._starts.clear()
        client.subscribe_topic(TOPIC, self._started)
        done: queue.Queue[Any] = queue.Queue()
        pending = {}  # key -> (chunks, future)
        attempts: dict[int, int] = {}
        todo = list(range(len(tasks)))[::-1]  # a stack: chunks in plan order
        token = uuid.uuid4().hex[:12]  # keys unique per run: never a stale result
        pace = _Pace()

        def submit(chunks):
            n = max(attempts.get(i, -1) + 1 for i in chunks)
            attempts.update(dict.fromkeys(chunks, n))
            fut = client.submit(run_chunks, box[0], fn,
                                [(i, tuple(tasks[i])) for i in chunks], expect,
                                key=f"prt-chunks-{token}-{chunks[0]}-{len(chunks)}-{n}")
            pending[fut.key] = (chunks, fut)
            fut.add_done_callback(done.put)

        def refill(threads):
            while todo and len(pending) < WINDOW_PER_THREAD * max(1, threads):
                k = pace.batch(len(todo), threads)
                submit([todo.pop() for _ in range(min(k, len(todo)))])

        threads = self.worker_threads()
        try:
            refill(threads)
            while pending:
                try:
                    fut = done.get(timeout=1.0)
                except queue.Empty:
                    threads = self._await_workers(sum(len(c) for c, _ in pending.values()))
                    refill(threads)
                    continue
                chunks, _ = pending.pop(fut.key)
                try:
                    if fut.status == "error":
                        raise self._failed(fut, chunks, tasks, shared)
                    results = fut.result().items
                except CancelledError:
                    # its result or the mesh went with every worker that held them: once
                    # workers are back, send the mesh again if it is lost and redo the task
                    unfinished = sum(len(c) for c, _ in pending.values()) + len(chunks)
                    threads = self._await_workers(unfinished, wait=True)
                    if attempts[chunks[0]] >= MAX_ATTEMPTS:
                        raise self._lost(unfinished) from None
                    if box[0].status != "finished":
                        box[0] = scatter()
                    submit(chunks)
                    continue
                fut.release()
                with self._lock:
                    for i in chunks:
                        self._where.pop(i, None)
                for _, _, seconds in results:
                    pace.observe(seconds)
                refill(threads)
                yield [(i, result) for i, result, _ in results]
        finally:
            for _, f in pending.values():
                f.cancel()
            with contextlib.suppress(Exception):
                client.unsubscribe_topic(TOPIC)
            box[0].release()

    def _await_workers(self, unfinished, wait=False):
        """Worker threads of the cluster; with none, wait (``wait``, or when the last
        call also saw none) up to ``lost_after`` seconds for one, then
        :class:`WorkersLost`."""
        n = self.worker_threads()
        if n:
            self._idle_since = None
            return n
        if self._idle_since is None:
            self._idle_since = time.monotonic()
        while time.monotonic() - self._idle_since <= self.lost_after:
            if not wait:
                return 0
            time.sleep(0.2)
            n = self.worker_threads()
            if n:
                self._idle_since = None
                return n
        raise self._lost(unfinished)

    # ------------------------------------------------------------------ errors

    def _lost(self, unfinished):
        return WorkersLost(f"every worker of the Dask cluster at {self.address} is gone "
                           f"({unfinished} chunks were in flight); finished chunks are "
                           f"kept: run again with --resume to continue")

    def _failed(self, fut, chunks, tasks, shared):
        """The error of a task that raised, naming its chunk."""
        dd = _distributed()
        exc = fut.exception()
        i = chunks[0]
        what = _chunk_text(i, tasks[i], shared)
        if isinstance(exc, ChunkOutOfMemory):
            what = _chunk_text(exc.i, tasks[exc.i], shared)
            return PrtError(f"{what} ran out of memory on worker {exc.worker} (memory "
                            f"limit {_size(exc.limit)}): give the workers more memory")
        if isinstance(exc, dd.scheduler.KilledWorker):
            ws = exc.last_worker
            limit = getattr(ws, "memory_limit", 0)
            # the scheduler blames every task assigned to the dead worker; name the one
            # that was running there (its start event), when there is one
            with self._lock:
                there = [j for j, w in self._where.items() if w == getattr(ws, "address", ws)]
            if len(there) == 1:
                what = _chunk_text(there[0], tasks[there[0]], shared)
            elif there:  # the chunks of the task that was running (one start event)
                what = "one of " + _chunks_text(sorted(there), tasks, shared)
            n = exc.allowed_failures + 1
            return PrtError(f"{what} killed {n} worker{'s' * (n > 1)} in turn (last "
                            f"{getattr(ws, 'address', ws)}, memory limit {_size(limit)}): "
                            f"out of memory? give the workers more memory")
        if isinstance(exc, PrtError):
            return exc
        return PrtError(f"{what} failed on the cluster: {type(exc).__name__}: {exc}")


class _Pace:
    """How many chunks one task carries: enough that a task lasts about
    :data:`TASK_SECONDS` (the scheduler's and the client's cost per task, a few ms,
    stays a small fraction), never more than half of what is left per worker thread
    (guided: the tasks shrink toward the end, which then balances). The chunks
    themselves (the plan, the checkpoint) do not change, only how many travel together,
    so the result cannot depend on it."""

    def __init__(self):
        self.total = 0.0
        self.count = 0

    def observe(self, seconds):
        self.total += seconds
        self.count += 1

    def batch(self, left, threads):
        if not self.count:
            return 1  # measure a chunk first
        per = self.total / self.count
        k = max(1, round(TASK_SECONDS / max(per, 1e-6)))
        return max(1, min(k, MAX_BATCH, left // (2 * max(1, threads))))


def _chunk_text(i, args, shared):
    """``chunk 3 (vertices 384..511, 131072 rays)``: a chunk and its size."""
    text = f"chunk {i}"
    st = next((s for s in shared if isinstance(s, TransferSettings)), None)
    if len(args) == 2 and all(isinstance(a, int) for a in args):
        lo, hi = args
        rays = f", {(hi - lo) * st.samples} rays" if st is not None else ""
        text += f" (vertices {lo}..{hi - 1}{rays})"
    return text


def _chunks_text(chunks, tasks, shared):
    """``chunks 3..11 (vertices 384..1535)``: several chunks of one task."""
    lo, hi = tasks[chunks[0]], tasks[chunks[-1]]
    text = f"chunks {chunks[0]}..{chunks[-1]}"
    if len(lo) == 2 and len(hi) == 2 and all(isinstance(a, int) for a in (*lo, *hi)):
        text += f" (vertices {lo[0]}..{hi[1] - 1})"
    return text
