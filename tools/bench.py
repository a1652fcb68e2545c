"""Benchmark every stage of prt on this machine; write a JSON file and a markdown table.

Stages (issue 7):

* ``compile`` — numba compile time of each kernel family from an empty cache, measured in
  a subprocess (first call minus a warm call on tiny inputs); every other stage runs on
  the warm on-disk cache.
* ``sh`` — SH basis evaluation (``prt.sh.basis.evaluate``), directions/s at orders 3, 5, 10;
  baseline: writing the same (N, C) float64 output array (the memory floor of the call).
* ``project`` — lighting projection (``prt.lighting.envmap.project``) of 1024x512 and 4096x2048
  lat-long maps at orders 3, 5, 10, in ms; baseline: one streaming read of the pixels.
* ``rays`` — Embree ray casting through ``prt.geometry.raycast.RayScene`` (issue 18): the
  packet path (``PRT_RAYS=packet``, the default) against embreex's
  (``PRT_RAYS=embreex``) on the same rays (the precompute's own per-vertex directions and
  origins, ``prt.transfer.plan.vertex_rays``, from a run of bunny vertices), OCCLUDED and
  INTERSECT, at 64, 256 and 4096 rays per vertex, paired run by run (wall and CPU time);
  the packet fill alone (no Embree call) against the whole OCCLUDED call, and packets
  across 16 neighbouring vertices (rays sorted by direction, ``tools/bench_rays.py``)
  against the per-vertex cast order; and the BVH build quality: LOW and HIGH against
  MEDIUM, build time and packet OCCLUDED rate at 64 and 4096 rays per vertex, paired in
  CPU time (each trace record holds the implied CPU seconds of a whole precompute,
  build + trace, for it and for MEDIUM).
* ``precompute`` — shadowed and interreflected (2 bounces) transfer
  (``prt.transfer.compute.compute``) on the full-resolution Stanford bunny at 256 samples
  per vertex, in rays/s: the raw packet rate against raw embreex, the precompute against
  the raw packet OCCLUDED / INTERSECT rate on the same rays (the precompute's own
  directions and origins), and the precompute against itself with ``PRT_RAYS=embreex``
  (what prt did before issue 18), all from the same number of threads, paired.
* ``shade`` — ``prt.shading.shade.shade`` at 100k and 1M vertices, order 5, scalar and
  per-channel transfer, float32 and float16, on the plain array and on its packed form
  (``prt.shading.shade.prepare``, what a relit frame uses): ms per frame and bytes/s over the
  transfer array, paired run by run with a parallel streaming read of the same bytes; and
  the packing time (once per load).
* ``cpca`` — clustered-PCA compressed transfer of the bunny, the armadillo (coloured
  diffuse, order 5) and their glossy scenes at a few (K, N): transfer memory, the image error
  under lightings the fit never saw, and shading time paired against the uncompressed
  kernels (the glossy transferred-radiance stage and whole frame): ``tools/bench_cpca.py``.
* ``distributed`` — the bunny scene's precompute on Dask (``local:1``, ``local:2``) against
  local threads at 1024 rays per vertex, as same-round ratios, and the cost model of a
  large cluster (per-task and serial costs, predicted speed-ups, a check with many
  sleeping workers): ``tools/bench_distributed.py``, docs/DISTRIBUTED.md.
* ``relight`` — frames/s of a 512x512 frame of the bunny at order 5 (shade + interpolate at
  the visibility buffer, ``prt.render.renderer.Renderer.frame``), with and without PNG
  encoding; baseline: the shade alone.
* ``glossy`` — the full-resolution bunny with every vertex a Phong vertex, order 5: the
  shadowed and interreflected glossy precompute in rays/s against raw embreex on its own
  (uniform) rays, and the memory of its matrices; then a 512x512 relit frame of the
  shipped ``scenes/bunny_glossy.toml`` (per-pixel glossy shading) in frames/s against
  the bandwidth bound of reading its matrices and per-pixel weights once (paired
  streaming reads), and its two kernels alone against their own reads.

How it measures: every figure is the median of ``--repeat`` runs after one warm-up call.
The warm-up call of each numba-compiled function includes its compilation (or the load of
its on-disk cache); the difference between that first call and the median is reported
separately as ``first_call_overhead_s`` and never enters a figure. ``ratio`` is always
"achieved / baseline" in throughput terms (for times: baseline time / measured time), so
1.0 means the stage runs as fast as its baseline.

Usage::

    python tools/bench.py [--quick] [--stages compile,sh,project,rays,precompute,shade,relight,
                          glossy,cpca,distributed]
                          [--repeat 7] [-o out/bench] [--readme README.md]

``--quick`` shrinks every problem (fewer directions, no 4096x2048 map, the decimated bunny
at 64 samples, 100k vertices only, a 256x256 frame, a few CPCA fits of 3 rounds each)
so the suite runs in about 7 minutes on 2 cores (6.3 measured with both glossy scenes;
the CPCA fits and the Dask clusters take most of it); its figures are for smoke-testing,
the README's come from a full run.
"""

import argparse
import itertools
import json
import os
import platform
import statistics
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
FULL_BUNNY = ROOT.parent / "shared" / "data" / "meshes" / "stanford-bunny.obj"
SCENE_BUNNY = ROOT / "scenes" / "meshes" / "bunny.ply"
STAGES = ("compile", "sh", "project", "rays", "precompute", "shade", "relight", "glossy",
          "cpca", "distributed")


# --------------------------------------------------------------------------- timing


def timed(fn, repeat):
    """Median wall time of ``fn()`` over ``repeat`` runs after one warm-up call.

    Returns (median_s, first_call_s, all_runs_s).
    """
    t0 = time.perf_counter()
    fn()
    first = time.perf_counter() - t0
    runs = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        runs.append(time.perf_counter() - t0)
    return statistics.median(runs), first, runs


