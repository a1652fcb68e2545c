"""Benchmark every stage of prt on this machine; write a JSON file and a markdown table.

Stages (issue 7):

* ``sh`` — SH basis evaluation (``prt.sh.evaluate``), directions/s at orders 3, 5, 10;
  baseline: writing the same (N, C) float64 output array (the memory floor of the call).
* ``project`` — lighting projection (``prt.envmap.project``) of 1024x512 and 4096x2048
  lat-long maps at orders 3, 5, 10, in ms; baseline: one streaming read of the pixels.
* ``precompute`` — shadowed and interreflected transfer (``prt.transfer.compute``) on the
  full-resolution Stanford bunny at 256 samples per vertex, in rays/s, beside raw embreex
  OCCLUDED and INTERSECT throughput on the same rays (the precompute's own per-vertex
  directions and ray origins), cast from the same number of threads, in the same run.
* ``shade`` — ``prt.shade.shade`` at 100k and 1M vertices, order 5, scalar and per-channel
  transfer, float32 and float16: ms per frame and bytes/s over the transfer array, beside a
  parallel streaming read of the same bytes.
* ``relight`` — frames/s of a 512x512 frame of the bunny at order 5 (shade + interpolate at
  the visibility buffer), with and without PNG encoding; baseline: the shade alone.

How it measures: every figure is the median of ``--repeat`` runs after one warm-up call.
The warm-up call of each numba-compiled function includes its compilation (or the load of
its on-disk cache); the difference between that first call and the median is reported
separately as ``first_call_overhead_s`` and never enters a figure. ``ratio`` is always
"achieved / baseline" in throughput terms (for times: baseline time / measured time), so
1.0 means the stage runs as fast as its baseline.

Usage::

    python tools/bench.py [--quick] [--stages sh,project,precompute,shade,relight]
                          [--repeat 5] [-o out/bench]

``--quick`` shrinks every problem (fewer directions, no 4096x2048 map, the decimated bunny
at 64 samples, 100k vertices only, a 256x256 frame) so the suite runs in under a minute;
its figures are for smoke-testing, the README's come from a full run.
"""

import argparse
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
STAGES = ("sh", "project", "precompute", "shade", "relight")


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
        if median_s is not None:
            rec["median_s"] = median_s
            rec["runs"] = len(runs) if runs else None
        if first_s is not None and median_s is not None:
            rec["first_call_overhead_s"] = max(0.0, first_s - median_s)
        rec.update(extra)
        self.records.append(rec)
        ratio = f"  ratio {rec['ratio']:.2f} vs {baseline_name}" if "ratio" in rec else ""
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


