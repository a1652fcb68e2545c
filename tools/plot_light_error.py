"""Plot how well SH of each order approximates an environment map's lighting.

For orders n = 1 .. N it projects the map (``prt.envmap.project``, exact per pixel cell),
and measures two relative RMS errors over the sphere:

* **radiance**: the band-limited map sum_i L_i y_i(w) against the map itself, at every
  pixel centre, weighted by the pixel's solid angle — what a mirror would show, and why PRT
  needs many bands for sharp lights;
* **irradiance**: E(n) = integral of L(w) max(n.w, 0) dw, from the SH coefficients
  convolved with the clamped cosine (Funk–Hecke, ``prt.sh.window.irradiance``) against a brute
  force sum over all pixels, at a Fibonacci set of normals — what a diffuse surface shows,
  and why order 3 (9 coefficients) is already close (Ramamoorthi & Hanrahan 2001).

Usage::

    pip install -e '.[plot]'
    python tools/plot_light_error.py scenes/envmaps/grace.exr [more maps] [--max-order 16]
        [--normals 2000] [-o docs/images/light_error.png] [--json out/light_error.json]

Errors are on luminance (Rec. 709 weights), the rotation of the map does not change them.
"""

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from prt.atomic import atomic_path, write_text
from prt.geometry import sampling
from prt.lighting import envmap, projection
from prt.sh import window

LUMA = np.array([0.2126, 0.7152, 0.0722])


def errors(env, max_order: int, n_normals: int):
    """Relative RMS radiance and irradiance errors, each (max_order,) for n = 1..max_order."""
    L = env.pixels.astype(np.float64) @ LUMA  # (H, W)
    omega = env.solid_angles  # (H, W)
    dirs = env.directions.reshape(-1, 3)
    w = omega.reshape(-1)
    lum = L.reshape(-1)
    normals = sampling.spherical_fibonacci(n_normals)
    # Brute-force irradiance: every pixel is a small source of radiance L over omega.
    e_ref = np.zeros(len(normals))
    for s in range(0, len(dirs), 16384):
        cos = np.clip(normals @ dirs[s:s + 16384].T, 0.0, None)
        e_ref += cos @ (lum[s:s + 16384] * w[s:s + 16384])
    coeffs = envmap.project(env, max_order) @ LUMA  # (C,), luminance coefficients
    rad, irr = [], []
    for n in range(1, max_order + 1):
        c = coeffs[: n * n]
        approx = projection.reconstruct(c, dirs)
        rad.append(np.sqrt(np.sum(w * (approx - lum) ** 2) / np.sum(w * lum**2)))
        e = projection.reconstruct(window.irradiance(c), normals)
        irr.append(np.sqrt(np.mean((e - e_ref) ** 2) / np.mean(e_ref**2)))
    return np.array(rad), np.array(irr)


def draw(results, out: Path) -> None:
    """One figure: radiance (solid) and irradiance (dashed) error per map."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    for k, (name, rad, irr) in enumerate(results):
        orders = np.arange(1, len(rad) + 1)
        colour = f"C{k}"
        ax.semilogy(orders, rad, "o-", color=colour, ms=4, label=f"{name}: radiance")
        ax.semilogy(orders, irr, "s--", color=colour, ms=4, label=f"{name}: irradiance")
    ax.axvline(5, color="0.6", lw=0.8, ls=":")
    ax.text(5.15, 0.03, "prt default: order 5", transform=ax.get_xaxis_transform(),
            fontsize=8, color="0.4")
    ax.set_xlabel("SH order n (bands 0 .. n-1, n² coefficients)")
    ax.set_ylabel("relative RMS error")
    ax.set_title("SH approximation of environment lighting\n(radiance: what a mirror sees; "
                 "irradiance: what a diffuse surface sees)", fontsize=9)
    ax.set_xticks(np.arange(1, max(len(r[1]) for r in results) + 1))
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, ncol=1, loc="lower left")
    fig.tight_layout()
    with atomic_path(out) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("envmap", type=Path, nargs="+", help="environment maps (EXR or HDR)")
    ap.add_argument("--layout", choices=("latlong", "angular"), default=None)
    ap.add_argument("--max-order", type=int, default=16)
    ap.add_argument("--normals", type=int, default=2000, help="normals for irradiance")
    ap.add_argument("-o", "--output", type=Path, default=Path("docs/images/light_error.png"))
    ap.add_argument("--json", type=Path, default=None, help="also write the numbers as JSON")
    args = ap.parse_args(argv)
    if not 1 <= args.max_order <= 30:
        ap.error(f"--max-order must be in 1..30, got {args.max_order}")
    results, record = [], {}
    for path in args.envmap:
        env = envmap.load(path, layout=args.layout)
        rad, irr = errors(env, args.max_order, args.normals)
        print(path.name)
        for n, (r, e) in enumerate(zip(rad, irr, strict=True), start=1):
            print(f"  order {n:2d}: radiance {r:.4f}  irradiance {e:.5f}")
        results.append((path.stem, rad, irr))
        record[str(path)] = {"radiance": rad.tolist(), "irradiance": irr.tolist()}
    draw(results, args.output)
    print(f"wrote {args.output}")
    if args.json:
        write_text(args.json, json.dumps(record, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
