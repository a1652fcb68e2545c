"""``prt precompute`` end to end: output file, summary line, overrides, determinism,
--resume after an interruption, and one-line errors with exit code 1."""

import numpy as np
import pytest
import trimesh
from support import ctrl_c_able, interrupt_after

from prt.cli import main
from prt.cli.precompute import checkpoint_folder
from prt.io import scene as scenemod
from prt.io import transferfile
from prt.settings import TransferSettings
from prt.transfer import compute as transfer

SCENE = """\
[transfer]
order = 3
mode = "shadowed"
samples = 16
seed = 3

[[object]]
name = "ball"
mesh = "ball.ply"
translate = [0.0, 1.0, 0.0]
albedo = [0.6, 0.6, 0.6]

[ground]
size = [4.0, 4.0]
resolution = 90
"""


@pytest.fixture
def scene_file(tmp_path):
    # ~11k vertices x 16 samples: six chunks of prt.constants.MIN_CHUNK_RAYS, so an
    # interruption after two leaves work to resume
    trimesh.creation.icosphere(4).export(tmp_path / "ball.ply")
    p = tmp_path / "scene.toml"
    p.write_text(SCENE)
    return p


def test_precompute_writes_a_loadable_file_and_a_summary(scene_file, tmp_path, capsys):
    out = tmp_path / "out" / "t.npz"
    assert main(["precompute", str(scene_file), "-o", str(out)]) == 0
    summary = capsys.readouterr().out.strip().splitlines()[-1]
    sc = scenemod.load(scene_file)
    d = transferfile.load(out, scene_hash=sc.hash)
    V = d.positions.shape[0]
    assert summary.startswith(f"prt precompute: {V} vertices, {V * 16} rays, ")
    assert "M rays/s" in summary
    assert d.coeffs.shape == (V, 9) and d.mode == "shadowed" and d.samples == 16
    assert d.object_names == ["ball", "ground"]
    # the file holds exactly what the library computes for the scene
    ref = transfer.compute(sc.build(), TransferSettings(order=3, mode="shadowed", samples=16, seed=3))
    assert d.coeffs.tobytes() == ref.coeffs.tobytes()
    assert not checkpoint_folder(out).exists()


def test_double_sided_object_is_written_with_its_twin_layer(scene_file, tmp_path):
    text = scene_file.read_text().replace('albedo = [0.6, 0.6, 0.6]\n',
                                          'albedo = [0.6, 0.6, 0.6]\ndouble_sided = true\n')
    text = text.replace("resolution = 90", "resolution = 8")
    scene_file.write_text(text)
    out = tmp_path / "two.npz"
    assert main(["precompute", str(scene_file), "-o", str(out), "-q"]) == 0
    d = transferfile.load(out)
    m = scenemod.load(scene_file).build()
    n_ball = len(trimesh.creation.icosphere(4).faces)
    assert d.twins.n_traced == n_ball + 128 == m.twins.n_traced
    np.testing.assert_array_equal(d.twins.face_twin, m.twins.face_twin)
    assert d.faces.shape[0] == n_ball + 128 + n_ball
    # the ball's outside (its first vertices) and inside (twins) differ: the inside of
    # a closed ball sees nothing
    V = d.positions.shape[0]
    assert d.coeffs.shape == (V, 9) and np.all(d.coeffs[-1] == 0.0) and d.coeffs[0, 0] > 0


def test_overrides_and_byte_identical_reruns(scene_file, tmp_path):
    args = ["precompute", str(scene_file), "--mode", "interreflected", "--order", "2",
            "--samples", "8", "--bounces", "1", "--seed", "5", "-q"]
    assert main(args + ["-o", str(tmp_path / "a.npz")]) == 0
    assert main(args + ["-o", str(tmp_path / "b.npz"), "--threads", "1"]) == 0
    a = (tmp_path / "a.npz").read_bytes()
    assert a == (tmp_path / "b.npz").read_bytes()
    d = transferfile.load(tmp_path / "a.npz")
    assert (d.order, d.mode, d.samples, d.bounces, d.seed) == (2, "interreflected", 8, 1, 5)
    assert d.coeffs.shape[1:] == (4, 3)


def test_vertex_transfer_flag(scene_file, tmp_path):
    sc = scenemod.load(scene_file)
    for vt in ("point", "face_limit"):
        out = tmp_path / f"{vt}.npz"
        assert main(["precompute", str(scene_file), "-o", str(out), "--samples", "16",
                     "--vertex-transfer", vt, "-q"]) == 0
        d = transferfile.load(out)
        assert d.vertex_transfer == vt
        want = transfer.compute(sc.build(), sc.transfer.override(samples=16,
                                                                  vertex_transfer=vt))
        assert np.asarray(d.coeffs).tobytes() == np.asarray(want.coeffs).tobytes()