def bench_sh(rep, quick, repeat):
    from prt import sh

    n = 65_536 if quick else 262_144
    dirs = np.random.default_rng(0).normal(size=(n, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    for order in (3, 5, 10):
        med, first, runs = timed(lambda o=order: sh.evaluate(dirs, o), repeat)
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
    from prt import envmap, exr

    sizes = [(512, 1024)] if quick else [(512, 1024), (2048, 4096)]
    with tempfile.TemporaryDirectory() as tmp:
        for h, w in sizes:
            path = Path(tmp) / f"map_{w}x{h}.exr"
            exr.write(path, _synthetic_map(h, w))
            env = envmap.load(path, layout="latlong")
            base, _, _ = timed(lambda env=env: float(np.sum(env.pixels)), repeat)
            for order in (3, 5, 10):
                med, first, runs = timed(lambda o=order, env=env: envmap.project(env, o), repeat)
                rep.add("project", f"{w}x{h} order {order}", med * 1e3, "ms", base * 1e3,
                        "np.sum(pixels)", med, first, runs, higher_is_better=False)


def _embree_scene(vertices, faces):
    from embreex import rtcore_scene
    from embreex.mesh_construction import TriangleMesh

    scene = rtcore_scene.EmbreeScene()
    TriangleMesh(scene, np.ascontiguousarray(vertices[faces], dtype=np.float32))
    return scene


def _cast(scene, origins, dirs, query, threads, chunk=1 << 16):
    """Raw embreex: ``scene.run`` over chunks from ``threads`` threads (embreex drops the GIL)."""
    def work(s):
        o, d = origins[s:s + chunk], dirs[s:s + chunk]
        if query == "OCCLUDED":
            return scene.run(o, d, query="OCCLUDED")
        return scene.run(o, d, output=1)

    with ThreadPoolExecutor(threads) as pool:
        list(pool.map(work, range(0, len(origins), chunk)))


def _precompute_rays(mesh, samples, seed):
    """The rays prt's precompute casts: per-vertex sample sets from prt.sampling, with the
    origin offset along the normal by prt.constants' scale-aware epsilon (float32)."""
    from prt import constants, sampling

    p, n = mesh.positions, mesh.normals
    diag = float(np.linalg.norm(p.max(0) - p.min(0)))
    eps = np.maximum(constants.RAY_OFFSET_FACTOR * diag,
                     constants.RAY_OFFSET_FLOOR_ULPS * constants.FLOAT32_EPS
                     * np.abs(p).max(axis=1))
    origins = np.repeat((p + eps[:, None] * n).astype(np.float32), samples, axis=0)
    dirs = np.concatenate([sampling.vertex_directions(n[v], v, samples, seed)
                           for v in range(len(p))]).astype(np.float32)
    return origins, dirs


def bench_precompute(rep, quick, repeat):
    import numba

    from prt import mesh as prt_mesh
    from prt import transfer

    path = SCENE_BUNNY if quick or not FULL_BUNNY.is_file() else FULL_BUNNY
    samples = 64 if quick else 256
    m = prt_mesh.load_mesh(path)
    bunny = prt_mesh.clean(m) if hasattr(prt_mesh, "clean") else m
    scene_mesh = transfer.single_object(bunny, albedo=(0.8, 0.8, 0.8))
    V = len(scene_mesh.positions)
    threads = numba.get_num_threads()
    origins, dirs = _precompute_rays(scene_mesh, samples, seed=0)
    n_rays = len(origins)
    emb = _embree_scene(scene_mesh.positions, scene_mesh.faces)
    name = f"{path.name} V={V}, {samples} spv"
    runs = max(1, repeat // 2)  # each run is seconds long
    occ, _, _ = timed(lambda: _cast(emb, origins, dirs, "OCCLUDED", threads), runs)
    hit, _, _ = timed(lambda: _cast(emb, origins, dirs, "INTERSECT", threads), runs)
    rep.add("precompute", f"raw embreex OCCLUDED ({name})", n_rays / occ, "rays/s")
    rep.add("precompute", f"raw embreex INTERSECT ({name})", n_rays / hit, "rays/s")
    for mode, base, base_name in (("shadowed", n_rays / occ, "raw OCCLUDED"),
                                  ("interreflected", n_rays / hit, "raw INTERSECT")):
        kw = {"bounces": 2} if mode == "interreflected" else {}
        med, first, rr = timed(lambda mode=mode, kw=kw: transfer.compute(
            scene_mesh, order=5, mode=mode, samples=samples, seed=0, **kw), runs)
        rep.add("precompute", f"{mode} order 5 ({name})", n_rays / med, "rays/s", base,
                base_name, med, first, rr, vertices=V, rays=n_rays)


def _stream_kernel():
    from numba import prange

    from prt._jit import pjit

    @pjit
    def stream(words, nchunks):
        # Parallel streaming read of a uint64 view: the bandwidth ceiling of one pass.
        n = words.shape[0]
        acc = np.zeros(nchunks, dtype=np.uint64)
        for c in prange(nchunks):
            lo = c * n // nchunks
            hi = (c + 1) * n // nchunks
            s = np.uint64(0)
            for i in range(lo, hi):
                s += words[i]
            acc[c] = s
        return acc.sum()

    return stream


def bench_shade(rep, quick, repeat):
    import numba

    from prt import shade

    stream = _stream_kernel()
    nchunks = numba.get_num_threads()
    C = 25
    light = np.random.default_rng(1).normal(size=(C, 3))
    for V in (100_000,) if quick else (100_000, 1_000_000):
        albedo = np.full((V, 3), 0.8, dtype=np.float32)
        out = np.empty((V, 3), dtype=np.float32)
        for shape in ((V, C), (V, C, 3)):
            base32 = np.random.default_rng(2).random(shape, dtype=np.float32)
            for dtype in (np.float32, np.float16):
                T = np.ascontiguousarray(base32.astype(dtype))
                words = T.reshape(-1).view(np.uint8)[: T.nbytes // 8 * 8].view(np.uint64)
                med, first, runs = timed(
                    lambda T=T, a=albedo, o=out: shade.shade(T, light, a, o), repeat)
                bmed, _, _ = timed(lambda w=words: stream(w, nchunks), repeat)
                kind = "scalar" if len(shape) == 2 else "per-channel"
                case = f"{kind} {np.dtype(dtype).name} V={V // 1000}k"
                rep.add("shade", case + " bytes/s", T.nbytes / med, "B/s", T.nbytes / bmed,
                        "streaming read", med, first, runs, ms_per_frame=med * 1e3)
                rep.add("shade", case + " ms/frame", med * 1e3, "ms")
        del base32


def bench_relight(rep, quick, repeat):
    from prt import camera, image, shade, transfer, vbuffer
    from prt import mesh as prt_mesh

    path = SCENE_BUNNY if quick or not FULL_BUNNY.is_file() else FULL_BUNNY
    size = 256 if quick else 512
    m = prt_mesh.load_mesh(path)
    bunny = prt_mesh.clean(m) if hasattr(prt_mesh, "clean") else m
    scene_mesh = transfer.single_object(bunny, albedo=(0.8, 0.8, 0.8))
    T = transfer.compute(scene_mesh, order=5, mode="unshadowed", samples=1, seed=0).coeffs
    p = scene_mesh.positions
    centre = (p.min(0) + p.max(0)) / 2
    extent = float(np.linalg.norm(p.max(0) - p.min(0)))
    cam = camera.Camera(tuple(centre + [0.0, 0.2 * extent, 1.6 * extent]), tuple(centre),
                        vfov=35.0, width=size, height=size)
    vb = vbuffer.VisibilityBuffer(cam, scene_mesh.positions, scene_mesh.faces, spp=4)
    light = np.random.default_rng(3).normal(size=(25, 3)) * 0.3
    light[0] = 3.0
    albedo = np.ascontiguousarray(scene_mesh.albedo, dtype=np.float32)
    radiance = np.empty((len(p), 3), dtype=np.float32)

    def frame():
        shade.shade(T, light, albedo, radiance)
        return vb.interpolate(radiance)

    with tempfile.TemporaryDirectory() as tmp:
        png = Path(tmp) / "frame.png"

        def frame_png():
            image.write_png(png, frame())

        smed, _, _ = timed(lambda: shade.shade(T, light, albedo, radiance), repeat)
        med, first, runs = timed(frame, repeat)
        pmed, pfirst, pruns = timed(frame_png, repeat)
    case = f"{size}x{size} V={len(p) // 1000}k order 5"
    rep.add("relight", f"frame (shade+interpolate) {case}", 1 / med, "frames/s", 1 / smed,
            "shade alone", med, first, runs)
    rep.add("relight", f"frame + PNG encode {case}", 1 / pmed, "frames/s", 1 / med,
            "frame without PNG", pmed, pfirst, pruns)


# --------------------------------------------------------------------------- output


def markdown(records, meta):
    lines = [f"prt {meta['prt_version']} on {meta['machine']}, {meta['threads']} threads, "
             f"numpy {meta['numpy']}, numba {meta['numba']}"
             + (" (--quick)" if meta["quick"] else ""), "",
             "| stage | case | figure | baseline | ratio | first-call overhead |",
             "|---|---|---|---|---|---|"]
    for r in records:
        base = f"{fmt(r['baseline'])} {r['unit']} ({r['baseline_name']})" if "baseline" in r else ""
        ratio = f"{r['ratio']:.2f}" if "ratio" in r else ""
        over = f"{r['first_call_overhead_s']:.2f} s" if "first_call_overhead_s" in r else ""
        lines.append(f"| {r['stage']} | {r['case']} | {fmt(r['value'])} {r['unit']} | {base} "
                     f"| {ratio} | {over} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="small problems, under a minute")
    ap.add_argument("--stages", default=",".join(STAGES), help="comma-separated subset")
    ap.add_argument("--repeat", type=int, default=None, help="timed runs per figure")
    ap.add_argument("-o", "--output", type=Path, default=ROOT / "out" / "bench",
                    help="folder for bench.json and bench.md")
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
            "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    rep = Report()
    t0 = time.perf_counter()
    for stage in stages:
        print(f"[{stage}]", flush=True)
        globals()[f"bench_{stage}"](rep, args.quick, repeat)
    meta["total_s"] = time.perf_counter() - t0
    write_text(args.output / "bench.json",
               json.dumps({"meta": meta, "records": rep.records}, indent=2) + "\n")
    write_text(args.output / "bench.md", markdown(rep.records, meta))
    print(f"wrote {args.output / 'bench.json'} and {args.output / 'bench.md'} "
          f"({meta['total_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
