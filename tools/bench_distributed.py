"""The ``distributed`` stage of tools/bench.py (issue 16): the bunny precompute on Dask
against local threads, and the cost model of a large cluster from measured figures.

1. Rays/s of the bunny scene (scenes/bunny.toml, shadowed and interreflected, 1024 rays
   per vertex, the scene's tolerance) with local threads (1 and 2), ``local:1``,
   ``local:2`` and one worker process with 2 threads, timed in turn in every round. Warm:
   the wall time of ``compute`` (plan, mesh scatter, chunks, results, bounces) on
   clusters already started and used once (start-up and first run are reported apart),
   with the CPU seconds of every process. Cold: ``prt precompute`` run from a fresh
   process to the written file, ``--threads N`` against ``--cluster local:N``. Ratios are
   the median over rounds of the per-round ratio (local time / distributed time), with
   their range. Every warm run's bytes are checked equal.
2. The cost model: seconds per task of the client and scheduler (no-op tasks, windowed
   as a run is), bytes per task (task message and chunk result), the serial parts
   (plan, mesh scatter, checkpoint write per chunk, bounce phase, final write; the
   bounce phase also at scale, on a mesh whose buffers leave the caches), and the
   predicted speed-up for 10, 100 and 1000 workers on a million-vertex scene.
3. The check: many small workers (more processes than cores) running tasks that sleep a
   fixed time (artificial latency, no CPU), measured against the model's prediction.
"""

import os
import pickle
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

#: Assumed network of a cluster for the prediction (not measurable here): 10 Gbit/s.
BANDWIDTH = 1.25e9


def _noop():
    def noop(geometry, settings, lo, hi):  # a closure: Dask sends it by value
        return {"T": np.zeros((1, 1))}
    return noop


def _sleeper(seconds):
    def sleep(geometry, settings, lo, hi):
        import time
        time.sleep(seconds)
        return {"T": np.zeros((1, 1))}
    return sleep


def _wall(fn):
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def _run_all(ex, fn, shared, tasks):
    return sum(1 for _ in ex.run(fn, shared, tasks))


def _nbytes(obj):
    return len(pickle.dumps(obj, protocol=5))


def _cpu(ex):
    """CPU seconds so far of this process (client, in-process scheduler, nannies) and,
    for a cluster, of its worker processes."""
    import resource

    r = resource.getrusage(resource.RUSAGE_SELF)
    own = r.ru_utime + r.ru_stime
    if not hasattr(ex, "client"):
        return own, 0.0
    return own, sum(t[0] + t[1] for t in ex.client.run(os.times).values())


def _one_by_two():
    """A cluster of ONE worker process with 2 threads (the shape docs/DISTRIBUTED.md
    recommends for a real machine: one process, a thread per core), prt's local
    configuration, results straight from the worker."""
    import logging

    import dask
    import distributed

    from prt.transfer.distributed import LOCAL_CONFIG, LOCAL_HTTP, DaskExecutor

    with dask.config.set(LOCAL_CONFIG):
        cluster = distributed.LocalCluster(
            n_workers=1, threads_per_worker=2, processes=True, host="127.0.0.1",
            silence_logs=logging.ERROR, **LOCAL_HTTP)
    with dask.config.set({"distributed.client.direct-to-workers": True}):
        ex = DaskExecutor(cluster.scheduler_address)
    ex.owned = cluster
    return ex


def _cold(rep, name, samples, mode, rounds):
    """What a user waits for: ``prt precompute`` from a fresh process to the written
    file (imports, scene, plan, cluster start, workers' imports and numba cache load,
    Embree scenes, the chunks, checkpoint writes, the final write)."""
    import subprocess
    import sys

    times = {"--threads 2": [], "--cluster local:2": [], "--threads 1": [],
             "--cluster local:1": []}
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(rounds):
            for opt in times:
                cmd = [sys.executable, "-m", "prt", "precompute", "-q",
                       str(ROOT / "scenes" / "bunny.toml"), "-o", f"{tmp}/t.npz",
                       "--mode", mode, "--samples", str(samples), *opt.split()]
                t0 = time.perf_counter()
                subprocess.run(cmd, check=True, capture_output=True)
                times[opt].append(time.perf_counter() - t0)
                os.unlink(f"{tmp}/t.npz")
    for dist, base in (("--cluster local:2", "--threads 2"), ("--cluster local:1", "--threads 1")):
        pr = [b / d for b, d in zip(times[base], times[dist], strict=True)]
        rep.add("distributed", f"cold {mode} prt precompute {dist} vs {base} ({name})",
                statistics.median(times[dist]), "s", statistics.median(times[base]),
                f"{base}, same rounds", higher_is_better=False,
                pair_ratio=statistics.median(pr), pair_ratios=pr,
                runs_s=[round(t, 3) for t in times[dist]],
                base_runs_s=[round(t, 3) for t in times[base]])


