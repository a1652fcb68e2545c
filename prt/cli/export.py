"""``prt export``: a precomputed mesh as glTF 2.0 binary (``.glb``), its vertex colours baked
under one lighting, optionally with its SH transfer as vertex attributes (docs/GLTF.md).

Transfer file (mesh, albedo, transfer) + lighting (an environment map projected at the
transfer's order, or a ``prt light`` file; rotated) -> view-independent per-vertex
radiance (:mod:`prt.shading.bake`) -> ``_PRT_RADIANCE`` as it is, and ``COLOR_0`` in
linear RGB, scaled by 2**exposure and clipped to [0, 1] (glTF's range for a colour; no
tone map, no sRGB) -> :mod:`prt.io.gltf`.
"""

import argparse
import logging
from pathlib import Path
from typing import Any

import numpy as np

import prt
from prt.cli import viewing
from prt.cli.options import Subparsers, add_command, check_output

log = logging.getLogger("prt")

#: ``prt export --help``: the help line, the description and the examples.
USAGE = r"""export a precomputed mesh as glTF 2.0 (.glb)

Write the transfer file's mesh (positions, normals, triangles) as a binary glTF file with
COLOR_0 baked under one lighting: each vertex's outgoing radiance, in linear RGB (glTF's
rule for vertex colours; no tone map, no sRGB), times 2**--exposure and clipped to [0, 1]
(the range glTF allows; a warning says how many values were clipped). The unclipped
radiance is always stored too, as the attribute _PRT_RADIANCE. The lighting is --envmap MAP
(projected at the transfer's order, --window applied), a light file from 'prt light'
(--light), or the [lighting] of --scene; --rotate turns it as in 'prt render'. For glossy
transfer the colour is the view-independent diffuse reflection (the highlights depend on
the viewer). --sh also stores the transfer as vertex attributes _PRT_SH0, _PRT_SH1, ...
(four floats each) and the albedo as _PRT_ALBEDO, for relighting in a shader; the SH
convention is in the primitive's extras (docs/GLTF.md).

examples:
  prt export out/bunny.npz --envmap scenes/envmaps/grace.exr -o out/bunny.glb
  prt export out/bunny.npz --light out/grace.json --sh -o out/bunny_sh.glb
  prt export out/bunny.npz --scene scenes/bunny.toml --rotate euler:0,90,0 -o b.glb
"""


def register(subparsers: Subparsers) -> argparse.ArgumentParser:
    p = add_command(subparsers, "export", USAGE)
    p.add_argument("transfer", metavar="T.npz", help="transfer file written by 'prt precompute'")
    p.add_argument("-o", "--output", required=True, metavar="MODEL.glb",
                   help="glTF binary file to write (.glb)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--envmap", metavar="MAP", default=None,
                   help="environment map (.exr/.hdr) to bake under")
    g.add_argument("--light", metavar="LIGHT.json", default=None,
                   help="SH lighting written by 'prt light' (its rotation and window are "
                        "already applied; --rotate adds to them)")
    p.add_argument("--scene", metavar="SCENE.toml", default=None,
                   help="take the lighting from this scene's [lighting] (map, layout, "
                        "rotation) when --envmap is not given (with --envmap: its rotation)")
    viewing.add_lighting_options(p)
    p.add_argument("--exposure", type=float, default=0.0,
                   help="scale COLOR_0 by 2**STOPS before clipping it to [0, 1] (linear; "
                        "_PRT_RADIANCE is never scaled)")
    p.add_argument("--sh", action="store_true",
                   help="also store the SH transfer (_PRT_SH0, ...) and albedo (_PRT_ALBEDO)"
                        " as vertex attributes")
    p.set_defaults(func=run)
    return p


