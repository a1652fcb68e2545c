"""The image-regression cases: their scenes, how one is rendered through the CLI, and the
metric that compares a render with its golden. Used by tests/render/test_golden.py (which
explains the tolerances) and by tools/update_goldens.py (which rewrites the goldens)."""

import math
from pathlib import Path

import numpy as np
import trimesh

from prt.cli import main
from prt.io import exr
from prt.render import image
from support.paths import ENVMAPS, TESTS

GOLDENS = TESTS / "goldens"
#: Where a failing comparison writes its images (git-ignored).
FAILURES = TESTS / "failures"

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
