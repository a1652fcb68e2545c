"""The ``cpca`` stage of tools/bench.py: clustered-PCA compression of transfer.

For the shipped bunny and armadillo (coloured diffuse, interreflected order 5) and their
glossy scenes (coloured glossy matrices, interreflected order 5), each compressed at a
few (K, N): transfer memory against the uncompressed transfer, the fit's time, the
rendered-radiance error relative to the uncompressed render under lightings the fit never
saw (the fit uses no lighting at all: both shipped environment maps and a rotation of
each; glossy matrices are fitted in the default radiance metric, which weights them by
the scene's materials), and the shading time paired run by run against the uncompressed kernel (for
glossy: the transferred-radiance stage and the whole frame), with the cost model (bytes
read and multiply-adds per vertex per frame) beside it. Also prints the README table.
"""

import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

#: (scene, label, (K, N[, "shared"]) grid); the quick run takes the first two of each grid
#: and the first variable-rate and the first shared entry (:func:`_quick`): a float N is
#: ``--error N`` (each cluster's relative RMS error); "shared" is ``--share-channels
#: --float16-basis`` (glossy only), "f16 basis" ``--float16-basis`` alone; both with
#: float16 weights.
CASES = (("bunny.toml", "bunny diffuse",
          ((64, 8), (128, 8), (128, 8, "f16 basis"), (64, 8, "f16 basis"),
           (128, 6, "f16 basis"), (64, 0.005))),
         ("armadillo.toml", "armadillo diffuse",
          ((64, 8), (128, 8), (256, 8, "f16 basis"), (256, 12, "f16 basis"),
           (128, 12, "f16 basis"), (128, 11, "f16 basis"), (96, 0.012, "f16 basis"),
           (128, 0.012, "f16 basis"))),
         ("bunny_glossy.toml", "bunny glossy",
          ((64, 8), (32, 4), (128, 8, "shared"), (96, 8, "shared"), (128, 10, "shared"),
           (160, 8, "shared"))),
         ("armadillo_glossy.toml", "armadillo glossy",
          ((64, 8), (128, 8, "shared"), (160, 8, "shared"), (128, 10, "shared"),
           (96, 16, "shared"), (128, 14, "shared"), (80, 18, "shared"), (64, 21, "shared"))))

#: The refit/assign rounds of a glossy fit (``--max-iterations``): a fit of the 1875- or
#: 625-float matrix rows to convergence takes 5 to 20 minutes on the shared machine; the
#: error never rises from round to round, so a capped fit is only less tight.
GLOSSY_ITERATIONS = 25

#: The refit/assign rounds of a glossy fit in the quick run (a smoke test, not a figure).
QUICK_ITERATIONS = 3


def _quick(grid):
    """The entries of ``grid`` a quick run takes: the first two, the first variable-rate
    one (a float N) and the first shared one."""
    rate = [g for g in grid if isinstance(g[1], float)][:1]
    shared = [g for g in grid if g[2:] == ("shared",)][:1]
    return [g for i, g in enumerate(grid) if i < 2 or g in rate + shared]


#: A rotation of each map the scene does not use (Euler degrees, X then Y then Z).
ROTATION = (30.0, 110.0, 0.0)


def _lightings(order):
    """(name, (C, 3) coefficients): every shipped map, and each rotated by ROTATION."""
    from prt.geometry import rotation
    from prt.lighting import envmap
    from prt.sh.rotation import rotation_matrix

    R = rotation_matrix(rotation.from_spec({"euler": list(ROTATION)}), order)
    out = []
    for path in sorted((ROOT / "scenes" / "envmaps").glob("*.exr")):
        L = envmap.project(envmap.load(path), order)
        out += [(path.stem, L), (f"{path.stem} rotated", R @ L)]
    return out


def _error(img, ref, covered):
    """Relative RMS of img - ref over the covered pixels."""
    d = (img - ref)[covered]
    return float(np.sqrt((d ** 2).mean() / (ref[covered] ** 2).mean()))