def paired(base_fn, fn, repeat, clock=time.perf_counter):
    """Time ``base_fn`` and ``fn`` alternately, ``repeat`` pairs after one warm-up each.

    On a shared machine load comes and goes over seconds; a ratio taken within each
    back-to-back pair cancels most of it, so the figure is the median of the pair ratios
    (base time / fn time: > 1 means fn is faster), not the ratio of two medians taken
    minutes apart. The order alternates from pair to pair (base first, then fn first),
    so that whatever favours the second of two back-to-back runs (caches, clocks) does
    not always favour fn; timed against themselves, a 512 x 512 frame and a whole
    precompute measured first/second ratios of 1.00 and 0.99 (medians; 0.75-1.13 over
    single pairs) in development. Returns (base_median_s, fn_median_s, fn_first_s, fn_runs, ratio,
    pair_ratios); the spread of ``pair_ratios`` is the noise of ``ratio``. ``clock``
    ``time.process_time`` measures CPU seconds of all threads instead of wall time:
    blind to the slices other processes take, so steadier on a loaded machine.
    """
    base_fn()
    t0 = clock()
    fn()
    first = clock() - t0

    def timed_run(f):
        t0 = clock()
        f()
        return clock() - t0

    base_runs, runs = [], []
    for i in range(repeat):
        if i % 2:
            runs.append(timed_run(fn))
            base_runs.append(timed_run(base_fn))
        else:
            base_runs.append(timed_run(base_fn))
            runs.append(timed_run(fn))
    ratios = [b / r for b, r in zip(base_runs, runs, strict=True)]
    return (statistics.median(base_runs), statistics.median(runs), first, runs,
            statistics.median(ratios), ratios)


class Report:
    """Collects one record per figure."""

    def __init__(self):
        self.records = []

    def add(self, stage, case, value, unit, baseline=None, baseline_name=None,
            median_s=None, first_s=None, runs=None, higher_is_better=True, **extra):
        rec = {"stage": stage, "case": case, "value": float(value), "unit": unit}
        if baseline is not None:
            rec["baseline"] = float(baseline)
            rec["baseline_name"] = baseline_name
            rec["ratio"] = float(value / baseline if higher_is_better else baseline / value)
            if extra.get("pair_ratio") is not None:
                rec["ratio"] = float(extra.pop("pair_ratio"))  # median of paired runs
            spread = extra.pop("pair_ratios", None)
            if spread:
                rec["ratio_min"], rec["ratio_max"] = float(min(spread)), float(max(spread))
        if median_s is not None:
            rec["median_s"] = median_s
            rec["runs"] = len(runs) if runs else None
            if runs:
                rec["min_s"] = min(runs)
        if first_s is not None and median_s is not None:
            rec["first_call_overhead_s"] = max(0.0, first_s - median_s)
        rec.update(extra)
        self.records.append(rec)
        ratio = f"  ratio {rec['ratio']:.2f} vs {baseline_name}" if "ratio" in rec else ""
        if "ratio_min" in rec:
            ratio += f" (pairs {rec['ratio_min']:.2f}-{rec['ratio_max']:.2f})"
        print(f"  {stage:10s} {case:42s} {fmt(value):>10s} {unit}{ratio}", flush=True)


def fmt(x):
    if x >= 1e9:
        return f"{x / 1e9:.2f} G"
    if x >= 1e6:
        return f"{x / 1e6:.2f} M"
    if x >= 1e4:
        return f"{x / 1e3:.1f} k"
    if x >= 100:
        return f"{x:.0f}"
    return f"{x:.3g}"


# --------------------------------------------------------------------------- stages


_COMPILE_PROBE = r"""
import json, sys, time
import numpy as np
t0 = time.perf_counter()
from prt.geometry import camera
from prt.lighting import envmap
from prt.render.renderer import Renderer
from prt.settings import TransferSettings
from prt.sh import basis
from prt.shading import shade
from prt.transfer.compute import compute
from types import SimpleNamespace
out = {"import": time.perf_counter() - t0}

def twice(name, fn):
    t0 = time.perf_counter(); fn(); t1 = time.perf_counter(); fn(); t2 = time.perf_counter()
    out[name] = (t1 - t0) - (t2 - t1)   # first call minus a warm call: the compile

d = np.random.default_rng(0).normal(size=(64, 3)); d /= np.linalg.norm(d, axis=1)[:, None]
twice("sh.evaluate", lambda: basis.evaluate(d, 5))
env = envmap.from_array(np.ones((16, 32, 3), np.float32), "latlong")
twice("envmap.project", lambda: envmap.project(env, 5))
# a tetrahedron: the smallest closed mesh
P = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
N = P - P.mean(0); N /= np.linalg.norm(N, axis=1)[:, None]
m = SimpleNamespace(positions=P, normals=N, faces=F, albedo=np.full((4, 3), 0.5),
                    double_sided=np.zeros(4, bool))
twice("transfer shadowed",
      lambda: compute(m, TransferSettings(order=5, mode="shadowed", samples=16)))
twice("transfer interreflected", lambda: compute(
    m, TransferSettings(order=5, mode="interreflected", samples=16, bounces=1)))
T = np.ones((4, 25), np.float32)
twice("shade", lambda: shade.shade(T, np.ones((25, 3)), np.ones(3)))
twice("shade packed", lambda: shade.shade(shade.prepare(T), np.ones((25, 3)), np.ones(3)))
cam = camera.Camera((0.3, 0.3, 3.0), (0.3, 0.3, 0.0), width=16, height=16)
r = Renderer(cam, P, F, T, np.ones((4, 3)), spp=1)
twice("render frame", lambda: r.frame(np.ones((25, 3))))
json.dump(out, sys.stdout)
"""


