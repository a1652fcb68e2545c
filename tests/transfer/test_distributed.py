"""The Dask executor (prt.transfer.distributed): the distributed result equals the local
one byte for byte for every ray-traced mode, any worker count and completion order;
finished chunks stream into the checkpoint; the faults (a worker killed, every worker
gone, an unreachable scheduler, a worker of another prt version, a task out of memory)
end in retries or one clear error, within bounded time."""

import socket
import subprocess
import sys
import time
from types import SimpleNamespace

import numpy as np
import pytest
import trimesh
from support import interrupt_after, scene_mesh
from support.cluster import kill_worker, local_cluster, wait_for, worker_pids

import prt
from prt.errors import PrtError
from prt.geometry import mesh as meshmod
from prt.kinds import registry
from prt.settings import TransferSettings
from prt.transfer import estimators
from prt.transfer.compute import compute

distributed = pytest.importorskip("distributed")
from prt.transfer.distributed import DaskExecutor, WorkersLost  # noqa: E402

#: Every ray-traced mode (a kind added later is covered by its estimator entry).
TRACED = sorted(estimators.ESTIMATORS)


@pytest.fixture(scope="module")
def scene():
    """A sphere on a plane (283 vertices): shadows and bounce hits."""
    s = trimesh.creation.icosphere(2)
    pv, pf = meshmod.ground_plane([0, 0, 0], [4, 4], 10)
    return scene_mesh([(s.vertices + [0, 1, 0], s.faces, [0.8, 0.5, 0.2], False),
                       (pv, pf, [0.7, 0.7, 0.7], False)])


@pytest.fixture(scope="module")
def cluster():
    with local_cluster(2) as c:
        yield c


@pytest.fixture(scope="module")
def executor(cluster):
    with DaskExecutor(cluster.scheduler_address) as ex:
        # the workers load their kernels at connect; with a cold numba cache (a fresh
        # clone) one worker's warm-up can outlast a whole 15-chunk run of the other, and
        # the tests that count the workers seen need both to be ready
        for f in ex._warm:
            f.result(timeout=300)
        yield ex


def settings(mode, seed=5):
    return TransferSettings(order=3, mode=mode, samples=32, bounces=2, seed=seed)


KW = dict(chunk_rays=32 * 20)  # 15 chunks


def _delayed(fn, first_seconds):
    """``fn`` with its first chunk (lo == 0) delayed: it finishes last. Defined in a
    closure so that Dask sends it by value (workers cannot import test modules)."""
    def slow(geometry, settings, lo, hi):
        import time
        if lo == 0:
            time.sleep(first_seconds)
        return fn(geometry, settings, lo, hi)
    return slow


def _sleepy(fn, seconds):
    def slow(geometry, settings, lo, hi):
        import time
        time.sleep(seconds)
        return fn(geometry, settings, lo, hi)
    return slow


@pytest.mark.parametrize("mode", TRACED)
def test_distributed_result_equals_the_local_one(scene, executor, mode):
    st = settings(mode)
    local = compute(scene, st, threads=2, **KW)
    far = compute(scene, st, executor=executor, **KW)
    assert far.coeffs.tobytes() == local.coeffs.tobytes()
    assert far.bounces == local.bounces and far.rays == local.rays == 283 * 32
    assert len(executor.workers_seen) == 2  # both workers took chunks
    # not a constant: another seed differs
    other = compute(scene, settings(mode, seed=6), executor=executor, **KW)
    assert not np.array_equal(other.coeffs, far.coeffs)


@pytest.mark.parametrize("mode", TRACED)
def test_any_completion_order_gives_the_same_bytes(scene, executor, mode, monkeypatch):
    st = settings(mode)
    local = compute(scene, st, threads=1, **KW)
    order = []
    monkeypatch.setitem(estimators.ESTIMATORS, mode,
                        _delayed(estimators.ESTIMATORS[mode], 0.5))
    far = compute(scene, st, executor=executor, progress=order.append, **KW)
    assert far.coeffs.tobytes() == local.coeffs.tobytes()
    assert len(order) == 15