def test_resume_after_interruption_gives_the_same_bytes(scene_file, tmp_path, capsys):
    fresh = tmp_path / "fresh.npz"
    assert main(["precompute", str(scene_file), "-o", str(fresh), "-q"]) == 0
    out = tmp_path / "resumed.npz"
    # interrupt the identical job after two chunks (as Ctrl-C would), leaving the
    # checkpoint the CLI looks for
    sc = scenemod.load(scene_file)
    with pytest.raises(KeyboardInterrupt):
        transfer.compute(sc.build(), TransferSettings(order=3, mode="shadowed", samples=16, seed=3),
                         checkpoint=checkpoint_folder(out), progress=interrupt_after(2))
    assert any(checkpoint_folder(out).glob("chunk_*.npz"))
    capsys.readouterr()
    assert main(["precompute", str(scene_file), "-o", str(out), "--resume"]) == 0
    summary = capsys.readouterr().out.strip().splitlines()[-1]
    V = transferfile.load(out).positions.shape[0]
    rays = int(summary.split(" vertices, ")[1].split(" rays")[0])
    assert rays < V * 16  # finished chunks were not cast again
    assert out.read_bytes() == fresh.read_bytes()
    assert not checkpoint_folder(out).exists()


def test_ctrl_c_keeps_the_checkpoint_and_exits_130(scene_file, tmp_path, monkeypatch, capsys):
    from prt.transfer import refine as refinement  # the CLI computes through refine

    real = transfer.compute

    def interrupted(*a, **k):
        k["progress"] = interrupt_after(1)
        return real(*a, **k)

    monkeypatch.setattr(refinement, "compute", interrupted)
    out = tmp_path / "t.npz"
    assert main(["precompute", str(scene_file), "-o", str(out)]) == 130
    err = capsys.readouterr().err
    assert "--resume" in err and not out.exists()
    assert (checkpoint_folder(out) / "manifest.json").is_file()


def test_ctrl_c_that_a_library_turns_into_its_own_error_still_exits_130(
        scene_file, tmp_path, monkeypatch, capsys):
    """A library whose cleanup fails on the state a Ctrl-C left (zipfile's ValueError on
    a half-open member) raises its own error: the command still says interrupted, exits
    130 and keeps the finished chunks for --resume, with no traceback."""
    from prt.transfer.store import ChunkStore

    real = ChunkStore.save_many
    calls = []

    def save_then_ctrl_c(self, chunks):
        calls.append(1)
        if len(calls) == 3:
            try:
                raise KeyboardInterrupt
            finally:
                raise ValueError("Can't close the ZIP file while there is an open writing "
                                 "handle on it")
        real(self, chunks)

    monkeypatch.setattr(ChunkStore, "save_many", save_then_ctrl_c)
    out = tmp_path / "t.npz"
    assert main(["precompute", str(scene_file), "-o", str(out), "-q"]) == 130
    err = capsys.readouterr().err
    assert "prt: interrupted" in err and "--resume" in err and "Traceback" not in err
    assert len(list(checkpoint_folder(out).glob("chunk_*.npz"))) == 2 and not out.exists()

    def bug(self, chunks):
        raise ValueError("a bug")

    monkeypatch.setattr(ChunkStore, "save_many", bug)
    with pytest.raises(ValueError, match="a bug"):  # a bug without a Ctrl-C: a traceback
        main(["precompute", str(scene_file), "-o", str(out), "-q", "--resume"])


def test_ctrl_c_while_the_commands_import_exits_130(monkeypatch, capsys):
    """A Ctrl-C in the first second lands in an import (numpy's own turns it into an
    ImportError): interrupted, 130, no traceback."""
    import prt.cli

    def import_module(name):
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt:
            raise ImportError("importing the numpy C-extensions failed") from None

    monkeypatch.setattr(prt.cli.importlib, "import_module", import_module)
    assert main(["precompute", "x.toml", "-o", "o.npz"]) == 130
    assert capsys.readouterr().err == "prt: interrupted\n"


@pytest.mark.parametrize(("edit", "args", "match"), [
    (None, ["--samples", "-3"], "samples must be a positive integer, got -3"),
    (None, ["--order", "0"], "order"),
    (("albedo", "albdeo"), [], "unknown key 'albdeo'"),
    (("ball.ply", "missing.ply"), [], "missing.ply' not found"),
    (("ball.ply", "corrupt.obj"), [], "corrupt|no triangles"),
    (("ball.ply", "empty.obj"), [], "no triangles"),
    (("ball.ply", "nan.obj"), [], "NaN"),
    (("translate = [0.0, 1.0, 0.0]", "scale = [1.0, 0.0, 1.0]"), [], "non-zero"),
    (("translate = [0.0, 1.0, 0.0]",
      "matrix = [[1,0,0,0],[0,1,0,0],[0,2,0,0],[0,0,0,1]]"), [], "not invertible"),
    (None, ["--refine", "many"], "--refine must be N or N,TOLERANCE, got 'many'"),
    (None, ["--refine", "20000,0"], "--refine tolerance must be a positive number, got 0"),
    (None, ["--refine", "100"], "--refine max_vertices 100 must exceed the mesh's"),
    (("seed = 3", "seed = 3\nrefine = { max_vertices = -1 }"), [],
     r"scene\.toml:\d+: \[transfer\] refine max_vertices must be"),
])
def test_bad_input_is_one_line_exit_1(scene_file, tmp_path, capsys, edit, args, match):
    (tmp_path / "corrupt.obj").write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(range(256)) * 4)
    (tmp_path / "empty.obj").write_text("")
    (tmp_path / "nan.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 nan\nf 1 2 3\n")
    if edit is not None:
        scene_file.write_text(SCENE.replace(*edit))
    code = main(["precompute", str(scene_file), "-o", str(tmp_path / "o.npz"), *args])
    err = capsys.readouterr().err.strip()
    assert code == 1
    assert err.startswith("prt: error: ") and "\n" not in err and "Traceback" not in err
    import re
    assert re.search(match, err), err
    assert not (tmp_path / "o.npz").exists()