def bench_compile(rep, quick, repeat):
    """numba compile time of each kernel family, from an empty cache, in a subprocess.

    The other stages run on the warm on-disk cache; their first calls only load it.
    """
    import subprocess

    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        res = subprocess.run([sys.executable, "-c", _COMPILE_PROBE], capture_output=True,
                             text=True, env=env, cwd=ROOT, timeout=600)
    if res.returncode != 0:
        sys.exit(f"bench: compile probe failed:\n{res.stderr}")
    for name, seconds in json.loads(res.stdout).items():
        rep.add("compile", f"{name} (cold numba cache)" if name != "import" else
                "import prt (cold numba cache)", seconds, "s")


def bench_sh(rep, quick, repeat):
    from prt.sh import basis

    big = np.random.default_rng(0).normal(size=(65_536 if quick else 1_048_576, 3))
    big /= np.linalg.norm(big, axis=1, keepdims=True)
    for order in (3, 5, 10):
        # Each timed call works for tens of ms; order 10 on fewer directions keeps the
        # (N, 100) float64 output near 200 MB.
        dirs = big if order < 10 else big[: len(big) // 4]
        n = len(dirs)
        med, first, runs = timed(lambda o=order, d=dirs: basis.evaluate(d, o), repeat)
        out = np.empty((n, order * order))
        base, _, _ = timed(lambda out=out: out.fill(1.0), repeat)
        rep.add("sh", f"evaluate order {order}, N={n}", n / med, "dirs/s", n / base,
                "write (N, C) float64", med, first, runs)


def _synthetic_map(h, w):
    """A smooth positive lat-long map with a bright sun: (H, W, 3) float32."""
    v = (np.arange(h) + 0.5) / h
    u = (np.arange(w) + 0.5) / w
    theta, phi = np.meshgrid(np.pi * v, 2 * np.pi * u, indexing="ij")
    d = np.stack([np.sin(theta) * np.sin(phi), np.cos(theta), -np.sin(theta) * np.cos(phi)], -1)
    sky = 1.0 + 0.5 * d[..., 1:2] + 0.2 * d[..., 0:1] * np.array([1.0, 0.8, 0.6])
    sun = 200.0 * (d @ np.array([0.36, 0.8, 0.48]) > 0.999)[..., None]
    return (sky + sun).astype(np.float32)


def bench_project(rep, quick, repeat):
    from prt.lighting import envmap, layouts

    sizes = [(512, 1024)] if quick else [(512, 1024), (2048, 4096)]
    for h, w in sizes:
        env = envmap.from_array(_synthetic_map(h, w), "latlong")
        base, _, _ = timed(lambda env=env: float(np.sum(env.pixels)), repeat)
        # a cube map of about as many texels (6 N^2 = 0.75 H W for N = H / 2), resampled
        # from the lat-long map: the exact cube projection against the lat-long one
        n = h // 2
        cube = envmap.from_array(envmap.lookup(env, layouts.directions("cube", n, 6 * n)),
                                 "cube")
        for order in (3, 5, 10):
            med, first, runs = timed(lambda o=order, env=env: envmap.project(env, o), repeat)
            rep.add("project", f"{w}x{h} order {order}", med * 1e3, "ms", base * 1e3,
                    "np.sum(pixels)", med, first, runs, higher_is_better=False)
            cmed, cfirst, cruns = timed(lambda o=order, c=cube: envmap.project(c, o), repeat)
            rep.add("project", f"cube 6x{n}x{n} order {order}", cmed * 1e3, "ms", med * 1e3,
                    f"lat-long {w}x{h} projection", cmed, cfirst, cruns,
                    higher_is_better=False)


def _bunny(quick):
    """The Stanford bunny as a transfer input: full resolution from shared/data when it is
    there (the decimated scene mesh in --quick mode or without it), cleaned, smooth normals.
    """
    from types import SimpleNamespace

    from prt.geometry import mesh as prt_mesh
    from prt.geometry import normals

    path = SCENE_BUNNY if quick or not FULL_BUNNY.is_file() else FULL_BUNNY
    v, f = prt_mesh.load_mesh(path)
    v, f, _ = prt_mesh.clean(v, f)
    m = SimpleNamespace(positions=v, normals=normals.vertex_normals(v, f), faces=f,
                        albedo=np.full(v.shape, 0.8), double_sided=np.zeros(len(f), bool))
    return path, m


def _query(scene, query, origins, dirs):
    """One query through the adapter (its own thread pool, all threads), on rays the
    precompute made (C-contiguous float32: no validation pass)."""
    if query == "OCCLUDED":
        return scene.occluded(origins, dirs, validate=False)
    return scene.intersect(origins, dirs, validate=False)


def bench_rays(rep, quick, repeat):
    """The packet path against embreex's on the same rays (the precompute's own, from a
    run of bunny vertices), OCCLUDED and INTERSECT, at 64, 256 and 4096 rays per vertex;
    then the BVH build quality: build time against trace rate at 64 and 4096."""
    from prt.geometry import embree
    from prt.geometry.raycast import RayScene, default_threads
    from prt.transfer import plan

    path, bunny = _bunny(quick)
    V, threads = len(bunny.positions), default_threads()
    budget = (1 << 20) if quick else (1 << 22)  # rays per case
    scenes = {p: RayScene(bunny.positions, bunny.faces, path=p) for p in ("embreex", "packet")}
    rays = {}
    for S in (64, 256, 4096):
        nv = min(V, max(1, budget // S))
        rays[S] = plan.vertex_rays(bunny, 0, nv, S, seed=0)
        for query in ("OCCLUDED", "INTERSECT"):
            o, d = rays[S]
            base, med, first, runs, ratio, pr = paired(
                lambda q=query, o=o, d=d: _query(scenes["embreex"], q, o, d),
                lambda q=query, o=o, d=d: _query(scenes["packet"], q, o, d), repeat)
            rep.add("rays", f"packet {query}, {S} rays/vertex ({path.name}, {nv} vertices)",
                    len(o) / med, "rays/s", len(o) / base, "embreex (paired runs)", med,
                    first, runs, pair_ratio=ratio, pair_ratios=pr, threads=threads,
                    rays=len(o), rays_per_vertex=S)
            base, med, first, runs, ratio, pr = paired(
                lambda q=query, o=o, d=d: _query(scenes["embreex"], q, o, d),
                lambda q=query, o=o, d=d: _query(scenes["packet"], q, o, d), repeat,
                clock=time.process_time)
            rep.add("rays", f"packet {query}, {S} rays/vertex, per CPU second",
                    len(o) / med, "rays/s", len(o) / base, "embreex (paired, CPU time)", med,
                    first, runs, pair_ratio=ratio, pair_ratios=pr, rays=len(o),
                    rays_per_vertex=S)
    # The packet width: each width Embree offers against the one widths() picks for this
    # CPU (its widest native packet), per query, on the same rays, in CPU time
    chosen = embree.widths()
    adapter = scenes["packet"]._paths  # the packet path behind the adapter

    def at_width(K, query, o, d):
        adapter._widths = (K, K)
        try:
            return _query(scenes["packet"], query, o, d)
        finally:
            adapter._widths = chosen

    for S in (64, 256, 4096):
        o, d = rays[S]
        for qi, query in enumerate(("OCCLUDED", "INTERSECT")):
            for K in embree.PACKET_WIDTHS:
                if K == chosen[qi]:
                    continue
                base, med, first, runs, ratio, pr = paired(
                    lambda q=query, o=o, d=d, c=chosen[qi]: at_width(c, q, o, d),
                    lambda K=K, q=query, o=o, d=d: at_width(K, q, o, d), repeat,
                    clock=time.process_time)
                rep.add("rays", f"packet {query} {K} rays per packet, {S} rays/vertex, per "
                        f"CPU second", len(o) / med, "rays/s", len(o) / base,
                        f"{chosen[qi]} per packet, widths()' choice (paired, CPU time)", med,
                        first, runs, pair_ratio=ratio, pair_ratios=pr, rays_per_vertex=S)
    # Where the time goes and which order packs best: the packet fill alone (no Embree
    # call) against the whole OCCLUDED call, and packets across 16 neighbouring vertices
    # (rays sorted by direction cell) against the precompute's per-vertex cast order
    import bench_rays

    cpu = time.process_time
    for S in (64, 256, 4096):
        o, d = rays[S]
        trace, fill, first, runs, ratio, pr = paired(
            lambda o=o, d=d: _query(scenes["packet"], "OCCLUDED", o, d),
            lambda o=o, d=d: bench_rays.fill_only(o, d), repeat, cpu)
        rep.add("rays", f"packet fill alone (no Embree call), {S} rays/vertex, per CPU "
                f"second", len(o) / fill, "rays/s", len(o) / trace,
                "whole packet OCCLUDED (paired, CPU time)", fill, first, runs,
                pair_ratio=ratio, pair_ratios=pr, share_of_trace=fill / trace)
        if S == 4096:
            continue
        perm = bench_rays.across_vertices(d, S)
        o2, d2 = np.ascontiguousarray(o[perm]), np.ascontiguousarray(d[perm])
        assert np.array_equal(_query(scenes["packet"], "OCCLUDED", o2, d2),
                              _query(scenes["packet"], "OCCLUDED", o, d)[perm])
        base, med, first, runs, ratio, pr = paired(
            lambda o=o, d=d: _query(scenes["packet"], "OCCLUDED", o, d),
            lambda o=o2, d=d2: _query(scenes["packet"], "OCCLUDED", o, d), repeat, cpu)
        rep.add("rays", f"packet OCCLUDED, {S} rays/vertex, packets across 16 vertices by "
                f"direction, per CPU second", len(o) / med, "rays/s", len(o) / base,
                "per-vertex cast order (paired, CPU time)", med, first, runs,
                pair_ratio=ratio, pair_ratios=pr)
    _ceiling(rep, bunny, rays, scenes, repeat)
    # BVH build quality: LOW and HIGH against MEDIUM (the default), build and packet
    # OCCLUDED trace paired in CPU time (a thread per core, one kernel call per piece)
    v32 = np.ascontiguousarray(bunny.positions, np.float32)
    f32 = np.ascontiguousarray(bunny.faces, np.int32)
    none = np.empty(0, np.float32)
    pool = ThreadPoolExecutor(threads)
    built = {q: embree.Scene(v32, f32, quality=q) for q in (0, 1, 2)}

    K = embree.widths()[0]

    def trace(q, o, d):
        out = np.empty(len(o), bool)
        step = -(-len(o) // (4 * threads))
        list(pool.map(lambda s: embree.occluded_kernel(
            built[q].handle, o[s:s + step], d[s:s + step], none, out[s:s + step], K),
            range(0, len(o), step)))

    med_build, _, _ = timed(lambda: embree.Scene(v32, f32, quality=1), repeat)
    rep.add("rays", f"BVH build, quality MEDIUM ({path.name}, F={len(f32)})",
            med_build * 1e3, "ms", median_s=med_build, higher_is_better=False)
    for q, qname in ((0, "LOW"), (2, "HIGH")):
        base, med, first, runs, ratio, pr = paired(
            lambda: embree.Scene(v32, f32, quality=1),
            lambda q=q: embree.Scene(v32, f32, quality=q), repeat, cpu)
        rep.add("rays", f"BVH build, quality {qname}, CPU time", med * 1e3, "ms", base * 1e3,
                "MEDIUM build (paired, CPU time)", med, first, runs, higher_is_better=False,
                pair_ratio=ratio, pair_ratios=pr)
        build_q, build_m = med, base
        for S in (64, 4096):
            o, d = rays[S]
            base, med, first, runs, ratio, pr = paired(
                lambda o=o, d=d: trace(1, o, d), lambda q=q, o=o, d=d: trace(q, o, d),
                repeat, cpu)
            # CPU seconds of a whole precompute of V vertices at S rays: build + trace
            rep.add("rays", f"BVH quality {qname}: OCCLUDED, {S} rays/vertex, per CPU second",
                    len(o) / med, "rays/s", len(o) / base, "MEDIUM (paired, CPU time)", med,
                    first, runs, pair_ratio=ratio, pair_ratios=pr,
                    precompute_cpu_s=build_q + V * S * med / len(o),
                    precompute_cpu_s_medium=build_m + V * S * base / len(o))
    pool.shutdown()


def _ceiling(rep, bunny, rays, scenes, repeat):
    """What Embree itself offers on these rays, one thread, CPU time, rounds interleaved
    (each round: the C caller of tools/embree_ceiling.c with one call per ray and with
    native packets, prt's packet path and embreex's, each alone on one thread): the C
    packet rate against embreex is the most any packet caller of this library can gain;
    prt's packet path against the C one is how close prt's kernel gets to it; and, for
    OCCLUDED, the C packets without ``RTC_SCENE_FLAG_ROBUST`` give that flag's price."""
    import bench_rays

    from prt.geometry.raycast import RayScene

    with tempfile.TemporaryDirectory() as tmp:
        ceiling = bench_rays.Ceiling(bunny.positions, bunny.faces, Path(tmp))
        if not ceiling.available:
            print(f"  rays       C ceiling left out: {ceiling.why}", flush=True)
            return
        one = {p: RayScene(bunny.positions, bunny.faces, path=p, threads=1)
               for p in ("embreex", "packet")}
        for S, (o, d) in rays.items():
            for query in ("OCCLUDED", "INTERSECT"):
                _ceiling_case(rep, ceiling, one, _query(scenes["packet"], query, o, d), S,
                              o, d, query, repeat)


def _ceiling_case(rep, ceiling, one, answer, S, o, d, query, repeat):
    """One (rays per vertex, query) case of :func:`_ceiling`; ``answer`` is the packet
    path's, which the C caller must reproduce (the same work)."""
    from prt.geometry import embree

    inter = query == "INTERSECT"
    K = embree.widths()[int(inter)]
    want = int(np.count_nonzero(answer.prim >= 0 if inter else answer))
    robust = embree.SCENE_FLAGS

    def c_run(K, flags):
        _, cpu, hits = ceiling.run(o, d, inter, K, flags)
        assert hits == want or flags != robust, (hits, want)
        return cpu

    def py_run(path):
        t0 = time.process_time()
        _query(one[path], query, o, d)
        return time.process_time() - t0

    todo = {"single": lambda: c_run(1, robust), "packets": lambda: c_run(K, robust),
            "prt": lambda: py_run("packet"), "embreex": lambda: py_run("embreex")}
    if not inter:
        todo["fast"] = lambda: c_run(K, robust & ~4)
    runs: dict[str, list[float]] = {k: [] for k in todo}
    names = list(todo)
    for i in range(repeat + 1):  # the first round warms every path up
        for k in names[i % len(names):] + names[:i % len(names)]:  # no path always first
            runs[k].append(todo[k]())
    runs = {k: v[1:] for k, v in runs.items()}

    def row(case, fn, base, base_name):
        pr = [b / x for b, x in zip(runs[base], runs[fn], strict=True)]
        med = statistics.median(runs[fn])
        rep.add("rays", f"{case}, {S} rays/vertex, one thread, per CPU second", len(o) / med,
                "rays/s", len(o) / statistics.median(runs[base]),
                f"{base_name} (interleaved, CPU time)", med, None, runs[fn],
                pair_ratio=statistics.median(pr), pair_ratios=pr, rays_per_vertex=S)

    one_ray = "rtcIntersect1" if inter else "rtcOccluded1"
    packets = f"rtc{'Intersect' if inter else 'Occluded'}{K}"
    row(f"C ceiling {query}, {packets} packets", "packets", "embreex", "embreex, one thread")
    row(f"packet {query}", "prt", "packets", f"C ceiling, {packets} packets")
    row(f"C {query}, {one_ray} per ray", "single", "embreex", "embreex, one thread")
    if not inter:
        row(f"C ceiling {query} without ROBUST", "fast", "packets",
            f"C ceiling, {packets} packets, ROBUST")


def bench_precompute(rep, quick, repeat):
    """Shadowed and interreflected precompute rays/s against the packet path's raw rate
    on the same rays, and against the precompute through embreex (PRT_RAYS=embreex,
    what prt did before the packet path), both paired run by run."""
    from prt.geometry.raycast import RayScene, default_threads
    from prt.settings import TransferSettings
    from prt.transfer import plan
    from prt.transfer.compute import compute

    path, bunny = _bunny(quick)
    samples = 64 if quick else 256
    V = len(bunny.positions)
    threads = default_threads()
    # The exact float32 rays the precompute casts (same directions, same origin offsets).
    origins, dirs = plan.vertex_rays(bunny, 0, V, samples, seed=0)
    n_rays = len(origins)
    scenes = {p: RayScene(bunny.positions, bunny.faces, threads=threads, path=p)
              for p in ("embreex", "packet")}
    name = f"{path.name}, V={V}, {samples} rays/vertex"
    runs = max(3, repeat // 2)  # each run is seconds long
    queries = {"shadowed": "OCCLUDED", "interreflected": "INTERSECT"}

    def run_with(ray_path, settings):
        old = os.environ.get("PRT_RAYS")
        os.environ["PRT_RAYS"] = ray_path
        try:
            return compute(bunny, settings, threads=threads)
        finally:
            if old is None:
                del os.environ["PRT_RAYS"]
            else:
                os.environ["PRT_RAYS"] = old

    for (mode, query), (clock, how) in itertools.product(
            queries.items(), ((time.perf_counter, "paired runs"),
                              (time.process_time, "paired, CPU time"))):
        settings = TransferSettings(order=5, mode=mode, samples=samples, seed=0,
                                    bounces=2 if mode == "interreflected" else None)
        tag = "" if clock is time.perf_counter else ", per CPU second"
        emb, raw, _, _, raw_ratio, pr = paired(
            lambda q=query: _query(scenes["embreex"], q, origins, dirs),
            lambda q=query: _query(scenes["packet"], q, origins, dirs), runs, clock)
        rep.add("precompute", f"raw packet {query} ({name}){tag}", n_rays / raw, "rays/s",
                n_rays / emb, f"raw embreex ({how})", raw, pair_ratio=raw_ratio,
                pair_ratios=pr)
        raw, med, first, rr, ratio, pr = paired(
            lambda q=query: _query(scenes["packet"], q, origins, dirs),
            lambda s=settings: run_with("packet", s), runs, clock)
        rep.add("precompute", f"{mode} order 5 ({name}){tag}", n_rays / med, "rays/s",
                n_rays / raw, f"raw packet {query} ({how})", med, first, rr,
                vertices=V, rays=n_rays, pair_ratio=ratio, pair_ratios=pr)
        old, med, first, rr, ratio, pr = paired(
            lambda s=settings: run_with("embreex", s),
            lambda s=settings: run_with("packet", s), runs, clock)
        rep.add("precompute", f"{mode} order 5, packet vs embreex path ({name}){tag}",
                n_rays / med, "rays/s", n_rays / old, f"same precompute, PRT_RAYS=embreex "
                f"({how})", med, first, rr, pair_ratio=ratio, pair_ratios=pr)


class _StreamRead:
    """The streaming-read baseline: ``np.sum`` of the array's bytes viewed as uint64, one
    contiguous slice per thread (numpy's integer sum is vectorised and releases the GIL;
    on the development machine it reads faster than any numba loop without fastmath)."""

    def __init__(self, threads):
        self.threads = threads
        self.pool = ThreadPoolExecutor(threads)

    def __call__(self, words):
        step = -(-len(words) // self.threads)
        parts = [words[i:i + step] for i in range(0, len(words), step)]
        # int(): numpy's uint64 scalars warn when the (meaningless) sum wraps around.
        return sum(int(x) for x in self.pool.map(np.sum, parts))


def _words(a):
    """The bytes of C-contiguous ``a`` as uint64 words (the tail of < 8 bytes dropped)."""
    return a.reshape(-1).view(np.uint8)[: a.nbytes // 8 * 8].view(np.uint64)


def bench_shade(rep, quick, repeat):
    """``shade`` on the plain (V, C[, 3]) array and on its ``prepare``d (packed) form, the one
    a relit frame uses; each paired run by run with a streaming read of the very bytes it
    streams (the packed array includes its padding), ratio = median of the pair ratios.
    Packing time (once per load, outside every frame) is reported beside."""
    import numba

    from prt.shading import shade

    stream = _StreamRead(numba.get_num_threads())
    C = 25
    light = np.random.default_rng(1).normal(size=(C, 3))
    for V in (100_000,) if quick else (100_000, 1_000_000):
        albedo = np.full((V, 3), 0.8, dtype=np.float32)
        out = np.empty((V, 3), dtype=np.float32)
        for shape in ((V, C), (V, C, 3)):
            base32 = np.random.default_rng(2).random(shape, dtype=np.float32)
            for dtype in (np.float32, np.float16):
                T = np.ascontiguousarray(base32.astype(dtype))
                kind = "scalar" if len(shape) == 2 else "per-channel"
                name = f"{kind} {np.dtype(dtype).name} V={V // 1000}k"
                pmed, _, pruns = timed(lambda T=T: shade.prepare(T), max(1, repeat // 3))
                P = shade.prepare(T)
                for form, X in (("plain", T), ("packed", P)):
                    nbytes = shade.transfer_bytes(X)
                    words = _words(X if form == "plain" else X.data)
                    bmed, med, first, runs, ratio, _ = paired(
                        lambda w=words: stream(w),
                        lambda X=X, a=albedo, o=out: shade.shade(X, light, a, o), repeat)
                    case = f"{name} {form}"
                    rep.add("shade", case + " bytes/s", nbytes / med, "B/s", nbytes / bmed,
                            "streaming read (paired runs)", med, first, runs,
                            ms_per_frame=med * 1e3, pair_ratio=ratio, bytes=nbytes)
                    rep.add("shade", case + " ms/frame", med * 1e3, "ms")
                rep.add("shade", f"{name} prepare (once per load)", pmed * 1e3, "ms",
                        median_s=pmed, runs=pruns)
                del P, T
        del base32


def bench_relight(rep, quick, repeat):
    """A relit frame of the bunny: shade + interpolate (Renderer.frame, flat background)."""
    from prt.geometry import camera
    from prt.render import image
    from prt.render.renderer import Renderer
    from prt.settings import TransferSettings
    from prt.transfer.compute import compute

    path, bunny = _bunny(quick)
    size = 256 if quick else 512
    # Closed-form (unshadowed) transfer: a frame's cost does not depend on the values.
    T = compute(bunny, TransferSettings(order=5, mode="unshadowed")).coeffs
    p = bunny.positions
    centre = (p.min(0) + p.max(0)) / 2
    extent = float(np.linalg.norm(p.max(0) - p.min(0)))
    cam = camera.Camera(tuple(centre + [0.0, 0.25 * extent, 1.6 * extent]), tuple(centre),
                        vfov=35.0, width=size, height=size)
    renderer = Renderer(cam, p, bunny.faces, T, bunny.albedo, spp=4)
    light = np.random.default_rng(3).normal(size=(25, 3)) * 0.3
    light[0] = 3.0
    buf = np.empty((size, size, 3), np.float32)

    def frame():
        return renderer.frame(light, out=buf)

    with tempfile.TemporaryDirectory() as tmp:
        png = Path(tmp) / "frame.png"

        def frame_png():
            image.write_png(png, image.to_display(frame()))

        smed, _, _ = timed(lambda: renderer.vertex_radiance(light), repeat)
        med, first, runs = timed(frame, repeat)
        pmed, pfirst, pruns = timed(frame_png, repeat)
    case = f"{size}x{size}, {path.name} V={len(p)}, order 5, 4 spp"
    rep.add("relight", f"frame (shade+interpolate), {case}", 1 / med, "frames/s", 1 / smed,
            "shade alone", med, first, runs, ms_per_frame=med * 1e3)
    rep.add("relight", f"frame + PNG encode, {case}", 1 / pmed, "frames/s", 1 / med,
            "frame without PNG", pmed, pfirst, pruns, ms_per_frame=pmed * 1e3)


def bench_glossy(rep, quick, repeat):
    """Glossy transfer of the bunny: precompute rays/s, matrix memory, relit frames/s."""
    from types import SimpleNamespace

    import numba

    from prt.geometry.raycast import RayScene, default_threads
    from prt.render.renderer import Renderer
    from prt.settings import TransferSettings
    from prt.shading.shade import prepare
    from prt.transfer import plan
    from prt.transfer.compute import compute

    path, bunny = _bunny(quick)
    V = len(bunny.positions)
    bunny = SimpleNamespace(**vars(bunny), glossy=np.ones(V, bool),
                            specular=np.full((V, 3), 0.4), exponent=np.full(V, 16.0))
    samples = 64 if quick else 256
    threads = default_threads()
    origins, dirs = plan.vertex_rays(bunny, 0, V, samples, seed=0)
    scene = RayScene(bunny.positions, bunny.faces, threads=threads)  # the default path
    name = f"{path.name}, V={V}, {samples} rays/vertex"
    results = {}
    for mode, query in (("shadowed", "OCCLUDED"), ("interreflected", "INTERSECT")):
        st = TransferSettings(order=5, mode=mode, samples=samples, seed=0,
                              bounces=2 if mode == "interreflected" else None)
        raw, med, first, rr, ratio, pr = paired(
            lambda q=query: _query(scene, q, origins, dirs),
            lambda s=st: results.__setitem__(s.mode, compute(bunny, s, threads=threads)),
            max(3, repeat // 2))
        rep.add("glossy", f"{mode} glossy order 5 ({name})", len(origins) / med, "rays/s",
                len(origins) / raw, f"raw packet {query} on the same rays (paired runs)",
                med, first, rr, pair_ratio=ratio, pair_ratios=pr)
        M = results[mode].coeffs.matrix
        rep.add("glossy", f"{mode} matrices ({M.shape[0]} x {'x'.join(map(str, M.shape[1:]))}"
                f" float32)", M.nbytes / 2 ** 20, "MiB", higher_is_better=False,
                bytes_per_vertex=M.nbytes // M.shape[0])
    # A relit frame of the shipped glossy bunny scene (its camera, 512x512): the frame's
    # cost depends on the sizes, not on the values, so 16 samples are enough here.
    from prt.io import scene as scenemod

    size = 256 if quick else 512
    sc = scenemod.load(ROOT / "scenes" / "bunny_glossy.toml")
    mesh = sc.build()
    res = compute(mesh, sc.transfer.override(samples=16), threads=threads)
    cam = sc.camera.resized(size, size)
    T = prepare(res.coeffs)

    def renderer():
        return Renderer(cam, mesh.positions, mesh.faces, T, mesh.albedo, spp=4,
                        twins=mesh.twins, normals=mesh.normals)

    smed, _, _ = timed(renderer, 1)
    r = renderer()
    light = np.random.default_rng(3).normal(size=(25, 3)) * 0.3
    light[0] = 3.0
    buf = np.empty((size, size, 3), np.float32)
    stream = _StreamRead(numba.get_num_threads())
    mwords, pwords = _words(T.data.matrix), _words(r._pixels._eG)
    G = T.data.matrix.shape[0]
    case = (f"{size}x{size}, bunny_glossy.toml V={len(mesh.positions)} (G={G} glossy), "
            f"order 5, 4 spp")
    bmed, med, first, runs, ratio, _ = paired(
        lambda: (stream(mwords), stream(pwords)), lambda: r.frame(light, out=buf), repeat)
    rep.add("glossy", f"relit frame, {case}", 1 / med, "frames/s", 1 / bmed,
            "reading matrices + pixel weights once (paired)", med, first, runs,
            ms_per_frame=med * 1e3, pair_ratio=ratio,
            bytes=int(T.data.matrix.nbytes + r._pixels.nbytes),
            matrix_bytes=int(T.data.matrix.nbytes), pixel_bytes=int(r._pixels.nbytes))
    kind = T.kind
    LT = kind.transferred(T.data, light)
    for what, fn, words in (
            ("transferred radiance M L", lambda: kind.transferred(T.data, light, LT), mwords),
            ("per-pixel BRDF sum", lambda: r._pixels.add(LT, buf), pwords)):
        bmed, med, first, runs, ratio, _ = paired(lambda w=words: stream(w), fn, repeat)
        rep.add("glossy", f"{what}, {case}", med * 1e3, "ms", bmed * 1e3,
                "streaming read of its bytes (paired)", med, first, runs,
                higher_is_better=False, pair_ratio=ratio)
    rep.add("glossy", f"per-camera setup (visibility buffer + pixel weights), {case}",
            smed * 1e3, "ms", higher_is_better=False)


def bench_cpca(rep, quick, repeat):
    """CPCA-compressed transfer (tools/bench_cpca.py): memory, unseen-lighting image
    error and shading time against the uncompressed transfer, paired in the same run."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import bench_cpca

    bench_cpca.run(rep, quick, repeat)


def bench_distributed(rep, quick, repeat):
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import bench_distributed

    bench_distributed.run(rep, quick, repeat)


def markdown(records, meta):
    lines = [f"prt {meta['prt_version']} on {meta['machine']}, {meta['threads']} threads, "
             f"numpy {meta['numpy']}, numba {meta['numba']}"
             + (" (--quick)" if meta["quick"] else "")
             + f", load average {meta['loadavg_start']} -> {meta['loadavg_end']}", "",
             "| stage | case | figure | baseline | ratio | first-call overhead |",
             "|---|---|---|---|---|---|"]
    for r in records:
        base = f"{fmt(r['baseline'])} {r['unit']} ({r['baseline_name']})" if "baseline" in r else ""
        ratio = f"{r['ratio']:.2f}" if "ratio" in r else ""
        over = f"{r['first_call_overhead_s']:.2f} s" if "first_call_overhead_s" in r else ""
        lines.append(f"| {r['stage']} | {r['case']} | {fmt(r['value'])} {r['unit']} | {base} "
                     f"| {ratio} | {over} |")
    return "\n".join(lines) + "\n"


README_START = "<!-- bench:start -->"
README_END = "<!-- bench:end -->"


def readme_table(records, meta):
    """The README's performance table: one row per figure with its baseline and ratio."""
    lines = [f"*{meta['date'][:10]}, prt {meta['prt_version']}, {meta['threads']} threads, "
             f"numpy {meta['numpy']}, numba {meta['numba']}, median of {meta['repeat']} runs "
             f"(precompute: {max(1, meta['repeat'] // 2)}), 1-minute load average "
             f"{meta['loadavg_start']} at the start, {meta['loadavg_end']} at the end*", "",
             "| stage | case | figure | baseline (same run) | ratio (range over paired runs) |",
             "|---|---|---|---|---|"]
    for r in records:
        if r["stage"] == "shade" and r["unit"] == "ms":
            continue  # the ms/frame figure is in the bytes/s row
        figure = f"{fmt(r['value'])} {r['unit']}"
        if "ms_per_frame" in r:
            figure += f" ({r['ms_per_frame']:.2f} ms)"
        base = f"{fmt(r['baseline'])} {r['unit']}, {r['baseline_name']}" if "baseline" in r else ""
        ratio = f"{r['ratio']:.2f}" if "ratio" in r else ""
        if "ratio_min" in r:  # the spread of the paired runs: the noise of the ratio
            ratio += f" ({r['ratio_min']:.2f}–{r['ratio_max']:.2f})"
        lines.append(f"| {r['stage']} | {r['case']} | {figure} | {base} | {ratio} |")
    over = sorted(((r.get("first_call_overhead_s", 0.0), r["stage"]) for r in records),
                  reverse=True)
    lines += ["", f"First-call overhead (numba compile or cache load, left out of every "
              f"figure): up to {over[0][0]:.2f} s ({over[0][1]})."]
    return "\n".join(lines)


def update_readme(path: Path, records, meta):
    text = path.read_text()
    a, b = text.find(README_START), text.find(README_END)
    if a < 0 or b < a:
        sys.exit(f"bench: {path} has no {README_START} ... {README_END} block")
    new = text[: a + len(README_START)] + "\n" + readme_table(records, meta) + "\n" + text[b:]
    from prt.atomic import write_text

    write_text(path, new)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="small problems, about 7 minutes on 2 cores")
    ap.add_argument("--stages", default=",".join(STAGES), help="comma-separated subset")
    ap.add_argument("--repeat", type=int, default=None, help="timed runs per figure")
    ap.add_argument("-o", "--output", type=Path, default=ROOT / "out" / "bench",
                    help="folder for bench.json and bench.md")
    ap.add_argument("--readme", type=Path, default=None,
                    help="also rewrite the performance block of this README")
    args = ap.parse_args(argv)
    stages = [s.strip() for s in args.stages.split(",") if s.strip()]
    unknown = sorted(set(stages) - set(STAGES))
    if unknown:
        ap.error(f"unknown stage {unknown[0]!r}; choose from {', '.join(STAGES)}")
    repeat = args.repeat or (3 if args.quick else 7)
    if repeat < 1:
        ap.error("--repeat must be >= 1")

    import numba

    import prt
    from prt.atomic import write_text

    meta = {"prt_version": prt.__version__, "machine": f"{platform.machine()} "
            f"{platform.processor() or platform.system()}, {os.cpu_count()} cores",
            "threads": numba.get_num_threads(), "numpy": np.__version__,
            "numba": numba.__version__, "python": platform.python_version(),
            "quick": args.quick, "repeat": repeat,
            "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            # Other processes on a shared machine stall parallel kernels (a thread waits a
            # scheduler slice for its partner): the load average says how quiet it was.
            "loadavg_start": round(os.getloadavg()[0], 2)}
    rep = Report()
    t0 = time.perf_counter()
    for stage in stages:
        print(f"[{stage}]", flush=True)
        globals()[f"bench_{stage}"](rep, args.quick, repeat)
    meta["total_s"] = time.perf_counter() - t0
    meta["loadavg_end"] = round(os.getloadavg()[0], 2)
    write_text(args.output / "bench.json",
               json.dumps({"meta": meta, "records": rep.records}, indent=2) + "\n")
    write_text(args.output / "bench.md", markdown(rep.records, meta))
    if args.readme:
        update_readme(args.readme, rep.records, meta)
    print(f"wrote {args.output / 'bench.json'} and {args.output / 'bench.md'} "
          f"({meta['total_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
