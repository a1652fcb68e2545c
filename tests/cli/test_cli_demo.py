"""``prt demo`` end to end at a tiny size, and the CLI's common contract: ``--help`` with
examples on every command, ``--version``, ``-q``/``-v`` everywhere, exit codes 0/1/2."""

import importlib
import subprocess
import sys

import numpy as np
import pytest
from support import ENVMAPS

from prt import __version__
from prt.cli import COMMANDS, main
from prt.cli.demo import auto_exposure, cache_path, comparison_sheet
from prt.io import exr
from prt.render import image
from prt.settings import MODES, TransferSettings
from prt.sh import rotation as shrot

#: A demo run small enough for the test suite: 64x64 pixels, 16 rays per vertex on the
#: 17k-vertex bunny scene (about 0.3 M rays per mode), 3 animation frames.
TINY = ["--size", "64x64", "--samples", "16", "--spp", "1", "--frames", "3", "-q"]
LUMA = np.array([0.2126, 0.7152, 0.0722])


def registered_commands():
    out = []
    for name in COMMANDS:
        try:
            importlib.import_module(f"prt.cli.{name}")
        except ModuleNotFoundError:
            continue
        out.append(name)
    return out


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("demo")
    assert main(["demo", "-o", str(root), *TINY]) == 0
    return root


def test_demo_writes_every_output(demo_run):
    demo = demo_run / "demo"
    for mode in MODES:
        assert exr.read(demo / f"{mode}.exr").pixels.shape == (64, 64, 3)
        assert image.read_png(demo / f"{mode}.png").shape == (64, 64, 3)
    sheet = image.read_png(demo / "comparison.png")
    assert sheet.shape[1] > 3 * 64 and sheet.shape[0] > 64
    frames = sorted((demo / "relight").glob("frame_*.png"))
    assert [f.name for f in frames] == ["frame_0000.png", "frame_0001.png", "frame_0002.png"]
    from PIL import Image

    with Image.open(demo / "relight" / "animation.gif") as gif:
        assert gif.n_frames == 3
    assert len(list((demo_run / "cache").glob("*.npz"))) == 3


def test_demo_images_order_as_the_physics_says(demo_run):
    """Shadowing removes light and interreflection gives some back: over the pixels that see
    geometry, mean luminance is shadowed < interreflected and shadowed < unshadowed. Sixteen
    samples are plenty for a mean over thousands of vertices; the gaps are tens of percent."""
    demo = demo_run / "demo"
    lum = {m: exr.read(demo / f"{m}.exr").pixels @ LUMA for m in MODES}
    # Geometry pixels: where shadowing changed the image (the background, the same
    # environment map in all three, does not change).
    geometry = np.abs(lum["unshadowed"] - lum["shadowed"]) > 1e-6
    assert geometry.mean() > 0.1
    u, s, i = (float(lum[m][geometry].mean()) for m in MODES)
    assert s < 0.95 * u
    assert s < 0.95 * i
    for m in MODES:
        assert np.all(np.isfinite(lum[m]))


def test_demo_reuses_its_cache_and_is_deterministic(demo_run):
    cache = sorted((demo_run / "cache").glob("*.npz"))
    stamps = [p.stat().st_mtime_ns for p in cache]
    before = (demo_run / "demo" / "shadowed.exr").read_bytes()
    assert main(["demo", "-o", str(demo_run), *TINY]) == 0
    assert [p.stat().st_mtime_ns for p in cache] == stamps  # not recomputed
    assert (demo_run / "demo" / "shadowed.exr").read_bytes() == before


def test_demo_recomputes_a_corrupt_cache_file(tmp_path):
    args = ["demo", "-o", str(tmp_path), *TINY[:-1], "--frames", "0", "-q"]
    assert main(args) == 0
    victim = next(p for p in (tmp_path / "cache").glob("*-shadowed-*"))
    reference = (tmp_path / "demo" / "shadowed.exr").read_bytes()
    victim.write_bytes(b"not a transfer file")
    assert main(args) == 0
    from prt.io import transferfile

    assert transferfile.load(victim).mode == "shadowed"
    assert (tmp_path / "demo" / "shadowed.exr").read_bytes() == reference


def test_cache_name_holds_every_setting():
    h = "ab" * 32
    base_st = TransferSettings(order=5, mode="interreflected", samples=256, bounces=2, seed=0)
    base = cache_path(__import__("pathlib").Path("c"), h, base_st)
    variants = [dict(samples=512), dict(bounces=3), dict(tolerance=1e-3), dict(seed=1),
                dict(order=6), dict(mode="shadowed"), dict()]
    names = {cache_path(base.parent, h, base_st.override(**v)).name for v in variants[:-1]}
    assert base.name not in names and len(names) == len(variants) - 1
    # the default (converged) tolerance is a setting of its own
    assert cache_path(base.parent, h, TransferSettings(mode="interreflected")).name.endswith(
        "-tol0.0001.npz")
    # the exact unshadowed transfer ignores the sampling settings
    un = TransferSettings(order=5, mode="unshadowed")
    assert (cache_path(base.parent, h, un.override(samples=16, seed=3))
            == cache_path(base.parent, h, un.override(samples=1024, bounces=2)))


def test_auto_exposure_puts_the_percentile_at_the_target():
    img = np.zeros((10, 10, 3), np.float32)
    img[:5] = 2.8  # grey radiance 2.8 on the covered half; 0.7 / 2.8 = 2**-2
    alpha = np.zeros((10, 10), np.float32)
    alpha[:5] = 1.0
    assert auto_exposure(img, alpha) == pytest.approx(-2.0, abs=1e-6)
    assert auto_exposure(img, np.zeros_like(alpha)) == 0.0  # nothing covered: no change