def test_missing_scene_and_usage_errors(tmp_path, capsys):
    assert main(["precompute", str(tmp_path / "none.toml"), "-o", str(tmp_path / "o.npz")]) == 1
    assert "not found" in capsys.readouterr().err
    with pytest.raises(SystemExit) as info:
        main(["precompute", "x.toml"])  # -o is required
    assert info.value.code == 2
    with pytest.raises(SystemExit) as info:
        main(["precompute", "x.toml", "-o", "o", "--bounces", "2", "--tolerance", "0.1"])
    assert info.value.code == 2


def test_float16_option(scene_file, tmp_path):
    out = tmp_path / "h.npz"
    assert main(["precompute", str(scene_file), "-o", str(out), "--float16", "-q"]) == 0
    d = transferfile.load(out)
    assert d.coeffs.dtype == np.float16


@pytest.mark.slow
@pytest.mark.parametrize("sig", ["SIGINT", "SIGKILL"])
def test_real_interruption_then_resume(tmp_path, sig):
    """A real ``prt precompute`` process is interrupted (Ctrl-C's SIGINT, or SIGKILL)
    once some chunks are checkpointed; ``--resume`` then writes the same bytes as an
    uninterrupted run."""
    import signal
    import subprocess
    import sys
    import time

    trimesh.creation.icosphere(4).export(tmp_path / "ball.ply")
    scene_file = tmp_path / "scene.toml"
    scene_file.write_text(SCENE.replace("samples = 16", "samples = 2048"))
    out = tmp_path / "t.npz"
    cmd = [sys.executable, "-m", "prt", "precompute", str(scene_file), "-o", str(out), "-q"]
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True, preexec_fn=ctrl_c_able)
    deadline = time.time() + 120
    while len(list(checkpoint_folder(out).glob("chunk_*.npz"))) < 2:
        assert proc.poll() is None and time.time() < deadline, "finished too soon"
        time.sleep(0.02)
    proc.send_signal(getattr(signal, sig))
    _, err = proc.communicate(timeout=120)
    if sig == "SIGINT":
        assert proc.returncode == 130 and "--resume" in err and "Traceback" not in err, err
    else:
        assert proc.returncode == -signal.SIGKILL
    assert not out.exists()
    done = len(list(checkpoint_folder(out).glob("chunk_*.npz")))
    assert done >= 2
    subprocess.run(cmd + ["--resume"], check=True)
    fresh = tmp_path / "fresh.npz"
    subprocess.run(cmd[:-3] + ["-o", str(fresh), "-q"], check=True)
    assert out.read_bytes() == fresh.read_bytes()


def test_refine_writes_the_refined_mesh_and_a_summary(scene_file, tmp_path, capsys):
    """--refine N[,t]: the file holds the refined mesh with its transfer (what the
    library computes), the summary line says vertices before and after, rounds and the
    largest remaining edge change, and the file renders as any other."""
    from prt.geometry.camera import Camera
    from prt.render.renderer import Renderer
    from prt.transfer.refine import refine

    out = tmp_path / "r.npz"
    sc = scenemod.load(scene_file)
    V0 = sc.build().positions.shape[0]
    assert main(["precompute", str(scene_file), "-o", str(out), "--refine",
                 f"{V0 + 3000},0.1"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    d = transferfile.load(out, scene_hash=sc.hash)
    V = d.positions.shape[0]
    assert V0 < V <= V0 + 3000
    assert lines[-2].startswith(f"prt precompute: refined {V0} -> {V} vertices in ")
    assert "largest remaining edge change" in lines[-2] and "(tolerance 0.1)" in lines[-2]
    assert lines[-1].startswith(f"prt precompute: {V} vertices, ")
    want = refine(sc.build(), sc.transfer.override(refine=f"{V0 + 3000},0.1"))
    assert d.coeffs.tobytes() == want.result.coeffs.tobytes()
    assert d.faces.tolist() == want.mesh.faces.tolist()
    assert not checkpoint_folder(out).exists()
    cam = Camera(origin=(0.0, 2.0, 4.0), target=(0.0, 0.5, 0.0), width=32, height=24)
    img = Renderer.from_transfer(d, cam, spp=1).frame(np.eye(9, 3))
    assert np.all(np.isfinite(img)) and img.max() > 0