def _lighting(args, data):
    """(C, 3) float64 radiance coefficients at the transfer's order, and their record
    for the extras."""
    from prt.errors import PrtError
    from prt.geometry import rotation
    from prt.io import lightfile
    from prt.io import scene as scenemod
    from prt.lighting import envmap
    from prt.render.renderer import fit_order
    from prt.sh.rotation import rotate

    C = data.order ** 2
    q = rotation.parse(args.rotate) if args.rotate else np.array([1.0, 0.0, 0.0, 0.0])
    if args.light is not None:
        if args.scene is not None:
            raise PrtError("give --light or --scene, not both (a light file is already "
                           "rotated and windowed)")
        if args.window.strip().lower() != "none" or args.layout is not None:
            raise PrtError(f"--{'window' if args.layout is None else 'layout'} applies to "
                           "--envmap; a light file is already projected and windowed")
        light = lightfile.load(args.light)
        if light.order < data.order:
            log.warning("%s has order %d, the transfer %d: bands %d..%d of the lighting are "
                        "taken as 0", args.light, light.order, data.order, light.order,
                        data.order - 1)
        coeffs = fit_order(light.coeffs, C)
        record = {"source": "prt light file", "file": Path(args.light).name,
                  "sha256": lightfile.sha256(args.light), "file_order": light.order,
                  "file_rotation": [float(v) for v in light.rotation],
                  "file_window": light.window, "envmap": light.source}
    else:
        if args.envmap is None and args.scene is None:
            raise PrtError("give the lighting: --envmap MAP, --light LIGHT.json or --scene "
                           "SCENE.toml (its [lighting])")
        sc = scenemod.load(args.scene) if args.scene is not None else None
        if sc is not None and sc.hash != data.scene_hash:
            log.warning("%s was computed from another version of %s (scene hash differs); "
                        "exporting the transfer's own geometry", args.transfer, sc.path)
        if sc is None:
            paths, layout = [Path(args.envmap)], args.layout
        else:
            paths, layout = viewing.envmap_paths(args, sc)
            q = viewing.lighting_rotation(args, sc)
        env = envmap.load(paths[0], layout=layout)
        coeffs = viewing.project_lights(args, [env], data.order)[0]
        record = {"source": "environment map", "file": Path(paths[0]).name,
                  "sha256": lightfile.sha256(paths[0]), "layout": env.layout,
                  "window": args.window}
    q = rotation.quat_normalize(q)
    record["rotation"] = [float(v) for v in q]
    return rotate(coeffs, q), record


def _extras(args, data, record, sh, view_dependent, clipped):
    """The primitive's ``extras`` (docs/GLTF.md)."""
    color = {
        "attribute": "COLOR_0", "encoding": "linear",
        "quantity": "min(1, max(0, 2**exposure * L_o)): the outgoing radiance per vertex, "
                    "linear RGB (Rec. 709 primaries), scaled and clipped to glTF's colour "
                    "range; no tone map, no sRGB",
        "exposure": float(args.exposure), "clipped_values": clipped,
        "radiance_attribute": "_PRT_RADIANCE",
        "radiance": "L_o,c = albedo_c / pi * sum_i T_i(,c) L_i,c, linear RGB in the "
                    "lighting's radiance units, unscaled and unclipped",
        "lighting": {**record, "order": data.order},
    }
    if view_dependent:
        color["view_dependent"] = ("omitted: the colour is the diffuse reflection of every "
                                   "vertex; the specular lobes of the glossy vertices depend "
                                   "on the viewer")
    extras = {"prt": {
        "generator": "prt export", "prt_version": prt.__version__,
        "convention": prt.CONVENTION,
        "transfer": {"file": Path(args.transfer).name, "kind": data.kind, "mode": data.mode,
                     "order": data.order, "samples": data.samples, "bounces": data.bounces,
                     "scene_hash": data.scene_hash},
        "color": color}}
    if sh is not None:
        extras["prt"]["sh"] = sh
    return extras


def _sh(data, view_dependent):
    """The ``_PRT_*`` attributes of the transfer, and their description."""
    from prt.io import gltf
    from prt.kinds.cpca import is_compressed
    from prt.shading import bake

    name, values = bake.diffuse_transfer(data.coeffs, data.kind)
    channels = 3 if values.ndim == 3 else 1
    C = data.order ** 2
    groups = gltf.vec4_groups(values)
    attributes = {f"_PRT_SH{k}": g for k, g in enumerate(groups)}
    names = list(attributes)
    attributes["_PRT_ALBEDO"] = data.albedo
    sh = {
        "attributes": names, "albedo_attribute": "_PRT_ALBEDO",
        "kind": name, "stored_kind": data.kind, "stored_dtype": str(data.coeffs.dtype),
        "order": data.order, "coefficients": C,
        "channels": channels, "values_per_vertex": C * channels,
        "padding": 4 * len(names) - C * channels,
        "packing": ("value k of a vertex is component k % 4 (x, y, z, w) of _PRT_SH{k // 4}"
                    "; k = i" + (" * 3 + c (c = 0 R, 1 G, 2 B)" if channels == 3 else "")
                    + "; the last group is zero-padded"),
        "quantity": "transfer of incident radiance, without albedo: L_o,c = albedo_c / pi "
                    "* sum_i T_i(,c) L_i,c",
        "lighting_coefficients": "L_i,c = integral of L_c(w) y_i(w) dw (radiance)",
        "basis": "real spherical harmonics",
        "normalization": "orthonormal: integral over the sphere of y_i y_j = delta_ij",
        "ordering": "i = l*(l+1) + m, l = 0..order-1, m = -l..l",
        "condon_shortley_phase": False,
        "frame": "the file's frame (glTF's: right-handed, +Y up; the node has no "
                 "transform); y_lm evaluated on the unit direction (x, y, z) as is, "
                 "theta from +Z, phi = atan2(y, x)",
        "convention": prt.CONVENTION,
    }
    if name != data.kind:
        parts = (["the diffuse vector part (the glossy vertices' transfer matrices are "
                  "not exported)"] if view_dependent else [])
        if is_compressed(data.kind):
            parts.append("decoded: the CPCA reconstruction m_k + w_v B_k, as prt shades it")
        sh["note"] = f"{name} values of the {data.kind} transfer: " + "; ".join(parts)
    return attributes, sh