def _checks_alignment(fn):
    def check(geometry, settings, lo, hi):
        import numpy as np
        for name in ("positions", "normals", "origins", "eps", "faces", "fnormal"):
            a = getattr(geometry, name)
            assert a.flags.aligned and a.flags.c_contiguous and isinstance(a, np.ndarray), name
        return fn(geometry, settings, lo, hi)
    return check


def test_workers_see_aligned_arrays(scene, executor, monkeypatch):
    # Dask's receive buffers put arrays at any byte offset; numba runs slower code on
    # unaligned arrays, so the task realigns the mesh once per worker
    st = settings("shadowed")
    local = compute(scene, st, threads=1, **KW)
    monkeypatch.setitem(estimators.ESTIMATORS, "shadowed",
                        _checks_alignment(estimators.ESTIMATORS["shadowed"]))
    far = compute(scene, st, executor=executor, **KW)
    assert far.coeffs.tobytes() == local.coeffs.tobytes()


def _members(res):
    """Every array of a result, whatever its kind (vector or glossy)."""
    return registry.get(res.kind).to_members(res.coeffs)


@pytest.mark.parametrize("mode", TRACED)
def test_glossy_kinds_give_the_same_bytes(scene, executor, mode):
    # the sphere glossy (Phong, exponent 8), the ground diffuse: glossy chunks carry the
    # visibility coefficients (and hits) of their glossy rows through the same estimator
    V = scene.positions.shape[0]
    glossy = np.arange(V) < 162
    shiny = SimpleNamespace(**{**vars(scene), "glossy": glossy,
                               "specular": np.where(glossy[:, None], [0.3, 0.3, 0.3], 0.0),
                               "exponent": np.where(glossy, 8.0, 0.0)})
    st = settings(mode)
    local = compute(shiny, st, threads=2, **KW)
    far = compute(shiny, st, executor=executor, **KW)
    assert local.kind.startswith("glossy")
    a, b = _members(local), _members(far)
    assert sorted(a) == sorted(b)
    for k in a:
        assert a[k].dtype == b[k].dtype and a[k].tobytes() == b[k].tobytes(), k


def _worker_setup():
    import os

    import dask
    return (os.environ.get("MALLOC_TRIM_THRESHOLD_"),
            dask.config.get("distributed.worker.profile.enabled"),
            dask.config.get("distributed.scheduler.worker-saturation"))


def _listening(pid):
    import psutil
    return [c.laddr.ip for c in psutil.Process(pid).net_connections("inet")
            if c.status == psutil.CONN_LISTEN]


def test_one_worker_gives_the_same_bytes(scene):
    import os

    st = settings("interreflected")
    with DaskExecutor("local:1") as ex:
        # the workers loaded their kernels at connect (a tetrahedron's chunks of both modes)
        assert all(f.result(timeout=60) > 0 for f in ex._warm)
        # prt's local configuration reached the worker: no trim threshold added (glibc's
        # adaptive mmap threshold; a Dask nanny started earlier in this process may have
        # put Dask's into the environment, which children inherit), no profiler, tasks
        # sent at once
        trim = os.environ.get("MALLOC_TRIM_THRESHOLD_")
        assert ex.client.run(_worker_setup) == {w: (trim, False, "inf")
                                               for w in ex.client.nthreads()}
        # every server of the cluster (scheduler, HTTP, nanny, worker) on 127.0.0.1 only
        ips = _listening(os.getpid()) + [ip for pid in worker_pids(ex.client).values()
                                         for ip in _listening(pid)]
        assert ips and set(ips) == {"127.0.0.1"}
        far = compute(scene, st, executor=ex, **KW)
        assert len(ex.workers_seen) == 1
    assert far.coeffs.tobytes() == compute(scene, st, threads=2, **KW).coeffs.tobytes()


