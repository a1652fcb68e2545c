"""Image error of adaptive refinement against the independent reference tracer.

For each scene (the Cornell box, the bunny on its ground) and each mesh (the mesh as
built, adaptively refined to 2x and 4x its vertices with :mod:`prt.transfer.refine`,
and uniformly subdivided to the same vertex counts, longest edges first with the same
edge splitter), this computes the transfer, renders it with :class:`prt.render.renderer.
Renderer` at one sample per pixel centre, and compares it with the reference path
tracer (``tests/support/reference_tracer.py``: no SH, no prt code in its sampling)
shading every pixel at the same point, with the original mesh's interpolated normal.

The lighting is the scene's environment map band-limited to the transfer order (the
tracer is given exactly the SH reconstruction the PRT images use), so PRT is exact up to
its Monte Carlo and tessellation error and what remains is the error refinement
reduces. The transfer mode is ``shadowed`` (the tracer's interreflection is a random
walk of finite length, whose truncation would be an error that no tessellation
removes). The error is the relative RMSE over covered pixels, ||I - R|| / ||R||, with
the reference's own noise taken out: the tracer renders twice with independent seeds,
R1 and R2, and sum (I - R1) . (I - R2) is an unbiased estimate of ||I - E[R]||^2 (the
noise terms are independent and zero-mean), ||R1 - R2|| / sqrt(2) being the noise of one
render (the *noise floor* printed with the table).

    .venv/bin/python tools/refine_error.py [--size 96] [--spp 2048] [--samples 1024]
        [--images "docs/images/refine_{scene}.png"] [--json out/refine_error.json]
        [--vertex-transfer point,face_limit] [--unrefined-only]

``--vertex-transfer`` takes one or more vertex definitions
(:data:`prt.settings.VERTEX_TRANSFERS`), each measured against the same reference
renders; ``--unrefined-only`` measures the meshes as built only (the comparison of the
definitions, README "Vertex transfer").

The affordable defaults (96 px, 4096 reference samples per pixel, 1024 transfer rays
per vertex) take about fifteen minutes on two shared cores. The README's table is
``--samples 4096 --spp 16384 --scenes S`` for each scene (about six minutes each; at
1024 rays the transfer's own noise, ~0.2% of an image, is a floor no tessellation
removes).
"""

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from support.reference_tracer import ReferenceTracer  # noqa: E402

from prt.geometry import refine as surgery  # noqa: E402
from prt.geometry.raycast import RayScene  # noqa: E402
from prt.io import scene as scenemod  # noqa: E402
from prt.lighting import envmap  # noqa: E402
from prt.lighting.light import from_envmap  # noqa: E402
from prt.render import image  # noqa: E402
from prt.render.renderer import Renderer  # noqa: E402
from prt.render.vbuffer import VisibilityBuffer  # noqa: E402
from prt.settings import DEFAULT_VERTEX_TRANSFER, Refinement  # noqa: E402
from prt.sh.basis import evaluate  # noqa: E402
from prt.transfer.compute import compute  # noqa: E402
from prt.transfer.refine import ROUND_GROWTH, choose, refine  # noqa: E402

SCENES = ("cornell", "bunny")


def uniform(mesh, target):
    """``mesh`` subdivided towards ``target`` vertices, longest edges first (rounds of
    :data:`ROUND_GROWTH`, as refinement), with the same splitter: the baseline."""
    while mesh.positions.shape[0] < target:
        edges, _, geo = surgery.mesh_edges(mesh.positions, mesh.faces)
        length = np.linalg.norm(mesh.positions[edges[:, 0]] - mesh.positions[edges[:, 1]],
                                axis=1)
        G = int(geo.max()) + 1
        glen = np.zeros(G)
        np.maximum.at(glen, geo, length)
        V = mesh.positions.shape[0]
        budget = min(target - V, max(1, int(ROUND_GROWTH * V)))
        pick = choose(glen, np.bincount(geo, minlength=G), 0.0, budget)
        if not pick.any():
            break
        mesh, _ = surgery.split_edges(mesh, pick[geo])
    return mesh


