"""``prt precompute --cluster`` and ``[transfer] cluster``: the file written on a Dask
cluster equals the local one array for array in every mode; the summary names the
workers and retries; a bad spec or an unreachable scheduler is one line, exit 1; the
cluster line does not change the scene's hash (the result does not depend on it)."""

import re
import socket

import numpy as np
import pytest
import trimesh
from support.cluster import local_cluster

from prt.cli import main
from prt.io import scene as scenemod
from prt.settings import MODES

pytest.importorskip("distributed")

SCENE = """\
[transfer]
order = 3
mode = "shadowed"
samples = 16
seed = 3
{cluster}
[[object]]
name = "ball"
mesh = "ball.ply"
translate = [0.0, 1.0, 0.0]
albedo = [0.6, 0.6, 0.6]

[ground]
size = [4.0, 4.0]
resolution = 12
"""


@pytest.fixture(scope="module")
def cluster():
    with local_cluster(2) as c:
        yield c


@pytest.fixture
def scene_file(tmp_path):
    trimesh.creation.icosphere(3).export(tmp_path / "ball.ply")
    p = tmp_path / "scene.toml"
    p.write_text(SCENE.format(cluster=""))
    return p


def _arrays(path):
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


@pytest.mark.parametrize("mode", MODES)
def test_the_cluster_file_equals_the_local_file(scene_file, tmp_path, cluster, mode, capsys):
    local, far = tmp_path / "local.npz", tmp_path / "far.npz"
    base = ["precompute", str(scene_file), "--mode", mode, "--bounces", "2", "--samples", "128"]
    assert main(base + ["-o", str(local), "--threads", "2"]) == 0
    assert main(base + ["-o", str(far), "--cluster", cluster.scheduler_address]) == 0
    summary = capsys.readouterr().out.strip().splitlines()[-1]
    a, b = _arrays(local), _arrays(far)
    assert sorted(a) == sorted(b)
    for k in a:
        assert a[k].dtype == b[k].dtype and np.array_equal(a[k], b[k]), k
    if mode != "unshadowed":  # a closed form starts no cluster
        # 4 chunks of 32768 rays: one worker may take them all while the other warms up
        assert re.search(f" on {cluster.scheduler_address}: (1 worker|2 workers) seen, "
                         f"0 tasks retried -> ", summary), summary


def test_scene_cluster_key_runs_there_and_threads_run_here(scene_file, tmp_path, cluster,
                                                          capsys):
    plain_hash = scenemod.load(scene_file).hash
    scene_file.write_text(SCENE.format(cluster=f'cluster = "{cluster.scheduler_address}"\n'))
    sc = scenemod.load(scene_file)
    assert sc.cluster == cluster.scheduler_address
    assert sc.hash == plain_hash  # where it runs is not what it computes
    assert sc.transfer == scenemod.load(tmp_path / "scene.toml").transfer
    assert main(["precompute", str(scene_file), "-o", str(tmp_path / "a.npz")]) == 0
    assert re.search(r" on tcp://\S+: (1 worker|2 workers) seen", capsys.readouterr().out)
    assert main(["precompute", str(scene_file), "-o", str(tmp_path / "b.npz"),
                 "--threads", "1"]) == 0
    assert "workers seen" not in capsys.readouterr().out
    assert np.array_equal(_arrays(tmp_path / "a.npz")["coeffs"],
                          _arrays(tmp_path / "b.npz")["coeffs"])


def test_local_n_starts_its_own_cluster(scene_file, tmp_path, capsys):
    out = tmp_path / "t.npz"
    assert main(["precompute", str(scene_file), "-o", str(out), "--cluster", "local:1"]) == 0
    assert " on local:1: 1 worker seen, 0 tasks retried -> " in capsys.readouterr().out


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("spec, match", [
    ("local:0", "--cluster must be 'local:N' with N in 1..1024 worker processes, got 'local:0'"),
    ("http://x:1", "--cluster must be 'local:N' (N in 1..1024) or a scheduler address"),
    ("tcp://127.0.0.1:{port}", "cannot reach the Dask scheduler at tcp://127.0.0.1:{port} "
                               "within 10 s"),
])
def test_bad_or_unreachable_cluster_is_one_line_exit_1(scene_file, tmp_path, capsys, spec,
                                                       match):
    port = _free_port()
    out = tmp_path / "t.npz"
    assert main(["precompute", str(scene_file), "-o", str(out), "--cluster",
                 spec.format(port=port)]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("prt: error: " + match.format(port=port)) and "\n" not in err
    assert not out.exists()


def test_bad_scene_cluster_names_its_line(scene_file):
    scene_file.write_text(SCENE.format(cluster='cluster = "local:many"\n'))
    with pytest.raises(Exception) as exc:
        scenemod.load(scene_file)
    assert str(exc.value) == (f"{scene_file}:6: [transfer] cluster must be 'local:N' with N "
                              f"in 1..1024 worker processes, got 'local:many'")
