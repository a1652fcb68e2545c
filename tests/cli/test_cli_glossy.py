"""Glossy scenes through the CLI: precompute, render (with --vertex-radiance), relight,
and the one-line errors of a glossy scene given a diffuse transfer file."""

import numpy as np
import pytest
import trimesh

from prt.cli import main
from prt.io import exr, transferfile
from prt.io import scene as scenemod
from prt.render.renderer import Renderer

SCENE = """
[camera]
origin = [0.0, 0.6, 3.0]
target = [0.0, 0.3, 0.0]
vfov = 40.0
width = 32
height = 24

[lighting]
envmap = "sky.exr"
layout = "latlong"

[transfer]
order = 3
mode = "shadowed"
samples = 32

[[object]]
name = "ball"
mesh = "ball.ply"
translate = [0.0, 1.0, 0.0]
{material}

[ground]
size = [4.0, 4.0]
resolution = 4
albedo = [0.5, 0.5, 0.5]
"""
GLOSSY = ('material = { type = "glossy", diffuse = [0.2, 0.2, 0.2], specular = [0.6, 0.6, '
          '0.6], exponent = 4 }')


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    d = tmp_path_factory.mktemp("glossy")
    trimesh.creation.icosphere(subdivisions=2).export(d / "ball.ply")
    sky = np.full((16, 32, 3), 0.2, np.float32)
    sky[:6] = (2.0, 1.5, 1.0)
    exr.write(d / "sky.exr", sky, {"envmap": "latlong"})
    (d / "glossy.toml").write_text(SCENE.format(material=GLOSSY))
    (d / "diffuse.toml").write_text(SCENE.format(material="albedo = [0.8, 0.8, 0.8]"))
    for name in ("glossy", "diffuse"):
        assert main(["precompute", str(d / f"{name}.toml"), "-o", str(d / f"{name}.npz"),
                     "-q"]) == 0
    return d


@pytest.mark.parametrize("name", ["glossy", "diffuse"])
def test_render_writes_the_vertex_radiance_toward_the_camera(folder, name):
    d = folder
    assert main(["render", str(d / f"{name}.toml"), "-t", str(d / f"{name}.npz"), "-o",
                 str(d / f"{name}.exr"), "--vertex-radiance", str(d / f"{name}.npy"),
                 "-q"]) == 0
    got = np.load(d / f"{name}.npy")
    data = transferfile.load(d / f"{name}.npz")
    assert got.shape == (data.positions.shape[0], 3) and got.dtype == np.float32
    sc = scenemod.load(d / f"{name}.toml")
    from prt.lighting import envmap

    light = envmap.project(envmap.load(d / "sky.exr"), 3)
    want = Renderer.from_transfer(data, sc.camera).vertex_radiance(light)
    np.testing.assert_array_equal(got, want)
    assert data.kind == ("glossy" if name == "glossy" else "scalar")
    img = exr.read(d / f"{name}.exr").pixels
    assert img.shape == (24, 32, 3) and np.all(np.isfinite(img)) and img.max() > 0


def test_glossy_and_diffuse_renders_differ_where_the_ball_is(folder):
    d = folder
    g = np.load(d / "glossy.npy")
    f = np.load(d / "diffuse.npy")
    data = transferfile.load(d / "glossy.npz")
    ball = data.object_id == 0
    assert not np.allclose(g[ball], f[ball], rtol=0.05)
    np.testing.assert_allclose(g[~ball], f[~ball], rtol=0.2)  # the ground: same albedo


def test_relight_renders_a_glossy_scene(folder, tmp_path):
    assert main(["relight", str(folder / "glossy.toml"), "-t", str(folder / "glossy.npz"),
                 "--frames", "2", "-o", str(tmp_path / "r"), "-q"]) == 0
    assert len(list((tmp_path / "r").glob("*.png"))) == 2


