"""Image regression: small seeded renders of the whole pipeline against committed goldens.

Each case (support.golden) builds a tiny scene (an icosphere on a ground plane under a
shipped HDR map), runs ``prt precompute`` and ``prt render`` through the CLI, and compares
the result with ``tests/goldens/<case>.exr`` (linear radiance) and ``<case>.png`` (display
encoding). Goldens change only through ``tools/update_goldens.py --write``.

Tolerances (on linear values, relative to the reference's mean radiance m):

- RMSE <= 2e-3 m, and the 99th percentile of |actual - reference| <= 1e-2 m.

The pipeline is deterministic (seeded sampling, fixed reduction orders), so on one
machine the images are bit-identical. Across CPUs and library builds two effects remain:
float32 rounding in SIMD or BLAS paths (~1e-6 relative, far inside the RMSE bound) and
Embree traversal precision flipping hit/miss for a few grazing rays. One flipped ray moves
one vertex's transfer by pi/S of a basis value (S = 64 samples here, about 1% of its
radiance) and, through interpolation, a handful of pixels; the percentile bound lets a
few such pixels through while any systematic change (a sign, a rotation, an off-by-one in
the SH layout, a wrong albedo/pi) moves most pixels by far more than 1%. PNGs are compared
the same way after decoding sRGB to linear: identical codes decode identically, and a
code flipped by rounding noise is one pixel among the percentile's 1%.

On failure the actual image, the reference and a difference heat map are written to
``tests/failures/`` (git-ignored) and named in the assertion message.
"""

import numpy as np
import pytest
from support.golden import (
    CASES,
    FAILURES,
    GOLDENS,
    HEIGHT,
    P99_TOL,
    RMSE_TOL,
    WIDTH,
    compare,
    heat_map,
    render_case,
)

from prt.io import exr
from prt.render import image


def _fail(name, kind, actual, reference, metrics):
    FAILURES.mkdir(parents=True, exist_ok=True)
    paths = [FAILURES / f"{name}_{kind}_actual", FAILURES / f"{name}_{kind}_reference",
             FAILURES / f"{name}_{kind}_diff.png"]
    if kind == "exr":
        image.write_exr(paths[0].with_suffix(".exr"), actual)
        image.write_exr(paths[1].with_suffix(".exr"), reference)
        paths[:2] = [p.with_suffix(".exr") for p in paths[:2]]
    else:
        image.write_png(paths[0].with_suffix(".png"), actual)
        image.write_png(paths[1].with_suffix(".png"), reference)
        paths[:2] = [p.with_suffix(".png") for p in paths[:2]]
        actual, reference = image.decode_srgb(actual / 255.0), image.decode_srgb(reference / 255.0)
    image.write_png(paths[2], heat_map(actual, reference))
    rmse, p99 = metrics
    return (f"{name} {kind}: relative RMSE {rmse:.2e} (tol {RMSE_TOL:.0e}), P99 {p99:.2e} "
            f"(tol {P99_TOL:.0e}); wrote {', '.join(str(p) for p in paths)}")


@pytest.mark.parametrize("name", sorted(CASES))
def test_golden(name, tmp_path):
    ref_exr = GOLDENS / f"{name}.exr"
    ref_png = GOLDENS / f"{name}.png"
    assert ref_exr.is_file() and ref_png.is_file(), (
        f"missing golden {ref_exr.name}/{ref_png.name}: run tools/update_goldens.py --write")
    linear, display = render_case(name, tmp_path)
    ref = exr.read(ref_exr).pixels
    assert linear.shape == ref.shape == (HEIGHT, WIDTH, 3)
    metrics = compare(linear, ref)
    assert metrics[0] <= RMSE_TOL and metrics[1] <= P99_TOL, _fail(name, "exr", linear, ref,
                                                                 metrics)
    ref8 = image.read_png(ref_png)
    metrics = compare(image.decode_srgb(display / 255.0), image.decode_srgb(ref8 / 255.0))
    assert metrics[0] <= RMSE_TOL and metrics[1] <= P99_TOL, _fail(name, "png", display, ref8,
                                                                 metrics)


def test_comparison_catches_real_changes(rng):
    """The metric itself: a 2% gain, a one-pixel shift and a channel swap all fail; a
    handful of outlier pixels and float32 noise pass."""
    ref = (0.2 + rng.random((HEIGHT, WIDTH, 3))).astype(np.float32)
    ref = np.cumsum(np.cumsum(ref, axis=0), axis=1) / (HEIGHT * WIDTH / 8)  # smooth-ish

    def ok(a):
        rmse, p99 = compare(a, ref)
        return rmse <= RMSE_TOL and p99 <= P99_TOL

    assert ok(ref * (1 + 1e-6))
    few = ref.copy()
    few[rng.integers(0, HEIGHT, 20), rng.integers(0, WIDTH, 20)] *= 1.02
    assert ok(few)
    assert not ok(ref * 1.02)
    assert not ok(np.roll(ref, 1, axis=1))
    assert not ok(ref[..., ::-1])
    hm = heat_map(ref * 1.5, ref)
    assert hm.dtype == np.uint8 and hm.shape == (HEIGHT, WIDTH, 3) and hm.max() == 255
