"""Digests of the shipped scenes' transfer: the regression check that a refactor changed
no result, bit for bit.

For every scene in ``scenes/`` and every mode, the transfer is computed with the scene's
own settings but ``--samples`` rays per vertex (64 by default, so the check runs in
seconds), and the sha256 of its float32 coefficient bytes is compared with
``tests/data/transfer_digests.json`` (``tests/transfer/test_identity.py`` runs the same
comparison). The keys ``scene/mode`` are the transfer of the vertex points
(``vertex_transfer = "point"``): those digests were made by prt 0.1 before the package
restructure, so a match proves the restructured engine computes what 0.1 computed. The
keys ``scene/mode/face_limit`` (traced modes) are the face-limit definition (the opt-in
``vertex_transfer = "face_limit"``, README, "Vertex transfer"), pinned when it was
introduced.
Embree's closest hits (barycentrics, distances) differ in their last bits between CPUs of
different SIMD width (``prt.geometry.embree.native_width``: 16 with AVX-512, where prt 0.1
ran, 8 with AVX2), and interreflected transfer is built from them; so the file holds the
digests of the reference width (``reference_native_width``) and, under ``by_native_width``,
those that differ on another width, computed there by the same code (the AVX2 ones by the
commit whose reference digests passed on AVX-512, 17d9504). Everything else (unshadowed,
shadowed: occlusion only) is the same on both.

``--write`` replaces the digests of this machine's width: only do that for an intended
change of results, and say so in the commit.

Usage::

    python tools/transfer_digests.py            # compare, exit 1 on a difference
    python tools/transfer_digests.py --write    # regenerate the stored digests
"""

import argparse
import hashlib
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DIGESTS = ROOT / "tests" / "data" / "transfer_digests.json"
SCENES = ("armadillo", "bunny", "cornell", "teapot")
MODES = ("unshadowed", "shadowed", "interreflected")


def digests(samples=64, scenes=SCENES):
    """{"scene/mode": {"sha256", "shape", "bounces"}} of the shipped scenes' transfer."""
    from prt.io import scene as scenemod
    from prt.transfer.compute import compute

    out = {}
    for name in scenes:
        sc = scenemod.load(ROOT / "scenes" / f"{name}.toml")
        mesh = sc.build()
        for mode in MODES:
            # unshadowed has no visibility at all (its own faces' neither): one definition
            for vt in ("point",) if mode == "unshadowed" else ("point", "face_limit"):
                res = compute(mesh, sc.transfer.override(mode=mode, samples=samples,
                                                         vertex_transfer=vt))
                key = f"{name}/{mode}" + ("" if vt == "point" else f"/{vt}")
                out[key] = {"sha256": hashlib.sha256(res.coeffs.tobytes()).hexdigest(),
                            "shape": list(res.coeffs.shape), "bounces": res.bounces}
    return out


def expected(stored):
    """The digests this machine must reproduce: the reference ones, with those of its own
    Embree native width where they differ (module docstring)."""
    from prt.geometry.embree import native_width

    own = stored.get("by_native_width", {}).get(str(native_width()), {})
    return {**stored["digests"], **own}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--samples", type=int, default=64, help="rays per vertex (default 64)")
    ap.add_argument("--write", action="store_true", help="replace the stored digests")
    args = ap.parse_args(argv)
    now = digests(args.samples)
    stored = json.loads(DIGESTS.read_text())
    if args.write:
        from prt.atomic import write_text
        from prt.geometry.embree import native_width

        w = native_width()
        if w == stored["reference_native_width"]:
            stored = {**stored, "samples": args.samples, "digests": now}
        else:
            stored["by_native_width"][str(w)] = {
                k: v for k, v in now.items() if v != stored["digests"].get(k)}
        write_text(DIGESTS, json.dumps(stored, indent=1, sort_keys=True) + "\n")
        print(f"wrote {DIGESTS} (Embree native width {w})")
        return 0
    if stored["samples"] != args.samples:
        print(f"stored digests are for --samples {stored['samples']}")
        return 2
    want = expected(stored)
    bad = [k for k in now if now[k] != want.get(k)]
    for k in bad:
        print(f"DIFFERS {k}: {now[k]} != {want.get(k)}")
    print(f"{len(now) - len(bad)} of {len(now)} transfers identical to the stored digests")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