def test_comparison_sheet_places_every_panel():
    pics = [np.full((20, 30, 3), v, np.uint8) for v in (50, 120, 200)]
    sheet = comparison_sheet(pics, ["a", "b", "c"], "footer")
    for v in (50, 120, 200):
        assert np.sum(np.all(sheet == v, axis=2)) == 20 * 30


# ------------------------------------------------------------------------ CLI contract


def test_version(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"prt {__version__}"


@pytest.mark.parametrize("command", registered_commands())
def test_every_command_has_help_with_examples_and_common_flags(command, capsys):
    with pytest.raises(SystemExit) as exc:
        main([command, "--help"])
    assert exc.value.code == 0
    text = capsys.readouterr().out
    assert "examples:" in text and f"prt {command}" in text.split("examples:")[1]
    assert "-q, --quiet" in text and "-v, --verbose" in text


def test_the_demo_and_the_pipeline_commands_are_registered():
    assert {"precompute", "light", "render", "relight", "demo"} <= set(registered_commands())


def test_usage_errors_exit_2(capsys):
    assert main([]) == 2  # no command: help on stderr
    for argv in (["demo", "--no-such-flag"], ["demo", "--frames", "many"], ["nope"]):
        with pytest.raises(SystemExit) as exc:
            main(argv)
        assert exc.value.code == 2
    capsys.readouterr()


@pytest.mark.parametrize("argv", [
    ["demo", "--scene", "no/such/scene.toml"],
    ["demo", "--exposure", "bright"],
    ["demo", "--samples", "0"],
    ["demo", "--frames", "-1"],
])
def test_user_errors_exit_1_with_one_line(argv, capsys, tmp_path):
    assert main([*argv, "-o", str(tmp_path)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("prt: error: ")


def test_exit_codes_of_the_installed_entry_point(tmp_path):
    """The real process: 0 on success, 1 on a user error, 2 on a usage error."""
    def run(*argv):
        return subprocess.run([sys.executable, "-m", "prt", *argv], capture_output=True,
                              text=True, timeout=120)

    ok = run("--version")
    assert ok.returncode == 0 and ok.stdout.strip() == f"prt {__version__}"
    bad = run("demo", "--scene", str(tmp_path / "missing.toml"), "-o", str(tmp_path))
    assert bad.returncode == 1 and bad.stderr.startswith("prt: error: ")
    assert "Traceback" not in bad.stderr
    usage = run("demo", "--bogus")
    assert usage.returncode == 2 and "usage:" in usage.stderr


def test_a_shorter_rerun_leaves_one_frame_sequence(tmp_path):
    assert main(["demo", "-o", str(tmp_path), *TINY]) == 0
    assert main(["demo", "-o", str(tmp_path), *TINY[:-3], "--frames", "2", "-q"]) == 0
    frames = sorted(p.name for p in (tmp_path / "demo" / "relight").glob("frame_*.png"))
    assert frames == ["frame_0000.png", "frame_0001.png"]


def test_demo_of_a_double_sided_scene_shows_the_dark_underside(tmp_path):
    """A double-sided sheet tilted toward a camera below it, lit by the shipped map: the
    demo caches twin faces and renders the underside from the twins' own transfer, which
    sees the darker lower hemisphere only."""
    import trimesh

    envmap = ENVMAPS / "grace.exr"
    sheet = trimesh.Trimesh([[-1, 0, -1], [1, 0, -1], [1, 0, 1], [-1, 0, 1]],
                            [[0, 2, 1], [0, 3, 2]], process=False)
    sheet.export(tmp_path / "sheet.obj")
    (tmp_path / "sheet.toml").write_text(f"""
[camera]
origin = [0.0, -2.0, 0.3]
target = [0.0, 0.0, 0.0]
vfov = 40.0
width = 32
height = 32

[lighting]
envmap = "{envmap.as_posix()}"
rotate = {{ euler = [0, 180, 0] }}

[transfer]
order = 3
mode = "shadowed"
samples = 16

[[object]]
name = "sheet"
mesh = "sheet.obj"
albedo = [1.0, 1.0, 1.0]
double_sided = true
""")
    assert main(["demo", "--scene", str(tmp_path / "sheet.toml"), "-o", str(tmp_path / "o"),
                 "--size", "32x32", "--samples", "16", "--frames", "2", "-q"]) == 0
    from prt.geometry import rotation
    from prt.lighting import envmap as envmod
    from prt.sh import zonal

    # closed form: a flat white sheet, nothing occludes it, so each side's radiance is
    # (1/pi) sum_lm A_l L_lm y_lm(n) with n = -y underneath (the twins) and +y on top
    L = shrot.rotate(envmod.project(envmod.load(envmap), 3), rotation.euler_to_quat([0, 180, 0]))
    side = {n: zonal.directional(zonal.clamped_cosine(3), [0.0, n, 0.0]) @ L / np.pi
            for n in (-1.0, 1.0)}
    assert np.all(np.abs(side[1.0] - side[-1.0]) > 0.2 * side[-1.0])  # the sides differ
    centre = (slice(12, 20), slice(12, 20))
    for mode in ("shadowed", "unshadowed"):
        px = exr.read(tmp_path / "o" / "demo" / f"{mode}.exr").pixels[centre]
        np.testing.assert_allclose(px, np.broadcast_to(side[-1.0], px.shape), rtol=1e-4)
