"""Image regression: small seeded renders of the whole pipeline against committed goldens.

Each case builds a tiny scene (an icosphere on a ground plane under a shipped HDR map),
runs ``prt precompute`` and ``prt render`` through the CLI, and compares the result with
``tests/goldens/<case>.exr`` (linear radiance) and ``<case>.png`` (display encoding).
Goldens change only through ``tools/update_goldens.py --write``.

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

import math
from pathlib import Path

import numpy as np
import pytest
import trimesh

from prt.cli import main
from prt.io import exr
from prt.render import image

ROOT = Path(__file__).resolve().parents[1]
GOLDENS = ROOT / "tests" / "goldens"
FAILURES = ROOT / "tests" / "failures"
ENVMAPS = ROOT / "scenes" / "envmaps"

WIDTH, HEIGHT = 128, 96
RMSE_TOL = 2e-3  # times the reference's mean radiance
P99_TOL = 1e-2  # times the reference's mean radiance

_SCENE = """
[camera]
origin = [0.0, 1.1, 2.6]
target = [0.0, 0.45, 0.0]
vfov = 38.0
width = {w}
height = {h}

[lighting]
envmap = "{envmap}"
layout = "latlong"
rotate = {{ euler = [0.0, {yaw}, 0.0] }}

[transfer]
order = 4
mode = "{mode}"
samples = 64
bounces = 1
seed = 7

[[object]]
name = "ball"
mesh = "ball.ply"
albedo = {albedo}
translate = [0.0, 0.5, 0.0]
scale = 0.5

[ground]
center = [0.0, 0.0, 0.0]
size = [3.0, 3.0]
resolution = 16
albedo = [0.7, 0.7, 0.7]
"""

#: name -> scene and display settings. Together they cover the three transfer modes,
#: both shipped maps, the three background kinds, the three tone maps and a window.
CASES = {
    "ball_shadowed_grace": dict(mode="shadowed", envmap="grace.exr", yaw=180.0,
                                albedo=[0.8, 0.8, 0.8], background="envmap",
                                exposure=0.0, tonemap="none"),
    "ball_interreflected_uffizi": dict(mode="interreflected", envmap="uffizi.exr", yaw=90.0,
                                       albedo=[0.9, 0.3, 0.2], background="sh",
                                       exposure=0.5, tonemap="aces", window="hann"),
    "ball_unshadowed_grace": dict(mode="unshadowed", envmap="grace.exr", yaw=0.0,
                                  albedo=[0.3, 0.6, 0.9], background="0.05,0.05,0.1",
                                  exposure=1.0, tonemap="reinhard"),
}


def render_case(name, workdir):
    """Render one case; return (linear (H, W, 3) float32, display (H, W, 3) uint8)."""
    case = CASES[name]
    work = Path(workdir)
    work.mkdir(parents=True, exist_ok=True)
    trimesh.creation.icosphere(subdivisions=3).export(work / "ball.ply")
    scene = work / "scene.toml"
    scene.write_text(_SCENE.format(w=WIDTH, h=HEIGHT, envmap=(ENVMAPS / case["envmap"]).as_posix(),
                                   yaw=case["yaw"], mode=case["mode"],
                                   albedo=case["albedo"]))
    npz = work / "t.npz"
    assert main(["precompute", str(scene), "-o", str(npz), "-q"]) == 0
    common = ["render", str(scene), "-t", str(npz), "--background", case["background"],
              "--exposure", str(case["exposure"]), "--tonemap", case["tonemap"],
              "--window", case.get("window", "none"), "-q"]
    assert main(common + ["-o", str(work / f"{name}.exr")]) == 0
    assert main(common + ["-o", str(work / f"{name}.png")]) == 0
    return exr.read(work / f"{name}.exr").pixels, image.read_png(work / f"{name}.png")


def compare(actual, reference):
    """(relative RMSE, relative 99th-percentile error) of two linear images."""
    a = np.asarray(actual, np.float64)
    r = np.asarray(reference, np.float64)
    m = max(float(np.mean(np.abs(r))), 1e-12)
    err = np.abs(a - r)
    return math.sqrt(float(np.mean(err ** 2))) / m, float(np.percentile(err, 99)) / m


def heat_map(actual, reference):
    """|actual - reference| as an 8-bit heat map (black 0, red, yellow, white >= 10 P99_TOL m)."""
    m = max(float(np.mean(np.abs(reference))), 1e-12)
    e = np.abs(np.asarray(actual, np.float64) - reference).max(axis=2) / (10 * P99_TOL * m)
    e = np.clip(e, 0.0, 1.0)
    rgb = np.stack([np.clip(3 * e, 0, 1), np.clip(3 * e - 1, 0, 1), np.clip(3 * e - 2, 0, 1)],
                   axis=2)
    return (255 * rgb + 0.5).astype(np.uint8)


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
