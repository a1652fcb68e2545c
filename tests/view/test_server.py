"""The ``prt view`` server and command: only its own files, refusals at start, a taken
port, Ctrl-C, --timeout and --export (no browser needed)."""

import http.client
import os
import signal
import socket
import subprocess
import sys

import pytest
from support import ctrl_c_able
from support.browser import Served

from prt.cli import main

FILES = {"index.html": b"<p>page</p>", "scene.json": b"{}", "mesh.bin": b"\x00\x01"}


@pytest.fixture
def served():
    s = Served(FILES, timeout=60)
    yield s
    s.close()


def get(served, path):
    conn = http.client.HTTPConnection("127.0.0.1", served.httpd.server_address[1], timeout=10)
    conn.putrequest("GET", path, skip_accept_encoding=True)
    conn.endheaders()
    r = conn.getresponse()
    body = r.read()
    conn.close()
    return r.status, body


def test_serves_its_files(served):
    assert get(served, "/") == (200, b"<p>page</p>")
    assert get(served, "/scene.json?x=1") == (200, b"{}")
    assert get(served, "/mesh.bin") == (200, b"\x00\x01")


@pytest.mark.parametrize("path", [
    "/../", "/../etc/passwd", "/%2e%2e/%2e%2e/etc/passwd", "/..%2fetc%2fpasswd",
    "//etc/passwd", "/etc/passwd", "/static/index.html", "/./index.html",
    "/index.html/", "/" + os.path.abspath(__file__), "/%00", "/nope.bin"])
def test_anything_else_is_a_bare_404(served, path):
    assert get(served, path) == (404, b"")


def test_a_wrong_transfer_scene_pair_is_refused(scene, tmp_path, capsys):
    other = tmp_path / "other.toml"
    other.write_text((scene / "scene.toml").read_text()
                     .replace("resolution = 6", "resolution = 5")
                     .replace('"ball.ply"', f'"{scene / "ball.ply"}"')
                     .replace('"sky.exr"', f'"{scene / "sky.exr"}"'))
    assert main(["view", str(other), "-t", str(scene / "t.npz"), "--timeout", "1"]) == 1
    err = capsys.readouterr().err.strip()
    assert "t.npz has" in err and "vertices" in err and "another scene" in err
    assert len(err.splitlines()) == 1
    assert main(["precompute", str(other), "-o", str(tmp_path / "o.npz"), "-q"]) == 0
    # transfer files the page switches between must share the mesh
    from prt.errors import PrtError
    from prt.io import transferfile
    from prt.view.data import check_same_mesh

    t, o = transferfile.load(scene / "t.npz"), transferfile.load(tmp_path / "o.npz")
    with pytest.raises(PrtError, match="o.npz has 234 vertices but t.npz has 260"):
        check_same_mesh(t, o, "t.npz", "o.npz")
    moved = transferfile.load(scene / "t.npz")
    moved.positions[0] += 0.01
    with pytest.raises(PrtError, match="different meshes"):
        check_same_mesh(t, moved, "t.npz", "m.npz")


def test_a_port_in_use_is_one_clear_line(scene, capsys):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        assert main(["view", str(scene / "scene.toml"), "-t", str(scene / "t.npz"),
                     "--port", str(port), "--timeout", "1"]) == 1
    err = capsys.readouterr().err.strip()
    assert err == (f"prt: error: port {port} on 127.0.0.1 is in use (another prt view?): "
                   "give another --port, or --port 0 for a free one")