def test_a_task_result_travels_as_one_object_with_its_size():
    import pickle

    from prt.transfer.tasks import Results
    items = [(3, {"T": np.arange(12.0).reshape(3, 4), "hits": np.arange(5, dtype=np.int32)},
              0.5), (4, {"T": np.ones((2, 4))}, 0.25)]
    r = Results(items)
    assert r.nbytes == 96 + 20 + 64 and r.__sizeof__() >= r.nbytes
    back = pickle.loads(pickle.dumps(r, protocol=5))
    assert [(i, s) for i, _, s in back.items] == [(3, 0.5), (4, 0.25)]
    for (_, a, _), (_, b, _) in zip(items, back.items, strict=True):
        assert a.keys() == b.keys()
        assert all(a[k].dtype == b[k].dtype and a[k].tobytes() == b[k].tobytes() for k in a)


def test_chunks_stream_into_the_store_and_a_killed_client_resumes(scene, executor, tmp_path):
    st = settings("interreflected")
    full = compute(scene, st, threads=2, **KW)
    ck = tmp_path / "T.npz.partial"
    with pytest.raises(KeyboardInterrupt):
        compute(scene, st, executor=executor, checkpoint=ck, progress=interrupt_after(3),
                **KW)
    saved = sorted(ck.glob("chunk_*.npz"))
    assert 3 <= len(saved) < 15  # streamed as they came, not at the end
    kept = sum(np.load(f)["T"].shape[0] for f in saved)
    res = compute(scene, st, executor=executor, checkpoint=ck, resume=True, **KW)
    assert res.coeffs.tobytes() == full.coeffs.tobytes()
    assert res.rays == full.rays - kept * 32  # only the chunks in flight were lost


def test_a_worker_killed_mid_run_has_its_tasks_retried(scene, monkeypatch):
    st = settings("shadowed")
    local = compute(scene, st, threads=2, **KW)
    monkeypatch.setitem(estimators.ESTIMATORS, "shadowed",
                        _sleepy(estimators.ESTIMATORS["shadowed"], 0.25))
    with local_cluster(2) as c, DaskExecutor(c.scheduler_address) as ex:
        pids = worker_pids(ex.client)
        killed = []

        def progress(rays):
            if killed:
                return
            # a worker that has started a chunk the client has not received
            wait_for(lambda: ex.in_flight(), 10, "a chunk in flight")
            worker = next(iter(ex.in_flight().values()))
            kill_worker(pids[worker])
            killed.append(worker)

        t0 = time.monotonic()
        res = compute(scene, st, executor=ex, progress=progress, **KW)
        assert time.monotonic() - t0 < 60
        assert killed and ex.retried >= 1
        assert len(ex.workers_seen) >= 2
    assert res.coeffs.tobytes() == local.coeffs.tobytes()


def test_every_worker_gone_is_one_error_that_says_resume(scene, monkeypatch, tmp_path):
    st = settings("shadowed")
    monkeypatch.setitem(estimators.ESTIMATORS, "shadowed",
                        _sleepy(estimators.ESTIMATORS["shadowed"], 0.2))
    ck = tmp_path / "ck"
    with local_cluster(2) as c, DaskExecutor(c.scheduler_address, lost_after=2) as ex:
        pids = worker_pids(ex.client)

        def progress(rays):
            if pids:
                for nanny in c.workers.values():
                    nanny.close_gracefully()  # the nannies must not restart them
                for pid in pids.values():
                    kill_worker(pid)
                pids.clear()

        t0 = time.monotonic()
        with pytest.raises(WorkersLost) as exc:
            compute(scene, st, executor=ex, checkpoint=ck, progress=progress, **KW)
        assert time.monotonic() - t0 < 45
    msg = str(exc.value)
    assert "\n" not in msg and "every worker" in msg and "--resume" in msg
    assert len(list(ck.glob("chunk_*.npz"))) >= 1  # what finished is kept


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_an_unreachable_scheduler_fails_within_the_timeout():
    address = f"tcp://127.0.0.1:{_free_port()}"  # nothing listens there
    t0 = time.monotonic()
    with pytest.raises(PrtError) as exc:
        DaskExecutor(address, connect_timeout=2)
    assert time.monotonic() - t0 < 20  # bounded: not a hang
    msg = str(exc.value)
    assert "\n" not in msg and address in msg and "within 2 s" in msg