def _check_memory(data, sh):
    """Refuse, before any work, an export whose arrays do not fit in memory: the file's
    float32 arrays, once converted and once in float64 while they are checked, and (with
    --sh) the decoded transfer."""
    from prt import memory

    V, F = data.positions.shape[0], data.faces.shape[0]
    floats = 12 + (3 + 4 * -(-data.order ** 2 * 3 // 4) if sh else 0)  # per vertex, upper bound
    need = 3 * 4 * (V * floats + 3 * F)
    memory.require(f"exporting {V} vertices{' with --sh' if sh else ''}", need,
                   "" if not sh else "export without --sh")


def run(args: argparse.Namespace) -> int:
    from prt.errors import PrtError
    from prt.io import gltf, transferfile
    from prt.kinds import registry
    from prt.shading import bake

    out = check_output(args.output, (".glb",))
    if not np.isfinite(args.exposure) or abs(args.exposure) > 100:
        raise PrtError(f"--exposure must be a finite number of stops in [-100, 100], got "
                       f"{args.exposure}")
    data = transferfile.load(args.transfer)
    if data.positions.shape[0] == 0 or data.faces.shape[0] == 0:
        raise PrtError(f"{args.transfer}: the mesh has no triangles; nothing to export")
    view_dependent = registry.get(data.kind).view_dependent
    _check_memory(data, args.sh)
    light, record = _lighting(args, data)
    radiance = bake.view_independent_radiance(data.coeffs, light, data.albedo, data.kind)
    scaled = radiance.astype(np.float64) * 2.0 ** args.exposure
    below, above = int(np.count_nonzero(scaled < 0.0)), int(np.count_nonzero(scaled > 1.0))
    clipped = below + above
    if clipped:
        # say which side: values above 1 want a lower --exposure, values below 0 are the
        # SH lighting's ringing (negative radiance), which no exposure fixes
        parts = []
        if above:
            top = float(scaled.max())
            parts.append(f"{above} above 1 (radiance up to {top:.4g}; --exposure "
                         f"{args.exposure - np.log2(top):.2f} fits the brightest)")
        if below:
            parts.append(f"{below} below 0 (down to {float(scaled.min()):.3g}: the SH "
                         "lighting's ringing; see --window)")
        log.warning("%d of %d COLOR_0 values are outside glTF's colour range [0, 1] and "
                    "clipped: %s; _PRT_RADIANCE holds them unclipped", clipped, scaled.size,
                    ", ".join(parts))
    colors = np.clip(scaled, 0.0, 1.0)
    if view_dependent:
        log.warning("%s holds glossy transfer: COLOR_0 is its view-independent diffuse "
                    "reflection (the highlights depend on the viewer)", args.transfer)
    attributes: dict[str, Any] = {}
    sh = None
    if args.sh:
        attributes, sh = _sh(data, view_dependent)
    attributes = {"_PRT_RADIANCE": radiance, **attributes}
    gltf.write(out, data.positions, data.normals, data.faces, colors, attributes,
               _extras(args, data, record, sh, view_dependent, clipped),
               name=Path(args.transfer).stem)
    if not args.quiet:
        print(f"prt export: {data.positions.shape[0]} vertices, {data.faces.shape[0]} "
              f"triangles, {data.kind} order {data.order}"
              f"{', SH attributes' if args.sh else ''} -> {out}")
    return 0