def test_timeout_stops_the_server_by_itself(scene, capsys):
    assert main(["view", str(scene / "scene.toml"), "-t", str(scene / "t.npz"), "--port", "0",
                 "--timeout", "0.5"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("prt view: http://127.0.0.1:") and "Ctrl-C stops" in out


def test_ctrl_c_stops_cleanly(scene):
    proc = subprocess.Popen(
        [sys.executable, "-m", "prt", "view", str(scene / "scene.toml"), "-t",
         str(scene / "t.npz"), "--port", "0", "--timeout", "120"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=ctrl_c_able)
    try:
        line = proc.stdout.readline()
        assert line.startswith("prt view: http://127.0.0.1:"), line
        port = int(line.split("127.0.0.1:")[1].split("/")[0])
        conn = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
        conn.request("GET", "/scene.json")
        assert conn.getresponse().status == 200
        conn.close()
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode in (0, 130)
    assert "Traceback" not in err
    assert "stopped" in out


def test_export_writes_a_new_folder_atomically(scene, tmp_path, capsys):
    out = tmp_path / "site"
    args = ["view", str(scene / "scene.toml"), "-t", str(scene / "t.npz"), "--export", str(out)]
    assert main(args) == 0
    assert "python -m http.server" in capsys.readouterr().out
    names = sorted(p.name for p in out.iterdir())
    assert names == ["envmap-0.bin", "gpu.js", "index.html", "mesh.bin", "prt-view.js", "scene.json",
                     "shaders.js", "shrotation.js", "transfer-0.bin"]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".site")]  # no temp left
    assert main(args) == 1  # never overwrites
    assert "exists" in capsys.readouterr().err


def test_glossy_transfer_leaves_its_glossy_vertices_to_the_per_pixel_pass(scene):
    import numpy as np

    from prt.io import transferfile
    from prt.view.data import plain_transfer

    data = transferfile.load(scene / "g.npz")
    got = plain_transfer(data, "g.npz")
    glossy = got.glossy_rows
    assert 0 < glossy.size < data.positions.shape[0]  # the ball, not the ground
    assert np.all(got.vector[glossy] == 0)
    rest = np.setdiff1d(np.arange(data.positions.shape[0]), glossy)
    np.testing.assert_array_equal(got.vector[rest], data.coeffs.vector[rest])
    assert got.matrix.dtype == np.float32 and np.abs(got.matrix).max() > 0


def test_compressed_and_float16_transfer_are_decoded_for_the_page(scene, tmp_path):
    import numpy as np

    from prt.io import transferfile
    from prt.view.data import plain_transfer

    assert main(["compress", str(scene / "t.npz"), "-o", str(tmp_path / "c.npz"),
                 "--clusters", "4", "--components", "3", "-q"]) == 0
    assert main(["precompute", str(scene / "scene.toml"), "-o", str(tmp_path / "h.npz"),
                 "--float16", "-q"]) == 0
    c = transferfile.load(tmp_path / "c.npz")
    assert c.kind == "cpca_scalar"
    got = plain_transfer(c, "c.npz")
    assert got.dtype == np.float32 and got.shape == (c.positions.shape[0], 9)
    np.testing.assert_allclose(got, c.coeffs.reconstruct().reshape(got.shape), atol=1e-6)
    plain = transferfile.load(scene / "t.npz").coeffs
    assert 0 < np.abs(got - plain).max() < 0.5 * np.abs(plain).max()  # lossy, close
    h = transferfile.load(tmp_path / "h.npz")
    assert h.coeffs.dtype == np.float16
    np.testing.assert_array_equal(plain_transfer(h, "h.npz"), h.coeffs.astype(np.float32))


def test_another_host_than_loopback_is_warned_about(scene, capsys):
    # 127.0.0.2 is still loopback (nothing leaves the machine) but not the default
    assert main(["view", str(scene / "scene.toml"), "-t", str(scene / "t.npz"), "--host",
                 "127.0.0.2", "--port", "0", "--timeout", "0.3"]) == 0
    captured = capsys.readouterr()
    assert "listening on 127.0.0.2, not 127.0.0.1" in captured.err
    assert "http://127.0.0.2:" in captured.out


@pytest.mark.parametrize("spp", ["3", "0", "81"])
def test_spp_that_is_not_a_grid_is_refused_in_one_line(scene, tmp_path, capsys, spp):
    # the page samples prt render's k x k stratified grid; other counts use seeded
    # jitter in prt render, which the page does not reproduce
    assert main(["view", str(scene / "scene.toml"), "-t", str(scene / "t.npz"), "--spp", spp,
                 "--export", str(tmp_path / "site"), "-q"]) == 1
    err = capsys.readouterr().err.strip()
    assert f"--spp {spp}" in err and "perfect square" in err
    assert len(err.splitlines()) == 1 and not (tmp_path / "site").exists()