def _cost(c, kind, V, C, G):
    """Bytes read (glossy: also each tile lane's output offset, 8 B, and the tiles'
    padding) and multiply-adds per vertex per frame, compressed (amortising the
    per-cluster products over the vertices) and uncompressed, for the rows compressed:
    the diffuse vector rows, or the glossy matrices."""
    from prt.kinds import registry

    rows = c.matrix if G else c
    n = G if G else V
    K, N = rows.clusters, rows.components
    D = rows.means.shape[1]
    outputs = 3 * C if G else 3  # transferred radiance (C, 3), or radiance (3,)
    wbytes = 4  # the weights as the kernel reads them: float32, decoded once at load
    per_cluster = K * (N + 1) * (D * 4) / n  # reading means and components, amortised
    plain = C * C * 3 if G else D  # M L: C*C multiply-adds per channel
    if G:  # the packed tiles: weights (padding lanes too), each lane's output offset
        rows = registry.get(c.kind).pack(c).matrix
        per_row = (rows.tiled.weights.nbytes + rows.offsets.nbytes
                   + rows.tiled.cluster.nbytes) / n
    else:  # a diffuse frame reads the tiles in slot order (a cluster per 32 rows)
        per_row = N * wbytes
    # the diffuse kinds also read the albedo and write the radiance: 24 B per vertex
    return {"bytes_plain": (C * C * kind.channels if G else D) * 4 + (0 if G else 24),
            "macs_plain": plain,
            "bytes_cpca": per_row + per_cluster + (0 if G else 24),
            "macs_cpca": N * outputs + K * (N + 1) * (3 * C * C if G else D) / n}


def _ranks(c):
    """The per-cluster component counts of a variable-rate fit, as text."""
    rows = getattr(c, "matrix", c)
    return (f"{rows.ranks.min()}..{rows.ranks.max()}, mean "
            f"{rows.stored_weights / max(rows.cluster.size, 1):.1f}")


def _timings(rep, name, repeat, P, c, ref, r, light, albedo, size):
    """The paired timings of compressed ``c`` against packed ``P``: a dict of ratios
    (uncompressed time / compressed time). Diffuse: the ``shade`` call in the order a
    frame shades (``slots=True``: the tiles' slot order, as a Renderer does) and in
    vertex order, each with numba's threads and with one, at mesh size and at 1M
    vertices (keys ``frame``, ``frame_one``, ``vertex``, ``vertex_one``, ``big``,
    ``big_cpu``, ``big_vertex``, ``bound``). Glossy: the transferred-radiance stage and
    the whole frame (``ML``, ``frame``)."""
    from bench import paired

    from prt.kinds import registry
    from prt.shading.shade import prepare, shade

    ck = registry.get(c.kind)
    c = ck.pack(c)  # once per load, as a Renderer does
    pc = prepare(c, c.kind)  # the compressed kind's PackedTransfer, as P is the plain one's
    if not P.kind.per_pixel:
        out = np.empty((len(albedo), 3), np.float32)
        albedo_s, out_s = _slot_arrays(pc, albedo)
        n = _calls(len(albedo))

        def plain():
            return [shade(P, light, albedo, out) for _ in range(n)]

        orders = {"frame": lambda: [shade(pc, light, albedo_s, out_s, slots=True)
                                    for _ in range(n)],
                  "vertex": lambda: [shade(pc, light, albedo, out) for _ in range(n)]}
        speed = {}
        for order, fn in orders.items():
            bmed, med, _, runs, ratio, pr = paired(plain, fn, repeat)
            one = _single_thread(lambda fn=fn: paired(plain, fn, repeat))
            rep.add("cpca", f"{name}: shade in {order} order (one call; timed {n} in a row)",
                    med * 1e3 / n, "ms", bmed * 1e3 / n,
                    "uncompressed packed shade (paired)", med / n, None,
                    [t / n for t in runs], higher_is_better=False, pair_ratio=ratio,
                    pair_ratios=pr, one_thread_pair_ratio=one[4],
                    one_thread_pair_ratios=one[5])
            print(f"  {name}, {order} order, at mesh size, one thread: "
                  f"{one[1] / n * 1e6:.1f} us against {one[0] / n * 1e6:.1f} us, speed-up "
                  f"{one[4]:.2f}x (pairs {min(one[5]):.2f}-{max(one[5]):.2f})")
            speed[order], speed[order + "_one"] = ratio, one[4]
        speed.update(_tiled_ratio(rep, name, repeat, P, c, light))
        return speed
    pk = P.kind
    LT, LT2 = pk.transferred(P.data, light), ck.transferred(c, light)
    bmed, med, _, runs, ratio, pr = paired(lambda: pk.transferred(P.data, light, LT),
                                           lambda: ck.transferred(c, light, LT2), repeat)
    rep.add("cpca", f"{name}: transferred radiance", med * 1e3, "ms", bmed * 1e3,
            "uncompressed M L (paired)", med, None, runs, higher_is_better=False,
            pair_ratio=ratio, pair_ratios=pr)
    img = np.empty((size, size, 3), np.float32)
    fb, fm, _, fr, fratio, fpr = paired(lambda: ref.frame(light, out=img),
                                        lambda: r.frame(light, out=img), repeat)
    rep.add("cpca", f"{name}: whole frame {size}x{size}", fm * 1e3, "ms", fb * 1e3,
            "uncompressed frame (paired)", fm, None, fr, higher_is_better=False,
            pair_ratio=fratio, pair_ratios=fpr)
    return {"ML": ratio, "frame": fratio}


