"""``prt compress`` and ``[transfer] compress`` end to end on a tiny scene: the
compressed file renders, relights and gives vertex radiance like any transfer file (the
same image at full rank), and bad input is one line."""

import numpy as np
import pytest
import trimesh

from prt.cli import main
from prt.io import exr, transferfile

SCENE = """
[camera]
origin = [0.0, 0.0, 3.0]
target = [0.0, 0.0, 0.0]
vfov = 45.0
width = 24
height = 20

[lighting]
envmap = "sky.exr"
layout = "latlong"

[transfer]
order = 3
mode = "shadowed"
samples = 16
{extra}

[[object]]
name = "ball"
mesh = "ball.ply"
albedo = [0.8, 0.7, 0.6]
"""


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    d = tmp_path_factory.mktemp("compress")
    trimesh.creation.icosphere(subdivisions=2).export(d / "ball.ply")
    sky = np.full((16, 32, 3), 0.2, np.float32)
    sky[:8] = (2.0, 1.0, 0.5)
    exr.write(d / "sky.exr", sky, {"envmap": "latlong"})
    (d / "scene.toml").write_text(SCENE.format(extra=""))
    assert main(["precompute", str(d / "scene.toml"), "-o", str(d / "t.npz"), "-q"]) == 0
    return d


def test_compress_renders_like_the_source(scene, capsys):
    s, t, c = scene / "scene.toml", scene / "t.npz", scene / "c.npz"
    assert main(["compress", str(t), "-o", str(c), "--clusters", "6", "--components",
                 "9"]) == 0
    line = capsys.readouterr().out
    assert "prt compress: K = 6, N = 9" in line and "smaller" in line and "%" in line
    data = transferfile.load(c)
    assert data.kind == "cpca_scalar" and data.coeffs.relative_error < 1e-6
    # deterministic: the same inputs and seed write the same bytes
    again = scene / "c2.npz"
    assert main(["compress", str(t), "-o", str(again), "--clusters", "6", "--components",
                 "9", "-q"]) == 0
    assert again.read_bytes() == c.read_bytes()
    for name, tf in (("a", t), ("b", c)):
        assert main(["render", str(s), "-t", str(tf), "-o", str(scene / f"{name}.exr"),
                     "--vertex-radiance", str(scene / f"{name}.npy"), "-q"]) == 0
    a, b = exr.read(scene / "a.exr").pixels, exr.read(scene / "b.exr").pixels
    assert a.max() > 0.1
    np.testing.assert_allclose(b, a, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(np.load(scene / "b.npy"), np.load(scene / "a.npy"),
                               rtol=1e-5, atol=1e-6)
    assert main(["relight", str(s), "-t", str(c), "--frames", "2", "--no-gif", "-o",
                 str(scene / "frames"), "-q"]) == 0
    # a lossy one: float16 weights, fewer components, still a close image
    assert main(["compress", str(t), "-o", str(c), "--clusters", "4", "--components",
                 "3", "--float16", "-q"]) == 0
    assert main(["render", str(s), "-t", str(c), "-o", str(scene / "c.exr"), "-q"]) == 0
    lossy = exr.read(scene / "c.exr").pixels
    assert 0 < np.abs(lossy - a).max() < 0.1 * a.max()


@pytest.mark.parametrize("flags, match", [
    (["--clusters", "0", "--components", "2"], "--clusters must be an integer >= 1"),
    (["--clusters", "100000", "--components", "2"], "--clusters must be at most the"),
    (["--clusters", "4", "--components", "10"], r"--components must be an integer in \[0, 9\]"),
    (["--clusters", "4", "--components", "-1"], r"--components must be an integer in"),
    (["--clusters", "4", "--components", "2", "--max-iterations", "0"],
     "--max-iterations must be an integer >= 1"),
])
def test_bad_parameters_are_one_line(scene, flags, match, capsys):
    assert main(["compress", str(scene / "t.npz"), "-o", str(scene / "x.npz"), *flags]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("prt: error: ")
    assert __import__("re").search(match, err), err
    assert not (scene / "x.npz").exists()


def test_a_compressed_or_missing_file_is_refused(scene, capsys):
    c = scene / "again.npz"
    assert main(["compress", str(scene / "t.npz"), "-o", str(c), "--clusters", "2",
                 "--components", "1", "-q"]) == 0
    assert main(["compress", str(c), "-o", str(scene / "y.npz"), "--clusters", "2",
                 "--components", "1"]) == 1
    assert "already compressed" in capsys.readouterr().err
    assert main(["compress", str(scene / "nope.npz"), "-o", str(scene / "y.npz"),
                 "--clusters", "2", "--components", "1"]) == 1
    assert "not found" in capsys.readouterr().err


def test_the_scene_key_compresses_the_precompute(scene, capsys):
    s = scene / "keyed.toml"
    s.write_text(SCENE.format(extra="compress = { clusters = 5, components = 9 }"))
    out = scene / "keyed.npz"
    assert main(["precompute", str(s), "-o", str(out)]) == 0
    assert "compressed K = 5, N = 9" in capsys.readouterr().out
    data = transferfile.load(out)
    assert data.kind == "cpca_scalar" and data.coeffs.clusters == 5
    # the same transfer as the uncompressed precompute, to rounding (full rank)
    plain = transferfile.load(scene / "t.npz").coeffs
    np.testing.assert_allclose(data.coeffs.reconstruct(), plain, atol=1e-5)
    assert main(["render", str(s), "-t", str(out), "-o", str(scene / "k.exr"), "-q"]) == 0
    for extra, match in (("compress = { clusters = 0, components = 1 }", "clusters must"),
                         ("compress = { clusters = 3 }", "must be a table"),
                         ("compress = { clusters = 5000, components = 1 }",
                          "compress clusters must be at most the 162 vertices")):
        s.write_text(SCENE.format(extra=extra))
        assert main(["precompute", str(s), "-o", str(scene / "z.npz"), "-q"]) == 1
        err = capsys.readouterr().err
        assert match in err and err.count("\n") == 1, err
        assert not (scene / "z.npz").exists()


def test_refinement_then_compression(scene, capsys):
    """A scene with both ``refine`` and ``compress``: the precompute refines first and
    compresses the refined transfer (the file holds the refined mesh, compressed)."""
    refine = "refine = { max_vertices = 400, tolerance = 0.001 }"
    plain, both = scene / "refined.toml", scene / "refined_c.toml"
    plain.write_text(SCENE.format(extra=refine))
    both.write_text(SCENE.format(extra=refine + "\ncompress = { clusters = 5, components = 9 }"))
    assert main(["precompute", str(plain), "-o", str(scene / "r.npz"), "-q"]) == 0
    assert main(["precompute", str(both), "-o", str(scene / "rc.npz")]) == 0
    out = capsys.readouterr().out
    assert "refined 162 -> " in out and "compressed K = 5, N = 9" in out
    r, rc = transferfile.load(scene / "r.npz"), transferfile.load(scene / "rc.npz")
    assert 162 < r.positions.shape[0] <= 400 and rc.kind == "cpca_scalar"
    np.testing.assert_array_equal(rc.positions, r.positions)
    np.testing.assert_array_equal(rc.faces, r.faces)
    np.testing.assert_allclose(rc.coeffs.reconstruct(), r.coeffs, atol=1e-5)


def test_error_instead_of_components(scene, capsys):
    """``--error E`` (and the scene's ``error = E``): variable rate, every cluster within
    E, the summary names the ranks; bad or missing targets are one line."""
    t, c = scene / "t.npz", scene / "e.npz"
    assert main(["compress", str(t), "-o", str(c), "--clusters", "6", "--error",
                 "0.1"]) == 0
    line = capsys.readouterr().out
    assert "per cluster" in line and "per vertex" in line, line
    rows = transferfile.load(c).coeffs
    plain = transferfile.load(t).coeffs.astype(np.float64)
    rec = rows.reconstruct().astype(np.float64)
    for k in range(6):
        at = rows.cluster == k
        err = ((plain[at] - rec[at]) ** 2).sum()
        assert err <= 0.1 ** 2 * (plain[at] ** 2).sum() * 1.001
    assert rows.ranks.max() < 9 and rows.nbytes < transferfile.load(t).coeffs.nbytes
    for flags, match in ((["--error", "0"], r"--error must be a relative RMS error in \(0, 1\)"),
                         (["--error", "nan"], "--error must be"),
                         (["--error", "1.5"], "--error must be"),
                         (["--error", "0.1", "--components", "2"], "not allowed with"),
                         ([], "one of the arguments --components --error is required")):
        with pytest.raises(SystemExit) if not flags or "--components" in flags else \
                __import__("contextlib").nullcontext():
            code = main(["compress", str(t), "-o", str(scene / "x.npz"), "--clusters", "4",
                         *flags])
            assert code == 1
        err = capsys.readouterr().err
        assert __import__("re").search(match, err), err
        assert not (scene / "x.npz").exists()
    s = scene / "rate.toml"
    s.write_text(SCENE.format(extra="compress = { clusters = 5, error = 0.01 }"))
    assert main(["precompute", str(s), "-o", str(scene / "r.npz"), "-q"]) == 0
    assert transferfile.load(scene / "r.npz").coeffs.relative_error <= 0.01
    for extra in ("compress = { clusters = 5, error = 0.0 }",
                  "compress = { clusters = 5, error = 0.1, components = 2 }"):
        s.write_text(SCENE.format(extra=extra))
        assert main(["precompute", str(s), "-o", str(scene / "z.npz"), "-q"]) == 1
        err = capsys.readouterr().err
        assert "compress" in err and err.count("\n") == 1, err


def test_max_iterations_caps_the_fit(scene, capsys):
    """--max-iterations I stops the fit after I rounds: what it writes is the capped
    fit of the library (same bytes), never better than the fit run to convergence, and
    for this file worse after one round (so the cap really acts)."""
    from prt.compress.cpca import fit
    from prt.compress.transfer import compress

    t = scene / "t.npz"
    runs = {}
    for cap in ("1", "100"):
        out = scene / f"cap{cap}.npz"
        assert main(["compress", str(t), "-o", str(out), "--clusters", "4", "--components",
                     "2", "--max-iterations", cap, "-q"]) == 0
        runs[cap] = transferfile.load(out).coeffs
    source = transferfile.load(t)
    X = np.asarray(source.coeffs, np.float64).reshape(source.coeffs.shape[0], -1)
    assert fit(X, 4, 2, max_iterations=100).iterations > 1  # the default does iterate
    direct = compress(source.coeffs, source.kind, 4, 2, max_iterations=1)
    np.testing.assert_array_equal(runs["1"].weights, direct.weights)
    np.testing.assert_array_equal(runs["1"].cluster, direct.cluster)
    assert runs["1"].relative_error > runs["100"].relative_error
