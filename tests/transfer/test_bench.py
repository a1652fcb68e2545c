"""Benchmark (``pytest -m bench tests/transfer/test_bench.py -s``, or run this file):
the whole shadowed precompute against raw embreex OCCLUDED, and the whole
interreflected precompute (2 bounces) against raw embreex INTERSECT, on the same rays.

Both are timed in the same process on the same float32 rays (``plan.vertex_rays``),
cast in the same chunks on the same number of threads. The precompute's time includes
everything :func:`prt.transfer.compute` does: building the Embree scene, generating the
directions, casting, the SH projection and (interreflected) the bounce rows and the
bounces; the report also gives the ratio without the
one-off Embree BVH build. Target (issue 4): the precompute sustains >= 0.8 of raw.
"""

import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from prt.geometry import mesh as meshmod
from prt.geometry import normals
from prt.geometry.raycast import RayScene, default_threads
from prt.geometry.world import SceneMesh
from prt.settings import TransferSettings
from prt.transfer import compute as transfer
from prt.transfer import plan

DATA = Path("/work/shared/data/meshes")
CASES = [("bunny_lowres.ply", 256), ("bunny_lowres.ply", 4096), ("stanford-bunny.obj", 64),
         ("stanford-bunny.obj", 256)]


def load(name):
    v, f = meshmod.load_mesh(DATA / name)
    v, f, _ = meshmod.clean(v, f)
    return SceneMesh(v, normals.vertex_normals(v, f), f, np.full(v.shape, 0.8, np.float32),
                     np.zeros(len(v), np.int32), np.zeros(len(f), bool))


def raw_rate(mesh, O, D, chunk, threads, query="OCCLUDED"):
    """Rays/s of bare embreex calls (OCCLUDED, or INTERSECT with full hit output, as
    the interreflected mode needs) over the given rays (scene prebuilt)."""
    rs = RayScene(mesh.positions, mesh.faces, threads=1)
    scene = rs._scene  # the bare embreex scene: no validation, no casts
    starts = range(0, O.shape[0], chunk)

    def one(s):
        if query == "OCCLUDED":
            return scene.run(O[s:s + chunk], D[s:s + chunk], query="OCCLUDED")
        return scene.run(O[s:s + chunk], D[s:s + chunk], output=1)

    t = time.perf_counter()
    with ThreadPoolExecutor(threads) as ex:
        list(ex.map(one, starts))
    return O.shape[0] / (time.perf_counter() - t)


def measure(name, samples, threads=None, repeats=5, mode="shadowed"):
    threads = threads or default_threads()
    mesh = load(name)
    V = mesh.positions.shape[0]
    # compile / load the kernels
    transfer.compute(mesh, TransferSettings(order=5, mode=mode, samples=4, seed=0))
    O, D = plan.vertex_rays(mesh, 0, V, samples, seed=0)
    per_chunk = plan.chunk_vertices(V, samples)
    t = time.perf_counter()
    RayScene(mesh.positions, mesh.faces)
    bvh = time.perf_counter() - t
    raw, full, no_bvh = [], [], []
    query = "OCCLUDED" if mode == "shadowed" else "INTERSECT"
    settings = TransferSettings(order=5, mode=mode, samples=samples, seed=0,
                                bounces=2 if mode == "interreflected" else None)
    for _ in range(repeats):  # interleaved pairs: the machine is shared, load drifts
        raw.append(raw_rate(mesh, O, D, per_chunk * samples, threads, query))
        res = transfer.compute(mesh, settings, threads=threads)
        full.append(res.rays / res.seconds)
        no_bvh.append(res.rays / (res.seconds - bvh))
    raw, full, no_bvh = np.array(raw), np.array(full), np.array(no_bvh)
    # the median of the paired ratios resists load spikes that hit one side of a pair
    return dict(mesh=name, mode=mode, raw_query=query, V=V, samples=samples,
                threads=threads, rays=V * samples,
                raw=float(np.median(raw)), precompute=float(np.median(full)),
                ratio=float(np.median(full / raw)), bvh=bvh,
                ratio_no_bvh=float(np.median(no_bvh / raw)))


def report(r):
    return (f"{r['mesh']:>20} {r['mode']:>14} V={r['V']:>6} S={r['samples']:>5} "
            f"threads={r['threads']} rays={r['rays'] / 1e6:6.2f}M  "
            f"raw {r['raw_query']} {r['raw'] / 1e6:6.2f} M/s  "
            f"precompute {r['precompute'] / 1e6:6.2f} M/s  ratio {r['ratio']:.2f}  "
            f"(BVH build {r['bvh'] * 1e3:.0f} ms; ratio without it {r['ratio_no_bvh']:.2f})")


@pytest.mark.bench
@pytest.mark.parametrize("mode", ["shadowed", "interreflected"])
@pytest.mark.parametrize(("name", "samples"), CASES)
def test_precompute_keeps_up_with_raw_embree(name, samples, mode):
    if not (DATA / name).is_file():
        pytest.skip(f"{DATA / name} not available")
    r = measure(name, samples, mode=mode)
    print(report(r))
    # "sustains": the steady-state rate, i.e. without the one-off BVH build, which is
    # 7-14% of the shortest (0.2 s) case here and vanishes on long runs
    assert r["ratio_no_bvh"] >= 0.8


if __name__ == "__main__":
    for name, samples in CASES:
        for mode in ("shadowed", "interreflected"):
            print(report(measure(name, samples, mode=mode)), flush=True)
    sys.exit(0)