def _slot_arrays(pc, albedo):
    """The albedo in the slot order of PackedTransfer ``pc`` (padding 0), and a radiance
    array of that order: what a Renderer makes once."""
    albedo_s = np.zeros((pc.n_slots, 3), np.float32)
    albedo_s[pc.slot_of] = albedo
    return albedo_s, np.empty_like(albedo_s)


def _single_thread(fn):
    """fn() with numba's kernels on one thread: the kernels' own per-vertex cost, free of
    the thread start-up and of the other processes that take the second core's slices."""
    import numba

    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        return fn()
    finally:
        numba.set_num_threads(threads)


def _calls(V, work=2_000_000):
    """How many shading calls of V vertices to time in a row: about ``work`` vertices, a
    timing long enough (some ms) for the clock and the scheduler's slices."""
    return max(1, work // max(V, 1))


def _tiled_ratio(rep, name, repeat, P, c, light, V=1_000_000):
    """Shading paired at ~1M vertices (the mesh's transfer repeated, its compressed form
    with the same clusters): where the uncompressed kernel is bound by memory, not by
    the caches a 20k-vertex transfer fits in. Returns the ratios (``big``: frame order,
    ``big_cpu`` its CPU-second ratio, ``big_vertex``: vertex order) and ``bound``, each
    kernel's percentage of its memory bound."""
    import dataclasses

    from bench import paired

    from prt.kinds import registry
    from prt.shading.shade import prepare, shade

    reps = -(-V // P.n_vertices)
    T = np.tile(P.unpack(), (reps,) + (1,) * (P.unpack().ndim - 1))
    big = registry.get(c.kind).pack(dataclasses.replace(  # packed anew: its own weights
        c, cluster=np.tile(c.cluster, reps), weights=np.tile(c.weights, (reps, 1)),
        stacked=None, tiled=None))
    pbig = prepare(big, big.kind)
    Pb = prepare(T)
    albedo = np.full((len(T), 3), 0.5, np.float32)
    out = np.empty((len(T), 3), np.float32)
    albedo_s, out_s = _slot_arrays(pbig, albedo)

    def plain():
        shade(Pb, light, albedo, out)

    def frame():
        shade(pbig, light, albedo_s, out_s, slots=True)

    bmed, med, _, runs, ratio, pr = paired(plain, frame, repeat)
    # CPU seconds of all threads too: blind to the slices other processes take, which
    # turn the wall times of parallel kernels into multiples of the scheduler's tick
    cpu = paired(plain, frame, repeat, clock=time.process_time)
    vertex = paired(plain, lambda: shade(pbig, light, albedo, out), repeat)
    # the memory bound, in the same run: a copy of as many bytes as the uncompressed
    # kernel reads, which reads and writes each byte once
    src = np.ones(Pb.nbytes // 4, np.float32)
    dst = np.empty_like(src)
    cmed, _, _, _, _, _ = paired(lambda: np.copyto(dst, src), lambda: None, repeat)
    bandwidth = 2 * src.nbytes / cmed  # bytes per second
    t = big.frame_tiles()
    moved = {"plain": Pb.nbytes + 2 * out.nbytes,  # transfer + albedo + radiance
             # frame order: the tiles' clusters and weights, albedo and radiance by slot
             "cpca": t.cluster.nbytes + t.weights.nbytes + 2 * out_s.nbytes}
    bound = {k: 100 * b / bandwidth / s for (k, b), s in zip(moved.items(), (bmed, med),
                                                            strict=True)}
    rep.add("cpca", f"{name}: shade in frame order, tiled to V={len(T)}", med * 1e3, "ms",
            bmed * 1e3, "uncompressed packed shade (paired)", med, None, runs,
            higher_is_better=False, pair_ratio=ratio, pair_ratios=pr, cpu_pair_ratio=cpu[4],
            vertex_order_pair_ratio=vertex[4], copy_GBps=bandwidth / 1e9,
            bytes_per_vertex={k: b / len(T) for k, b in moved.items()},
            percent_of_memory_bound=bound)
    print(f"  {name} at V={len(T)}: copy {bandwidth / 1e9:.2f} GB/s; bytes per vertex "
          f"plain {moved['plain'] / len(T):.0f}, compressed {moved['cpca'] / len(T):.0f}; "
          f"each kernel at {bound['plain']:.0f}% / {bound['cpca']:.0f}% of its memory bound; "
          f"speed-up {ratio:.2f}x wall, {cpu[4]:.2f}x CPU seconds (vertex order "
          f"{vertex[4]:.2f}x)")
    return {"big": ratio, "big_cpu": cpu[4], "big_vertex": vertex[4], "bound": bound}


def _case(rep, scene, label, grid, quick, repeat, size, table):
    from prt.compress.transfer import compress
    from prt.io import scene as scenemod
    from prt.kinds import registry
    from prt.render.renderer import Renderer
    from prt.shading.shade import prepare
    from prt.transfer.compute import compute

    sc = scenemod.load(ROOT / "scenes" / scene)
    mesh = sc.build()
    st = sc.transfer.override(samples=64) if quick else sc.transfer
    res = compute(mesh, st)
    T, kind = res.coeffs, res.kind
    V, C = len(mesh.positions), st.order ** 2
    G = int(T.matrix.shape[0]) if hasattr(T, "matrix") else 0
    lights = _lightings(st.order)
    cam = sc.camera.resized(size, size)
    P = prepare(T, kind)
    extra = {"normals": mesh.normals} if G else {}
    ref = Renderer(cam, mesh.positions, mesh.faces, P, mesh.albedo, spp=2,
                   twins=mesh.twins, **extra)
    covered = ref.vbuffer.alpha > 0
    refs = [ref.frame(L) for _, L in lights]
    albedo = np.ascontiguousarray(mesh.albedo)
    for K, N, *shared in _quick(grid) if quick else grid:
        for weights in ("float32", "float16"):
            if weights == "float16" and (K, N) != grid[min(1, len(grid) - 1)] and not shared:
                continue  # float16 weights at one (K, N) per case, and when shared
            if shared and weights == "float32":
                continue
            t0 = time.perf_counter()
            rate = isinstance(N, float)
            c = compress(T, kind, K, None if rate else N, seed=0, weights=weights,
                         error=N if rate else None,
                         share_channels=shared == ["shared"],
                         basis="float16" if shared else "float32", albedo=mesh.albedo,
                         **({"max_iterations": QUICK_ITERATIONS if quick
                             else GLOSSY_ITERATIONS} if G else {}))
            if shared:
                weights += ", shared f16 basis" if shared[0] == "shared" else f", {shared[0]}"
            fit_s = time.perf_counter() - t0
            r = Renderer(cam, mesh.positions, mesh.faces, c, mesh.albedo, spp=2,
                         twins=mesh.twins, **extra)
            errs = [_error(r.frame(L), want, covered)
                    for (_, L), want in zip(lights, refs, strict=True)]
            cost = _cost(c, registry.get(c.kind), V, C, G)
            Nname = f"E={N:g} (N {_ranks(c)})" if rate else f"N={N}"
            name = f"{label} V={V}{f' G={G}' if G else ''}, K={K} {Nname} {weights}"
            rep.add("cpca", f"{name}: transfer memory", c.nbytes / 2 ** 20, "MiB",
                    T.nbytes / 2 ** 20, "uncompressed", higher_is_better=False,
                    fit_s=fit_s, errors=errs, **cost)
            rep.add("cpca", f"{name}: max image error under {len(lights)} unseen "
                    "lightings", 100 * max(errs), "%")
            speed = _timings(rep, name, repeat, P, c, ref, r, lights[0][1], albedo, size)
            table.append((label, V, G, K, N, weights, T.nbytes, c.nbytes,
                          T.nbytes / c.nbytes, fit_s, errs, speed, cost, c))


def run(rep, quick, repeat, cases=None):
    """Measure ``cases`` (default :data:`CASES`; e.g. ``CASES[:2]``, the diffuse ones)."""
    size = 96 if quick else 192
    table = []
    for scene, label, grid in CASES if cases is None else cases:
        _case(rep, scene, label, grid, quick, repeat, size, table)
    print("\n" + markdown(table, [n for n, _ in _lightings(5)]))


def markdown(table, light_names):
    """The README table of :func:`run`'s measurements."""
    lines = ["| transfer | K | N | weights | file transfer MiB (ratio) | fit s | image error "
             f"% (max; mean over {', '.join(light_names)}) | shade speed-up (paired) | "
             "bytes / MACs per vertex, compressed vs plain |",
             "|---|---|---|---|---|---|---|---|---|"]
    for (label, V, G, K, N, weights, plain, packed, ratio_mem, fit_s, errs, speed, cost,
         c) in table:
        sp = (f"M L {speed['ML']:.2f}x, frame {speed['frame']:.2f}x" if G else
              f"{speed['frame']:.2f}x (one thread {speed['frame_one']:.2f}x; vertex order "
              f"{speed['vertex']:.2f}x, one thread {speed['vertex_one']:.2f}x); at 1M "
              f"vertices {speed['big']:.2f}x ({speed['big_cpu']:.2f}x CPU s; vertex order "
              f"{speed['big_vertex']:.2f}x; {speed['bound']['plain']:.0f}% / "
              f"{speed['bound']['cpca']:.0f}% of the memory bound)")
        rel = getattr(c, "matrix", c).relative_error
        Ncell = f"E = {N:g}: {_ranks(c)}" if isinstance(N, float) else N
        lines.append(
            f"| {label} (V={V}{f', G={G}' if G else ''}) | {K} | {Ncell} | {weights} | "
            f"{plain / 2**20:.2f} -> {packed / 2**20:.2f} ({ratio_mem:.1f}x) | {fit_s:.1f} | "
            f"{100 * max(errs):.2f}; {100 * float(np.mean(errs)):.2f} (fit {100 * rel:.2f}) | "
            f"{sp} | {cost['bytes_cpca']:.0f} B, {cost['macs_cpca']:.0f} vs "
            f"{cost['bytes_plain']} B, {cost['macs_plain']} |")
    return "\n".join(lines)


if __name__ == "__main__":
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from bench import Report

    run(Report(), "--quick" in sys.argv, 5,
        CASES[:2] if "--diffuse" in sys.argv else CASES[2:] if "--glossy" in sys.argv else None)
