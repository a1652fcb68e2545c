"""``prt render``: one image of a precomputed scene under an environment map.

Scene (camera, lighting) + transfer file -> SH lighting (projected from the map, rotated in
SH space) -> ``prt.render.Renderer`` -> PNG (exposure, tone map, sRGB) or EXR (linear
float32). The helpers here are shared with ``prt relight``.
"""

import logging
import re
from pathlib import Path

import numpy as np

from prt.cli import add_command
from prt.errors import PrtError
from prt.image import TONEMAPS

log = logging.getLogger("prt")

_LAYOUTS = ("latlong", "angular")


def add_view_options(p):
    """Flags shared by ``render`` and ``relight``: transfer, camera, display."""
    p.add_argument("scene", metavar="SCENE.toml", help="scene file (camera, lighting)")
    p.add_argument("--transfer", "-t", required=True, metavar="T.npz",
                   help="transfer file written by 'prt precompute'")
    p.add_argument("--layout", choices=_LAYOUTS, default=None,
                   help="layout of --envmap; default: the scene's, else guessed")
    p.add_argument("--rotate", metavar="SPEC", default=None,
                   help="extra lighting rotation after the scene's: euler:X,Y,Z (degrees), "
                        "quat:W,X,Y,Z or axis:X,Y,Z,DEG")
    p.add_argument("--size", metavar="WxH", default=None,
                   help="image size in pixels; default: the scene camera's")
    p.add_argument("--spp", type=int, default=4,
                   help="visibility samples per pixel (a square gives a stratified grid)")
    p.add_argument("--exposure", type=float, default=0.0, help="PNG exposure in stops")
    p.add_argument("--tonemap", choices=TONEMAPS, default="none",
                   help="PNG tone map (none clips at 1)")
    p.add_argument("--window", metavar="SPEC", default="none",
                   help="SH ringing window on the lighting: none, hann[:W], lanczos[:W], "
                        "heat:T or auto (see 'prt light')")
    p.add_argument("--background", default=None, metavar="KIND",
                   help="envmap (the map itself), sh (its SH reconstruction), transparent "
                        "(PNG alpha = coverage), black, white, grey or R,G,B linear; "
                        "default: envmap")


def parse_size(text):
    """``WxH`` -> (W, H) positive ints."""
    m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", str(text))
    if not m or not (1 <= int(m[1]) <= 16384 and 1 <= int(m[2]) <= 16384):
        raise PrtError(f"--size must be WxH with 1..16384 pixels each, e.g. 512x512, got "
                       f"{text!r}")
    return int(m[1]), int(m[2])


def load_view(args):
    """Scene, camera (resized by --size), transfer data, and the renderer, from the flags."""
    from prt import scene as scenemod
    from prt import transferfile
    from prt.render import Renderer

    sc = scenemod.load(args.scene)
    if sc.camera is None:
        raise PrtError(f"{sc.path}: no [camera] table; a scene to render needs one")
    camera = sc.camera
    if args.size is not None:
        camera = camera.resized(*parse_size(args.size))
    if not 1 <= args.spp <= 256:
        raise PrtError(f"--spp must be in 1..256, got {args.spp}")
    data = transferfile.load(args.transfer)
    if data.scene_hash != sc.hash:
        # The transfer carries its own geometry, so the image is still consistent; only the
        # camera and lighting come from the (edited) scene.
        log.warning("%s was computed from another version of %s (scene hash differs); "
                    "rendering the transfer's own geometry", args.transfer, sc.path)
    log.info("%s: %d vertices, %d faces, %s transfer, order %d, %s", args.transfer,
             data.positions.shape[0], data.faces.shape[0], data.mode, data.order,
             data.coeffs.dtype)
    renderer = Renderer.from_transfer(data, camera, spp=args.spp)
    return sc, camera, data, renderer