def pixel_points(mesh, camera):
    """Hit point, interpolated unit normal and albedo at every pixel centre of the
    original mesh, and the covered-pixel mask."""
    scene = RayScene(mesh.positions, mesh.faces[:mesh.twins.n_traced])
    vb = VisibilityBuffer.trace(camera, scene, 1,
                                mesh=(mesh.positions, mesh.faces, mesh.twins))
    prim, u, v = (a.reshape(-1) for a in (vb.prim, vb.u, vb.v))
    ok = prim >= 0
    f = mesh.faces[prim[ok]]
    w = np.stack([1 - u[ok] - v[ok], u[ok], v[ok]], axis=1).astype(np.float64)

    def lerp(a):
        return np.einsum("pk,pkd->pd", w, np.asarray(a, np.float64)[f])

    n = lerp(mesh.normals)
    return lerp(mesh.positions), n / np.linalg.norm(n, axis=1, keepdims=True), \
        lerp(mesh.albedo), ok


def reference(mesh, camera, light, order, spp, seed):
    """The tracer's per-pixel radiance (covered pixels, (P, 3)) in batches."""
    P, N, A, ok = pixel_points(mesh, camera)
    tracer = ReferenceTracer(mesh.positions, mesh.faces[:mesh.twins.n_traced],
                             mesh.albedo[mesh.faces[:mesh.twins.n_traced, 0]],
                             mesh.double_sided[:mesh.twins.n_traced])

    def env(d):
        return evaluate(d, order) @ light

    out = np.empty((P.shape[0], 3))
    step = max(1, (1 << 21) // spp)
    for lo in range(0, P.shape[0], step):
        hi = min(P.shape[0], lo + step)
        out[lo:hi] = tracer.radiance(P[lo:hi], N[lo:hi], A[lo:hi], env, spp, 0,
                                     seed=seed * 1000003 + lo)
    return out, ok


def prt_image(mesh, coeffs, kind, camera, light):
    r = Renderer(camera, mesh.positions, mesh.faces, coeffs, mesh.albedo, spp=1,
                 twins=mesh.twins, kind=kind)
    return r.frame(light)


def rel_rmse(img, ref1, ref2, ok):
    """Relative RMSE of ``img`` against the noise-free reference, estimated from two
    independent renders (module docstring), and the standard error of that estimate.

    The pixels are a fixed set, so the uncertainty is the reference noise's alone: per
    pixel and channel (x - R1)(x - R2) = e^2 + e (n1 + n2) + n1 n2 has variance
    2 e^2 s^2 + s^4 for noise variance s^2, estimated by (R1 - R2)^2 / 2 (and s^4 by
    (R1 - R2)^4 / 12); e^2 by (x - (R1 + R2) / 2)^2, which overstates it by s^2 / 2
    (a conservative error bar). An estimate below zero gives 0."""
    x = img.reshape(-1, 3)[ok].astype(np.float64)
    sq = float(np.sum((x - ref1) * (x - ref2)))
    d = ref1 - ref2
    var = np.sum(2.0 * (x - 0.5 * (ref1 + ref2)) ** 2 * (d * d / 2.0) + d ** 4 / 12.0)
    norm = float(np.linalg.norm(0.5 * (ref1 + ref2)))
    e = math.sqrt(max(sq, 0.0)) / norm
    se = math.sqrt(float(var))
    # d sqrt(s) = ds / (2 sqrt(s)); an error within its noise is only bounded by sqrt(se)
    return e, (se / (2.0 * math.sqrt(sq)) / norm if sq > se else math.sqrt(se) / norm)


def _measure(mesh, st, V0, cam, light, ref, ref2, ok, args, name, pictures, suffix):
    """The rows of one vertex definition: unrefined, and (unless --unrefined-only)
    adaptive and uniform at 2x and 4x; prints them and the same-run ratios."""
    rows = {}
    base = compute(mesh, st, threads=args.threads)
    runs = [("unrefined", 1, mesh, base.coeffs, "")]
    for factor in () if args.unrefined_only else (2, 4):
        ad = refine(mesh, st.override(refine=Refinement(factor * V0, 1e-3)),
                    threads=args.threads)
        runs.append(("adaptive", factor, ad.mesh, ad.result.coeffs, ad.summary()))
        um = uniform(mesh, factor * V0)
        runs.append(("uniform", factor, um, compute(um, st, threads=args.threads).coeffs, ""))
    for method, factor, m, coeffs, summary in runs:
        img = prt_image(m, coeffs, st.kind, cam, light)
        e, se = rel_rmse(img, ref, ref2, ok)
        raw = float(np.linalg.norm(img.reshape(-1, 3)[ok] - ref) / np.linalg.norm(ref))
        rows[f"{method} {factor}x{suffix}"] = {
            "vertices": int(m.positions.shape[0]), "rel_rmse": e, "std_error": se,
            "rel_rmse_against_one_noisy_render": raw, "summary": summary,
            "vertex_transfer": st.vertex_transfer}
        if factor != 2:
            pictures.append((name, method, m, coeffs, st.kind, cam, light))
        print(f"{name:8s} {st.vertex_transfer:10s} {method:9s} {factor}x "
              f"{m.positions.shape[0]:7d} vertices rel RMSE {e:.4f} +- {se:.4f} (against one "
              f"noisy render {raw:.4f}) {summary}", flush=True)
    if not args.unrefined_only:
        u = rows[f"unrefined 1x{suffix}"]["rel_rmse"]
        for f in (2, 4):
            row = rows[f"adaptive {f}x{suffix}"]
            a = row["rel_rmse"]
            un = rows[f"uniform {f}x{suffix}"]["rel_rmse"]
            # an error below the reference's resolution: a bound at one standard error
            at_least = "" if a > row["std_error"] else "at least "
            a = max(a, row["std_error"]) if at_least else a
            print(f"{name} ({st.vertex_transfer}): {f}x vertices: unrefined / adaptive error "
                  f"{at_least}{u / a:.2f}, uniform / adaptive {at_least}{un / a:.2f}",
                  flush=True)
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=96)
    ap.add_argument("--spp", type=int, default=4096, help="reference samples per pixel")
    ap.add_argument("--samples", type=int, default=1024, help="transfer rays per vertex")
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--scenes", default=",".join(SCENES))
    ap.add_argument("--images", default=None,
                    help="write the comparison picture here ({scene} in the name: one "
                         "picture per scene)")
    ap.add_argument("--picture-size", type=int, default=256)
    ap.add_argument("--json", default=None)
    ap.add_argument("--cache", default=None,
                    help="keep the reference renders in this folder for later runs")
    ap.add_argument("--vertex-transfer", default=DEFAULT_VERTEX_TRANSFER,
                    help="comma-separated vertex definitions to measure")
    ap.add_argument("--unrefined-only", action="store_true",
                    help="measure the meshes as built only")
    args = ap.parse_args(argv)
    definitions = args.vertex_transfer.split(",")
    report, pictures = {}, []
    for name in args.scenes.split(","):
        sc = scenemod.load(ROOT / "scenes" / f"{name}.toml")
        cam = sc.camera.resized(args.size, args.size)
        st = sc.transfer.override(mode="shadowed", samples=args.samples)
        env = envmap.load(sc.lighting.envmap, sc.lighting.layout)
        light = from_envmap(env, st.order, rotation=sc.lighting.rotation).coeffs
        mesh = sc.build()
        V0 = mesh.positions.shape[0]
        t0 = time.perf_counter()
        cache = None if args.cache is None else Path(args.cache) / (
            f"{name}_{args.size}_{args.spp}.npz")
        if cache is not None and cache.is_file():
            with np.load(cache) as z:
                ref, ref2, ok = z["ref"], z["ref2"], z["ok"]
        else:
            ref, ok = reference(mesh, cam, light, st.order, args.spp, 1)
            ref2, _ = reference(mesh, cam, light, st.order, args.spp, 2)
            if cache is not None:
                cache.parent.mkdir(parents=True, exist_ok=True)
                np.savez(cache, ref=ref, ref2=ref2, ok=ok)
        noise = float(np.linalg.norm(ref - ref2) / np.linalg.norm(ref) / math.sqrt(2))
        t_ref = time.perf_counter() - t0
        rows = {}
        for vt in definitions:
            rows.update(_measure(mesh, st.override(vertex_transfer=vt), V0, cam, light,
                                 ref, ref2, ok, args, name, pictures,
                                 suffix="" if len(definitions) == 1 else f" {vt}"))
        report[name] = {"vertices": V0, "noise_floor": noise, "reference_seconds": t_ref,
                        "size": args.size, "spp": args.spp, "samples": args.samples,
                        "rows": rows}
        took = "cached" if cache is not None and t_ref < 1.0 else f"{t_ref:.0f} s"
        print(f"{name}: reference noise floor {noise:.4f} ({args.spp} spp, {took})",
              flush=True)
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(report, indent=2))
    if args.images and "{scene}" in args.images:  # one picture per scene
        for name in args.scenes.split(","):
            _picture([p for p in pictures if p[0] == name],
                     args.images.format(scene=name), 1,
                     {name: report[name]["vertices"]}, args.picture_size)
    elif args.images:
        _picture(pictures, args.images, len(args.scenes.split(",")),
                 {k: v["vertices"] for k, v in report.items()}, args.picture_size)