def test_a_glossy_scene_refuses_a_diffuse_transfer(folder, capsys):
    d = folder
    assert main(["render", str(d / "glossy.toml"), "-t", str(d / "diffuse.npz"), "-o",
                 str(d / "x.png")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("prt: error: ") and "has glossy materials" in err[-1]
    assert "kind scalar" in err[-1] and not (d / "x.png").exists()


def test_vertex_radiance_needs_a_npy_name(folder, capsys):
    d = folder
    assert main(["render", str(d / "glossy.toml"), "-t", str(d / "glossy.npz"), "-o",
                 str(d / "y.png"), "--vertex-radiance", str(d / "v.txt")]) == 1
    assert "--vertex-radiance" in (err := capsys.readouterr().err) and "end in .npy" in err
    assert not (d / "y.png").exists()


def test_compressed_glossy_transfer_renders_through_the_cli(folder, capsys):
    """A compressed glossy file renders and gives vertex radiance like any other; with a
    cluster per glossy matrix and every vector component it is the same image."""
    d = folder
    G = int(np.count_nonzero(transferfile.load(d / "glossy.npz").coeffs.rows >= 0))
    images = {}
    for name, K, N in (("plain", None, None), ("exact", G, 9), ("lossy", 6, 4)):
        t = d / "glossy.npz"
        if K is not None:
            t = d / f"glossy_{name}.npz"
            assert main(["compress", str(d / "glossy.npz"), "-o", str(t), "--clusters",
                         str(K), "--components", str(N)]) == 0
            assert "matrix" in capsys.readouterr().out
            assert transferfile.load(t).kind == "cpca_glossy"
        assert main(["render", str(d / "glossy.toml"), "-t", str(t), "-o",
                     str(d / f"c_{name}.exr"), "--vertex-radiance",
                     str(d / f"c_{name}.npy"), "-q"]) == 0
        images[name] = exr.read(d / f"c_{name}.exr").pixels, np.load(d / f"c_{name}.npy")
    for a, b in zip(images["exact"], images["plain"], strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-5)
    img, plain = images["lossy"][0], images["plain"][0]
    assert 0 < np.abs(img - plain).max() < 0.2 * plain.max()


def test_compress_storage_flags_through_the_cli(folder, capsys):
    """``--float16-basis`` writes float16 means and components (layout 3) that render;
    ``--share-channels`` needs per-channel matrices: one line, exit 1, nothing written."""
    d = folder
    t = d / "glossy_half.npz"
    assert main(["compress", str(d / "glossy.npz"), "-o", str(t), "--clusters", "6",
                 "--components", "4", "--float16-basis", "-q"]) == 0
    c = transferfile.load(t).coeffs
    assert c.matrix.means.dtype == c.matrix.bases.dtype == np.float16
    assert c.matrix.means.shape[1] == 9 * 10 // 2  # shadowed: symmetric, upper triangles
    assert main(["render", str(d / "glossy.toml"), "-t", str(t), "-o",
                 str(d / "half.exr"), "-q"]) == 0
    capsys.readouterr()
    bad = d / "glossy_shared.npz"
    assert main(["compress", str(d / "glossy.npz"), "-o", str(bad), "--clusters", "6",
                 "--components", "4", "--share-channels", "-q"]) == 1
    err = capsys.readouterr().err.strip()
    assert "--share-channels needs" in err and "glossy_channel" in err and "\n" not in err
    assert not bad.exists()


def test_compress_metric_through_the_cli(folder, capsys):
    """``--metric radiance`` is the default and weights the matrices' outputs by the
    file's materials (a different fit from ``--metric transfer``, whose bases are
    orthonormal plainly); the vector part is the same either way."""
    d = folder
    fits = {}
    for name, flags in (("default", []), ("radiance", ["--metric", "radiance"]),
                        ("transfer", ["--metric", "transfer"])):
        t = d / f"glossy_{name}.npz"
        assert main(["compress", str(d / "glossy.npz"), "-o", str(t), "--clusters", "6",
                     "--components", "4", "-q", *flags]) == 0
        fits[name] = transferfile.load(t).coeffs
    assert np.array_equal(fits["default"].matrix.bases, fits["radiance"].matrix.bases)
    assert not np.allclose(fits["radiance"].matrix.bases, fits["transfer"].matrix.bases)
    B = fits["transfer"].matrix.bases[0].astype(np.float64)
    np.testing.assert_allclose(B @ B.T, np.eye(4), atol=1e-5)
    assert np.array_equal(fits["radiance"].vector.bases, fits["transfer"].vector.bases)
    capsys.readouterr()
    with pytest.raises(SystemExit) as exc:  # argparse's usage error, exit 2
        main(["compress", str(d / "glossy.npz"), "-o", str(d / "x.npz"), "--clusters", "6",
              "--components", "4", "--metric", "lighting"])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "--metric" in err[-1] and "lighting" in err[-1]
    assert not (d / "x.npz").exists()
