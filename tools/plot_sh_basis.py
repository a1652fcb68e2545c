"""Draw the classic figure of the real spherical-harmonic basis functions as polar lobes.

Each basis function y_lm is drawn as the surface r(w) = |y_lm(w)| w, coloured by the sign
of y_lm (positive warm, negative cool), one row per band l = 0 .. L-1 and one column per
m = -l .. l, exactly as prt evaluates them (``prt.sh.evaluate``: real, orthonormal, no
Condon-Shortley phase, world-frame +Y up). The axes are drawn with +Y up so the picture
reads the way the renderer's world does; y_10 is the lobe pair along +/-Z (towards the
viewer's lower left), y_1-1 the pair along +/-Y.

Usage::

    pip install -e '.[plot]'
    python tools/plot_sh_basis.py [--bands 4] [-o docs/images/sh_basis.png]
"""

import argparse
import sys
from pathlib import Path

import numpy as np

from prt import sh
from prt.atomic import atomic_path
from prt.sh import layout

POSITIVE = (0.84, 0.35, 0.22)
NEGATIVE = (0.20, 0.42, 0.75)


def lobe_surface(l: int, m: int, resolution: int = 64):
    """Surface points of the lobe plot of y_lm.

    Returns
    -------
    X, Y, Z : (R, 2R) float64, points |y_lm(w)| * w of a (theta, phi) grid, world frame.
    sign : (R, 2R) bool, True where y_lm(w) >= 0.
    """
    theta = np.linspace(0.0, np.pi, resolution)
    phi = np.linspace(0.0, 2.0 * np.pi, 2 * resolution)
    t, p = np.meshgrid(theta, phi, indexing="ij")
    dirs = np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], axis=-1)
    values = sh.evaluate(dirs.reshape(-1, 3), l + 1)[:, layout.index(l, m)].reshape(t.shape)
    r = np.abs(values)[..., None] * dirs
    return r[..., 0], r[..., 1], r[..., 2], values >= 0.0


def draw(bands: int, out: Path, dpi: int = 110) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = 2 * bands - 1
    fig = plt.figure(figsize=(1.6 * cols, 1.7 * bands))
    for l in range(bands):
        for m in range(-l, l + 1):
            ax = fig.add_subplot(bands, cols, l * cols + (m + bands - 1) + 1, projection="3d")
            X, Y, Z, positive = lobe_surface(l, m)
            colours = np.where(positive[..., None], POSITIVE, NEGATIVE)
            # matplotlib's 3-D axes are z-up: show world (x, y, z) as (x, -z, y) so +Y is up
            # and the picture keeps its right-handedness.
            ax.plot_surface(X, -Z, Y, facecolors=colours, linewidth=0, antialiased=False,
                            shade=True, rstride=1, cstride=1)
            lim = np.abs([X, Y, Z]).max() * 0.9
            ax.set_xlim(-lim, lim)
            ax.set_ylim(-lim, lim)
            ax.set_zlim(-lim, lim)
            ax.set_box_aspect((1, 1, 1))
            ax.view_init(elev=18, azim=-60)
            ax.set_axis_off()
            ax.set_title(f"$y_{{{l},{m}}}$", fontsize=9, pad=-4)
    fig.suptitle("Real spherical harmonics (prt convention; orange > 0, blue < 0, +Y up)",
                 fontsize=10)
    fig.subplots_adjust(left=0, right=1, bottom=0, top=0.92, wspace=0, hspace=0.05)
    with atomic_path(out) as tmp:
        fig.savefig(tmp, dpi=dpi, format="png")
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--bands", type=int, default=4, help="bands l = 0 .. BANDS-1 (1-8)")
    ap.add_argument("-o", "--output", type=Path, default=Path("docs/images/sh_basis.png"))
    args = ap.parse_args(argv)
    if not 1 <= args.bands <= 8:
        ap.error(f"--bands must be in 1..8, got {args.bands}")
    draw(args.bands, args.output)
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