def _picture(pictures, path, n_rows, V0_of, size=256):
    """One row per scene: the unrefined, uniformly subdivided and adaptively refined
    renders (4x the vertices), the faces with new vertices marked orange; each row
    exposed alike (its unrefined image's mean to 18% grey)."""
    from PIL import Image, ImageDraw

    per = len(pictures) // n_rows
    tiles = []
    for r in range(n_rows):
        row = pictures[r * per:(r + 1) * per]
        scale = None
        for name, method, m, coeffs, kind, cam, light in row:
            cam = cam.resized(size, size)
            rend = Renderer(cam, m.positions, m.faces, coeffs, m.albedo, spp=4,
                            twins=m.twins, kind=kind)
            img = rend.frame(light)
            scale = 0.18 / max(float(np.mean(img)), 1e-12) if scale is None else scale
            rgb = image.to_display(img, exposure=math.log2(scale))
            label = f"{name}: {method}, {m.positions.shape[0]} vertices"
            tiles.append((rgb, label))
            if method == "adaptive":  # where the new vertices went: faces using them
                vb = rend.vbuffer
                new = m.faces >= V0_of[name]
                hit = vb.prim >= 0
                share = np.zeros(vb.prim.shape)
                share[hit] = new[vb.prim[hit]].mean(axis=1)
                tint = share.mean(axis=2)[..., None]
                marked = rgb * (1 - 0.7 * tint) + np.array([255, 120, 0]) * 0.7 * tint
                tiles.append((marked.astype(np.uint8), f"{name}: refined faces (orange)"))
    w = h = size
    per = len(tiles) // n_rows
    sheet = Image.new("RGB", (w * per, h * n_rows))
    for i, (rgb, label) in enumerate(tiles):
        tile = Image.fromarray(rgb)
        ImageDraw.Draw(tile).text((5, 5), label, fill=(255, 255, 120))
        sheet.paste(tile, ((i % per) * w, (i // per) * h))
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    sheet.save(path)


if __name__ == "__main__":
    main()