def test_a_scheduler_without_workers_fails_within_the_timeout():
    dd = distributed
    with dd.LocalCluster(n_workers=0, host="127.0.0.1", dashboard_address="127.0.0.1:0",
                         silence_logs=50) as c:
        with pytest.raises(PrtError, match="no Dask worker joined"):
            DaskExecutor(c.scheduler_address, connect_timeout=1)


def _set_version(version):
    def patch():
        import prt
        prt.__version__ = version
    return patch


def test_a_worker_of_another_prt_version_is_refused_naming_both(cluster, scene):
    addr = sorted(worker_pids_of(cluster))[0]
    with distributed.Client(cluster.scheduler_address, set_as_default=False) as client:
        client.run(_set_version("0.0.9"), workers=[addr])
        try:
            with pytest.raises(PrtError) as exc:  # at connect
                DaskExecutor(cluster.scheduler_address)
            msg = str(exc.value)
            assert f"worker {addr} runs prt 0.0.9" in msg
            assert f"this client prt {prt.__version__}" in msg and "\n" not in msg
        finally:
            client.run(_set_version(prt.__version__), workers=[addr])


def test_a_worker_changed_after_connect_is_refused_by_its_tasks(cluster, scene):
    with DaskExecutor(cluster.scheduler_address) as ex:
        ex.client.run(_set_version("9.9.9"))
        try:
            with pytest.raises(PrtError, match=r"runs prt 9\.9\.9 .* this client prt "):
                compute(scene, settings("shadowed"), executor=ex, **KW)
        finally:
            ex.client.run(_set_version(prt.__version__))


def worker_pids_of(cluster):
    with distributed.Client(cluster.scheduler_address, set_as_default=False) as client:
        return worker_pids(client)


def _out_of_memory(fn):
    def oom(geometry, settings, lo, hi):
        if lo == 40:
            raise MemoryError
        return fn(geometry, settings, lo, hi)
    return oom


def test_a_task_out_of_memory_names_its_chunk_and_size(scene, executor, monkeypatch):
    monkeypatch.setitem(estimators.ESTIMATORS, "shadowed",
                        _out_of_memory(estimators.ESTIMATORS["shadowed"]))
    with pytest.raises(PrtError) as exc:
        compute(scene, settings("shadowed"), executor=executor, **KW)
    msg = str(exc.value)
    assert msg.startswith("chunk 2 (vertices 40..59, 640 rays) ran out of memory on worker")
    assert "memory limit" in msg and "\n" not in msg


def _hog(fn):
    def hog(geometry, settings, lo, hi):
        import time

        import numpy as np
        if lo == 20:
            held = []
            for _ in range(200):  # up to 4 GiB, 20 MiB every 5 ms: the nanny kills first
                held.append(np.ones(20 * 2**20 // 8))
                time.sleep(0.005)
        return fn(geometry, settings, lo, hi)
    return hog


def test_a_worker_killed_by_its_memory_limit_names_the_chunk(scene, monkeypatch):
    dask = pytest.importorskip("dask")
    monkeypatch.setitem(estimators.ESTIMATORS, "shadowed",
                        _hog(estimators.ESTIMATORS["shadowed"]))
    with dask.config.set({"distributed.scheduler.allowed-failures": 0}):
        with local_cluster(1, memory_limit="700MiB") as c, \
                DaskExecutor(c.scheduler_address, lost_after=20) as ex:
            with pytest.raises(PrtError) as exc:
                compute(scene, settings("shadowed"), executor=ex, **KW)
    msg = str(exc.value)
    assert msg.startswith("chunk 1 (vertices 20..39, 640 rays) killed 1 worker")
    assert "memory limit 0.68 GiB" in msg and "out of memory" in msg


def test_prt_runs_without_dask_and_says_how_to_get_it():
    code = ("import sys; sys.modules['distributed'] = None; sys.modules['dask'] = None\n"
            "import prt.cli.precompute, prt.transfer.distributed as d\n"
            "try:\n    d.DaskExecutor('local:1')\n"
            "except Exception as e:\n    print(type(e).__name__, e)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == ("PrtError a cluster needs dask.distributed, which is not "
                                  "installed: pip install 'prt[distributed]'")