def run(rep, quick, repeat):
    import logging

    from prt.io import scene as scenemod
    from prt.transfer.compute import compute
    from prt.transfer.distributed import DaskExecutor
    from prt.transfer.executor import ThreadExecutor
    from prt.transfer.plan import Plan, mesh_arrays

    logging.getLogger("distributed").setLevel(logging.WARNING)  # the scheduler runs here
    sc = scenemod.load(ROOT / "scenes" / "bunny.toml")
    mesh = sc.build()
    V = mesh.positions.shape[0]
    samples = 128 if quick else 1024
    rounds = max(3, repeat)
    print(f"  starting local:1, local:2 and 1x2 ({os.cpu_count()} cores)", flush=True)
    execs = {"threads=1": ThreadExecutor(1), "threads=2": ThreadExecutor(2)}
    for spec in ("local:1", "local:2"):
        t, execs[spec] = _wall(lambda s=spec: DaskExecutor(s))
        rep.add("distributed", f"{spec} start-up (LocalCluster, connect, version check)",
                t, "s", higher_is_better=False)
    execs["1x2"] = _one_by_two()
    name = f"bunny scene, V={V}, {samples} rays/vertex"
    model = {}
    try:
        for mode in ("shadowed", "interreflected"):
            st = sc.transfer.override(mode=mode, samples=samples)
            rays = V * samples
            ref = None
            for key, ex in execs.items():  # warm-up: imports, numba cache, Embree scene
                first, res = _wall(lambda e=ex, s=st: compute(mesh, s, executor=e))
                ref = res.coeffs.tobytes() if ref is None else ref
                assert res.coeffs.tobytes() == ref, f"{key} differs"
                if key.startswith("local"):
                    rep.add("distributed", f"{mode} {key} first run ({name})", first, "s",
                            higher_is_better=False)
            times = {k: [] for k in execs}
            cpu = {k: [] for k in execs}
            for _ in range(rounds):
                for key, ex in execs.items():
                    c0 = _cpu(ex)
                    t, res = _wall(lambda e=ex, s=st: compute(mesh, s, executor=e))
                    c1 = _cpu(ex)
                    assert res.coeffs.tobytes() == ref, f"{key} differs"
                    times[key].append(t)
                    cpu[key].append((c1[0] - c0[0], c1[1] - c0[1]))
            for dist, base in (("local:2", "threads=2"), ("local:1", "threads=1"),
                               ("1x2", "threads=2"), ("local:2", "local:1")):
                pr = [b / d for b, d in zip(times[base], times[dist], strict=True)]
                cr = [sum(b) / sum(d) for b, d in zip(cpu[base], cpu[dist], strict=True)]
                rep.add("distributed", f"{mode} {dist} vs {base}, warm ({name})",
                        rays / statistics.median(times[dist]), "rays/s",
                        rays / statistics.median(times[base]), f"{base}, same rounds",
                        statistics.median(times[dist]), None, times[dist],
                        pair_ratio=statistics.median(pr), pair_ratios=pr,
                        cpu_ratio=round(statistics.median(cr), 3),
                        cpu_client_s=round(statistics.median(c[0] for c in cpu[dist]), 3),
                        cpu_workers_s=round(statistics.median(c[1] for c in cpu[dist]), 3))
            model[mode] = {"rate_1": rays / statistics.median(times["local:1"]),
                           "chunks": len(Plan.make(mesh_arrays(mesh), st).bounds)}
            _cold(rep, name, samples, mode, max(3, repeat // 2))
        model.update(_serial_parts(rep, mesh, sc, st, res, execs["local:2"]))
        model.update(_per_task(rep, execs["local:2"], mesh, st, quick))
        if not quick:
            model.update(_bounce_at_scale(rep, model))
    finally:
        for key in ("local:1", "local:2", "1x2"):
            execs[key].close()
        execs["1x2"].owned.close()
    _predict(rep, model, V, samples)
    if not quick:
        _check(rep, model, mesh, st)


def _serial_parts(rep, mesh, sc, st, result, ex):
    """The client's serial work: plan, mesh scatter, a chunk's checkpoint write, the
    bounce phase and the final write, each with the size it scales with."""
    from prt.io import transferfile
    from prt.transfer import bounce as bouncer
    from prt.transfer.estimators import interreflected_chunk
    from prt.transfer.plan import Plan, mesh_arrays
    from prt.transfer.store import ChunkStore

    V = mesh.positions.shape[0]
    t_plan, plan = _wall(lambda: Plan.make(mesh_arrays(mesh), st))
    geo = plan.geometry
    geo_bytes = sum(getattr(geo, f).nbytes for f in ("positions", "normals", "origins", "eps",
                                                     "faces", "traced_faces", "fnormal",
                                                     "face_twin"))
    scat = []
    for _ in range(3):
        t, fut = _wall(lambda: ex.client.scatter([(geo, st)], broadcast=True, hash=False)[0])
        scat.append(t)
        fut.release()
    rep.add("distributed", f"plan (mesh hash, ray origins), V={V}", t_plan, "s",
            higher_is_better=False)
    rep.add("distributed", f"mesh scatter to 2 workers ({geo_bytes / 2**20:.1f} MiB)",
            statistics.median(scat), "s", higher_is_better=False, bytes=geo_bytes)
    rows, T0 = [], np.empty((V, st.order ** 2))
    results = []
    for lo, hi in plan.bounds:
        r = interreflected_chunk(geo, st, lo, hi)
        T0[lo:hi] = r["T"]
        rows.append((r["indptr"], r["indices"], r["data"]))
        results.append(r)
    res_bytes = statistics.mean(_nbytes(r) for r in results)
    with tempfile.TemporaryDirectory() as tmp:
        store = ChunkStore(Path(tmp) / "ck", plan.key, False)
        t_save, t_group = [], []
        for i, r in enumerate(results[:32]):
            lo, hi = plan.bounds[i]
            t_save.append(_wall(lambda r=r, i=i, lo=lo, hi=hi: store.save(i, lo, hi, r))[0])
        # the chunks of one cluster task arrive together and are saved in one step
        group = [(i, *plan.bounds[i], results[i]) for i in range(min(8, len(results)))]
        for _ in range(4):
            t_group.append(_wall(lambda: store.save_many(group))[0] / len(group))
        # the bounce phase as compute runs it (along a Morton curve of the positions),
        # paired with the same bounces in vertex order (the order before that change)
        arrays = mesh_arrays(mesh)
        order = bouncer.locality_order(arrays.positions)
        plain = bouncer.assemble(rows, plan.bounds)
        operator = bouncer.assemble(rows, plan.bounds, order)
        nnz = operator[1].shape[0]
        pairs = []
        for _ in range(3):
            t_plain, (want, _) = _wall(lambda: bouncer.bounce(
                T0, arrays.albedo, *plain, st.bounces, st.tolerance))
            t_bounce, (got, applied) = _wall(lambda: bouncer.bounce(
                T0, arrays.albedo, *operator, st.bounces, st.tolerance, order))
            assert got.tobytes() == want.tobytes()
            pairs.append((t_plain, t_bounce))
        t_plain, t_bounce = (statistics.median(p) for p in zip(*pairs, strict=True))
        bounce_ratios = [a / b for a, b in pairs]
        data = transferfile.TransferData.from_result(mesh, result, sc.hash)
        t_write = statistics.median(
            _wall(lambda: transferfile.save(Path(tmp) / "t.npz", data))[0] for _ in range(3))
    rep.add("distributed", "checkpoint write per interreflected chunk, alone "
            f"({res_bytes / 2**20:.2f} MiB)", statistics.median(t_save), "s",
            higher_is_better=False, bytes=res_bytes)
    rep.add("distributed", f"checkpoint write per interreflected chunk, {len(group)} "
            "written together (one cluster task)", statistics.median(t_group), "s",
            statistics.median(t_save), "alone, same run", higher_is_better=False)
    rep.add("distributed", f"bounce phase, {applied} bounces, nnz={nnz}", t_bounce, "s",
            t_plain, "the same bounces in vertex order (paired, same bits)",
            higher_is_better=False, nnz=nnz, pair_ratio=statistics.median(bounce_ratios),
            pair_ratios=bounce_ratios)
    rep.add("distributed", f"final write of the transfer file, V={V}", t_write, "s",
            higher_is_better=False)
    return {"V": V, "t_plan_v": t_plan / V, "geo_bytes_v": geo_bytes / V,
            "t_scatter_byte": statistics.median(scat) / geo_bytes,
            "res_bytes_ray": res_bytes / plan.rays(0), "t_save_byte":
            statistics.median(t_group) / res_bytes, "t_bounce_nnz": t_bounce / nnz,
            "nnz_ray": nnz / (V * st.samples), "t_write_v": t_write / V, "bounces": applied}


def _per_task(rep, ex, mesh, st, quick):
    """Seconds of client + scheduler per task (no-op tasks through DaskExecutor.run, as a
    precompute sends them), against the thread pool's, and the bytes of a task message."""
    from prt.transfer.estimators import ESTIMATORS
    from prt.transfer.executor import ThreadExecutor
    from prt.transfer.plan import Plan, mesh_arrays
    from prt.transfer.tasks import identity, run_chunks

    plan = Plan.make(mesh_arrays(mesh), st)
    n = 200 if quick else 1000
    tasks = [(0, 1)] * n
    shared = (plan.geometry, st)
    fn = _noop()
    _run_all(ex, fn, shared, tasks[:50])
    dask_t = [_wall(lambda: _run_all(ex, fn, shared, tasks))[0] for _ in range(3)]
    # the scheduler's own cost: the same no-op tasks submitted at once, no window
    client = ex.client
    raw_t = []
    for _ in range(3):
        t0 = time.perf_counter()
        futs = client.map(fn, [None] * n, [None] * n, [0] * n, [1] * n, pure=False)
        client.gather(futs)
        raw_t.append(time.perf_counter() - t0)
        del futs
    thr = ThreadExecutor(2)
    thr_t = [_wall(lambda: _run_all(thr, fn, shared, tasks))[0] for _ in range(3)]
    per = statistics.median(dask_t) / n
    raw = statistics.median(raw_t) / n
    # the message of a real task: the function, the estimator (by reference), its chunk,
    # the identity, plus ~200 bytes of key and scheduler metadata
    msg = _nbytes((run_chunks, ESTIMATORS["interreflected"], [(0, (0, 128))], identity())) + 200
    rep.add("distributed", f"scheduler per task (client.map of n={n} no-op tasks, local:2)",
            raw * 1e6, "us", higher_is_better=False, runs_s=[round(t, 3) for t in raw_t])
    rep.add("distributed", f"DaskExecutor per task (n={n} no-op tasks, local:2)",
            per * 1e6, "us", raw * 1e6, "client.map, same run", higher_is_better=False,
            task_message_bytes=msg, runs_s=[round(t, 3) for t in dask_t])
    rep.add("distributed", f"ThreadExecutor(2) per task (n={n} no-op tasks)",
            statistics.median(thr_t) / n * 1e6, "us", higher_is_better=False)
    return {"t_task": raw, "t_chunk_noop": per, "task_bytes": msg}


#: The mesh of the bounce phase at scale (shared/data: the benchmark skips it without).
ARMADILLO = ROOT.parent / "shared" / "data" / "meshes" / "armadillo.obj"


def _bounce_at_scale(rep, m):
    """The bounce phase's cost per nonzero and bounce on a mesh whose bounce buffers do
    not fit in the caches (the armadillo subdivided twice: ~692k vertices, 64 rays,
    10 bounces, 207 MB per float32 buffer at order 5), for the prediction: the bunny
    scene's 5 MB stay in the caches, and a million-vertex scene's do not (at ~173k
    vertices, once subdivided, it measured half the cost per nonzero of this). Returns
    ``{"t_bounce_nnz_bounce": s}`` (empty without the mesh)."""
    if not ARMADILLO.is_file():
        print(f"  distributed bounce phase at scale left out: no {ARMADILLO}", flush=True)
        return {}
    from types import SimpleNamespace

    import trimesh

    from prt.geometry import mesh as prt_mesh
    from prt.geometry import normals
    from prt.settings import TransferSettings
    from prt.transfer import bounce as bouncer
    from prt.transfer.compute import compute

    v, f = prt_mesh.load_mesh(ARMADILLO)
    v, f, _ = prt_mesh.clean(v, f)
    for _ in range(2):
        v, f = trimesh.remesh.subdivide(v, f)
    big = SimpleNamespace(positions=v, normals=normals.vertex_normals(v, f), faces=f,
                          albedo=np.full(v.shape, 0.8), double_sided=np.zeros(len(f), bool))
    got = {}
    real = bouncer.bounce

    def timed(*args, **kw):
        t0 = time.perf_counter()
        out = real(*args, **kw)
        got.update(seconds=time.perf_counter() - t0, nnz=args[3].shape[0], bounces=out[1])
        return out

    bouncer.bounce = timed
    try:
        compute(big, TransferSettings(order=5, mode="interreflected", samples=64, bounces=10))
    finally:
        bouncer.bounce = real
    per = got["seconds"] / (got["nnz"] * got["bounces"])
    rep.add("distributed", f"bounce phase at scale (armadillo subdivided twice, V={len(v)}, "
            f"64 rays/vertex, nnz={got['nnz']}), per nonzero and bounce", per * 1e9, "ns",
            m["t_bounce_nnz"] / m["bounces"] * 1e9, "the bunny scene's (in cache)",
            higher_is_better=False, seconds=got["seconds"], bounces=got["bounces"])
    return {"t_bounce_nnz_bounce": per}


def _predict(rep, m, V0, samples):
    """Predicted wall time and speed-up on a million-vertex interreflected scene."""
    for W in (1, 10, 100, 1000):
        t = predict(m, W, 1_000_000, samples)
        if W == 1:
            t1 = t
            continue
        rep.add("distributed", f"predicted speed-up, {W} workers, V=1M interreflected "
                f"{samples} rays/vertex ({t['total']:.0f} s; bound: {t['bound']})",
                t1["total"] / t["total"], "x", **{k: round(v, 3) for k, v in t.items()
                                                  if isinstance(v, float)})


def predict(m, W, V, samples):
    """The cost model: serial parts + max(ray casting over W workers, the client's
    per-task pipeline). Per-worker rate is local:1's (one core per worker)."""
    rays = V * samples
    chunks = -(-V // max(1, (1 << 17) // samples))
    res_bytes = m["res_bytes_ray"] * rays / chunks
    geo = m["geo_bytes_v"] * V
    serial = {"plan": m["t_plan_v"] * V,
              # a tree of copies: log2(W) rounds worker to worker, one send from the client
              "scatter": geo / BANDWIDTH * (1 + np.log2(max(W, 1))),
              # per nonzero and bounce at scale when measured (the bunny's is in cache)
              "bounce": m.get("t_bounce_nnz_bounce", m["t_bounce_nnz"] / m["bounces"])
              * m["bounces"] * m["nnz_ray"] * rays,
              "write": m["t_write_v"] * V}
    rate = m["interreflected"]["rate_1"]
    cast = rays / (W * rate)
    # tasks carry ~TASK_SECONDS of chunks: the scheduler's cost is per task, the
    # client's checkpoint write and the result bytes are per chunk
    k = _batch(rays / chunks / rate)
    per_chunk = m["t_task"] / k + m["t_save_byte"] * res_bytes + (res_bytes + m["task_bytes"] / k) \
        / BANDWIDTH
    pipeline = chunks * per_chunk
    out = {k: float(v) for k, v in serial.items()}
    out.update(cast=float(cast), pipeline=float(pipeline),
               total=float(sum(serial.values()) + max(cast, pipeline)))
    out["bound"] = "rays" if cast >= pipeline else "client per-task pipeline"
    return out


def _batch(chunk_seconds):
    from prt.transfer.distributed import MAX_BATCH, TASK_SECONDS

    return max(1, min(MAX_BATCH, round(TASK_SECONDS / chunk_seconds)))


def _check(rep, m, mesh, st):
    """Many small workers, tasks that only sleep: measured against the model (ideal
    parallel time, or the scheduler's per-task cost when that is larger)."""
    from prt.transfer.distributed import DaskExecutor
    from prt.transfer.plan import Plan, mesh_arrays

    shared = (Plan.make(mesh_arrays(mesh), st).geometry, st)
    for W, d, n in ((8, 0.05, 400), (16, 0.01, 800)):
        with DaskExecutor(f"local:{W}") as ex:
            fn = _sleeper(d)
            _run_all(ex, fn, shared, [(0, 1)] * (2 * W))
            runs = [_wall(lambda e=ex, f=fn, k=n: _run_all(e, f, shared, [(0, 1)] * k))[0]
                    for _ in range(3)]
        pred = max(n * d / W, n / _batch(d) * m["t_task"])
        rep.add("distributed", f"check: local:{W} on {os.cpu_count()} cores, {n} tasks "
                f"sleeping {d * 1e3:.0f} ms (predicted {pred:.2f} s)",
                statistics.median(runs), "s", pred, "model", higher_is_better=False,
                runs_s=[round(r, 3) for r in runs])