def envmap_paths(args, sc):
    """The --envmap paths, else the scene's [lighting] envmap; (paths, layout)."""
    given = getattr(args, "envmap", None)
    if isinstance(given, str):
        given = [given]
    if given:
        return [Path(p) for p in given], args.layout
    if sc.lighting is None:
        raise PrtError(f"{sc.path}: no [lighting] table; give --envmap")
    return [sc.lighting.envmap], args.layout or sc.lighting.layout


def lighting_rotation(args, sc):
    """Scene rotation, then --rotate: q = q_cli * q_scene, (4,) unit quaternion."""
    from prt import rotation

    q = np.array([1.0, 0.0, 0.0, 0.0])
    if sc.lighting is not None:
        q = rotation.quat_normalize(sc.lighting.rotation)
    if args.rotate is not None:
        q = rotation.quat_mul(rotation.parse(args.rotate), q)
    return q


def project_lights(args, maps, order):
    """SH radiance coefficients (M, C, 3) of the maps at ``order``, windowed per --window."""
    from prt import envmap
    from prt import window as windows

    kind, param = windows.parse(args.window)
    out = []
    for m in maps:
        coeffs, _ = windows.window(envmap.project(m, order), kind, param)
        out.append(coeffs)
    return np.stack(out)


def background_of(args, maps):
    from prt.render import Background

    return Background.parse(args.background or "envmap", envmaps=tuple(maps))


def register(subparsers):
    p = add_command(
        subparsers, "render", help="render an image of a precomputed scene",
        description="Render a precomputed scene (prt precompute) under an HDR environment map: "
                    "the map is projected to SH at the transfer's order, rotated in SH space, "
                    "and dotted with each vertex's transfer. PNG output is exposed, tone "
                    "mapped and sRGB-encoded; EXR output is linear float32 radiance.",
        examples=["prt render scenes/bunny.toml --transfer out/bunny.npz -o out/bunny.png",
                  "prt render scenes/bunny.toml -t out/bunny.npz -o out/bunny.exr "
                  "--envmap grace.exr --rotate euler:0,90,0",
                  "prt render scenes/bunny.toml -t out/bunny.npz -o b.png --size 128x96 "
                  "--exposure -1 --tonemap aces --background sh"])
    add_view_options(p)
    p.add_argument("--envmap", metavar="MAP", default=None,
                   help="environment map (.exr/.hdr) instead of the scene's")
    p.add_argument("--dither", action="store_true", help="dither the 8-bit PNG output")
    p.add_argument("-o", "--output", required=True, metavar="IMAGE",
                   help="image to write: .png (display) or .exr (linear radiance)")
    p.set_defaults(func=run)
    return p


def run(args):
    import time

    from prt import envmap, image

    out = Path(args.output)
    if out.suffix.lower() not in (".png", ".exr"):
        raise PrtError(f"-o {str(out)!r}: output must end in .png or .exr")
    if out.is_dir():
        raise PrtError(f"-o {str(out)!r} is a folder; give an image file name")
    t0 = time.perf_counter()
    sc, camera, data, renderer = load_view(args)
    q = lighting_rotation(args, sc)
    paths, layout = envmap_paths(args, sc)
    env = envmap.load(paths[0], layout=layout)
    bg = background_of(args, [env])
    light = project_lights(args, [env], data.order)[0]
    t1 = time.perf_counter()
    img = renderer.frame(light, rotation=q, background=bg)
    t2 = time.perf_counter()
    alpha = renderer.vbuffer.alpha if bg.kind == "transparent" else None
    image.save(out, img, exposure=args.exposure, tonemap=args.tonemap, dither=args.dither,
               alpha=alpha)
    tm = renderer.timings
    log.info("setup %.0f ms (scene, transfer, visibility buffer, projection); frame %.1f ms "
             "(shade %.2f, background %.2f, interpolate %.2f)", 1e3 * (t1 - t0),
             1e3 * (t2 - t1), tm["shade"], tm["background"], tm["interpolate"])
    if not args.quiet:
        print(f"prt render: {camera.width}x{camera.height}, {renderer.vbuffer.spp} spp, "
              f"{data.mode} order {data.order} -> {out}")
    return 0
