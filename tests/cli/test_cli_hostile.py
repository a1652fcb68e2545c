"""Red-team regressions: hostile input to the CLI gives one ``prt: error:`` line, exit 1.

Every case here once ended in a Python traceback (or a numpy out-of-memory traceback)
instead of the CLI contract: one line on stderr, exit code 1, no partial output.
"""

import numpy as np
import pytest
import trimesh
from support import GRACE

from prt import atomic
from prt.cli import main
from prt.errors import PrtError
from prt.geometry.camera import Camera
from prt.io import exr

SCENE = """
[camera]
origin = [0.0, 0.0, 3.0]
target = [0.0, 0.0, 0.0]
vfov = 45.0
width = {width}
height = 8

[lighting]
envmap = "env.exr"

[transfer]
order = 2
mode = "unshadowed"

[[object]]
name = "ball"
mesh = "ball.ply"
"""


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    d = tmp_path_factory.mktemp("hostile")
    trimesh.creation.icosphere(subdivisions=1).export(d / "ball.ply")
    exr.write(d / "env.exr", np.ones((8, 16, 3), np.float32))
    (d / "scene.toml").write_text(SCENE.format(width=8))
    (d / "not_a_folder").write_text("a file, so nothing can be created beneath it")
    assert main(["precompute", str(d / "scene.toml"), "-o", str(d / "t.npz"), "-q"]) == 0
    return d


def _one_error_line(capsys, *words):
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("prt: error: "), err
    assert "Traceback" not in err[0]
    for w in words:
        assert w in err[0], err[0]
    return err[0]


def test_light_output_is_a_folder(scene, capsys):
    folder = scene / "a_folder"
    folder.mkdir()
    assert main(["light", str(scene / "env.exr"), "--order", "2", "-o", str(folder), "-q"]) == 1
    _one_error_line(capsys, "a_folder", "folder")
    assert folder.is_dir() and not any(folder.iterdir())


@pytest.mark.parametrize("argv", [
    ["light", "{d}/env.exr", "--order", "2", "-o", "{bad}/l.json"],
    ["light", "{d}/env.exr", "--order", "2", "-o", "{d}/l.json", "--preview", "{bad}/p.png"],
    ["render", "{d}/scene.toml", "-t", "{d}/t.npz", "-o", "{bad}/a.png"],
    ["render", "{d}/scene.toml", "-t", "{d}/t.npz", "-o", "{bad}/a.exr"],
    ["precompute", "{d}/scene.toml", "-o", "{bad}/t.npz"],
    ["relight", "{d}/scene.toml", "-t", "{d}/t.npz", "-o", "{bad}/anim", "--frames", "1"],
], ids=["light", "preview", "render-png", "render-exr", "precompute", "relight"])
def test_unwritable_output_folder(scene, capsys, argv):
    # The output's parent is a regular file: mkdir fails with NotADirectoryError, the
    # portable stand-in for a read-only folder (the tests may run as root).
    bad = scene / "not_a_folder"
    args = [a.format(d=scene, bad=bad) for a in argv]
    assert main(args + ["-q"]) == 1
    _one_error_line(capsys, str(bad))


def test_atomic_path_names_the_output_and_leaves_nothing(tmp_path):
    target = tmp_path / "out.bin"
    target.mkdir()
    with pytest.raises(PrtError, match="folder"):  # was IsADirectoryError from os.replace
        atomic.write_bytes(target, b"x")
    assert target.is_dir() and not any(target.iterdir())
    (tmp_path / "f.txt").write_text("file")
    bad = tmp_path / "f.txt" / "sub" / "x.bin"
    with pytest.raises(PrtError) as info:  # the output's name and what is in the way
        atomic.write_bytes(bad, b"x")
    assert str(bad) in str(info.value) and "'" + str(tmp_path / "f.txt") + "' is a file" in str(
        info.value)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.txt", "out.bin"]


def test_absurd_camera_size_in_scene_is_an_error(scene, capsys):
    # width = 10**11 used to reach camera.rays and die allocating 23 TiB
    (scene / "wide.toml").write_text(SCENE.format(width=10**11))
    assert main(["render", str(scene / "wide.toml"), "-t", str(scene / "t.npz"),
                 "-o", str(scene / "wide.png"), "-q"]) == 1
    _one_error_line(capsys, "16384")
    assert not (scene / "wide.png").exists()
    with pytest.raises(PrtError):
        Camera((0, 0, 1), (0, 0, 0), width=16385, height=1)
    assert Camera((0, 0, 1), (0, 0, 0), width=16384, height=1).width == 16384


def test_out_of_memory_is_one_line(scene, capsys):
    # A ground resolution of 10**7 asks for ~0.7 PiB: a MemoryError, reported not dumped.
    (scene / "huge_ground.toml").write_text(
        "[ground]\nsize = [1.0, 1.0]\nresolution = 10000000\n")
    assert main(["precompute", str(scene / "huge_ground.toml"), "-o",
                 str(scene / "g.npz"), "-q"]) == 1
    _one_error_line(capsys, "out of memory")
    assert not (scene / "g.npz").exists()


def test_spin_with_huge_turns(scene, capsys):
    # --turns 1e300 used to reach np.linspace with 4e300 keys: "Maximum allowed size
    # exceeded". Frame k is the rotation by 2 pi turns k / frames (mod a turn), exactly.
    from prt.geometry import rotation
    from prt.render import relight

    q = relight.spin_orientations((0.0, 1.0, 0.0), 8, turns=2.5)
    for k in range(8):
        ref = rotation.axis_angle_to_quat((0.0, 1.0, 0.0), 2.0 * np.pi * 2.5 * k / 8)
        assert abs(abs(np.dot(q[k], ref)) - 1.0) < 1e-12  # same rotation (q ~ -q)
    q = relight.spin_orientations((0.0, 1.0, 0.0), 3, turns=1e300)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)
    assert main(["relight", str(scene / "scene.toml"), "-t", str(scene / "t.npz"), "-o",
                 str(scene / "spin"), "--frames", "2", "--turns", "1e300", "--no-gif",
                 "-q"]) == 0


def test_hdr_header_claiming_a_huge_image_is_truncated(tmp_path):
    # A 600-byte file whose resolution line claims 1e8 x 2e8 pixels used to allocate the
    # 80-PB RGBE buffer before noticing the data is missing (numpy MemoryError).
    from prt.io import hdr

    p = tmp_path / "liar.hdr"
    p.write_bytes(b"#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n-Y 100000000 +X 200000000\n"
                  + bytes(512))
    with pytest.raises(PrtError, match="truncated"):
        hdr.read(p)


def test_os_error_is_one_line(scene, capsys, monkeypatch):
    # Any OSError the library does not turn into a PrtError (a disk filling up while a
    # PNG is encoded, here simulated) is reported as one line naming the file.
    from prt.render import image

    def full(*a, **k):
        raise OSError(28, "No space left on device", str(scene / "x.exr"))

    monkeypatch.setattr(image, "save", full)
    assert main(["render", str(scene / "scene.toml"), "-t", str(scene / "t.npz"),
                 "-o", str(scene / "x.exr"), "-q"]) == 1
    _one_error_line(capsys, "x.exr", "No space left")


def test_absurd_bounce_count_is_refused(scene, capsys):
    # bounces = 10**9 used to be accepted and iterated for days, even on a convex ball
    # whose every bounce adds exactly nothing.
    assert main(["precompute", str(scene / "scene.toml"), "-o", str(scene / "b.npz"),
                 "--mode", "interreflected", "--bounces", str(10**9), "-q"]) == 1
    _one_error_line(capsys, "bounces", "10000")
    assert not (scene / "b.npz").exists()


@pytest.mark.parametrize("flag, name", [("--preview", "p.txt"), ("--reconstruction", "r.png")])
def test_light_side_output_with_the_wrong_suffix(scene, capsys, flag, name):
    # --reconstruction r.png used to write EXR bytes into a .png (and --preview PNG bytes
    # into anything); now refused before the JSON is written, so nothing is left behind.
    out = scene / f"l_{name}.json"
    assert main(["light", str(scene / "env.exr"), "--order", "2", "-o", str(out), flag,
                 str(scene / name), "-q"]) == 1
    _one_error_line(capsys, flag, name)
    assert not out.exists() and not (scene / name).exists()


@pytest.mark.parametrize("value", [1e-30, 3e38])
def test_light_preview_of_a_very_dim_or_bright_map(scene, capsys, value):
    # The preview's automatic exposure, log2(0.5 / mean), was 99 (or -129) stops for these
    # valid maps, and the command failed with "exposure must be ... in [-64, 64]" after
    # writing the JSON. It is clamped to the display range instead.
    exr.write(scene / "extreme.exr", np.full((8, 16, 3), value, np.float32))
    assert main(["light", str(scene / "extreme.exr"), "--order", "2", "-o",
                 str(scene / "x.json"), "--preview", str(scene / "x.png"), "-q"]) == 0
    assert (scene / "x.png").is_file()


def test_relight_with_fewer_frames_removes_the_old_tail(scene):
    # Re-running into the same folder with fewer frames left frame_0002.png ... of the
    # earlier run behind, so frame_*.png mixed two animations.
    out = scene / "again"
    args = ["relight", str(scene / "scene.toml"), "-t", str(scene / "t.npz"), "-o", str(out),
            "--no-gif", "-q", "--frames"]
    assert main(args + ["4"]) == 0
    (out / "frame_notes.png").write_bytes(b"not ours")  # other names are left alone
    assert main(args + ["2"]) == 0
    assert sorted(f.name for f in out.iterdir()) == ["frame_0000.png", "frame_0001.png",
                                                     "frame_notes.png"]


@pytest.mark.parametrize("q", [(1e308, 1e308, 0.0, 0.0), (1e-300, 0.0, 0.0, 0.0)])
def test_quaternion_with_huge_or_tiny_components_is_not_zero(q):
    # |q|**2 overflowed to inf (or underflowed to 0): "zero quaternion has no rotation"
    from prt.geometry import rotation

    u = rotation.quat_normalize(q)
    np.testing.assert_allclose(u, np.asarray(q) / max(abs(c) for c in q)
                               / np.linalg.norm(np.asarray(q) / max(abs(c) for c in q)),
                               rtol=1e-15)
    np.testing.assert_allclose(np.linalg.norm(u), 1.0, rtol=1e-15)


def test_huge_rotation_axis_is_one_line(scene, capsys):
    # axis:1e308,1e308,0,DEG printed numpy's "overflow encountered in dot" warning and then
    # called the axis zero; it is the axis (1, 1, 0)/sqrt(2)
    from prt.geometry import rotation

    np.testing.assert_allclose(rotation.axis_angle_to_quat((1e308, 1e308, 0.0), 1.0),
                               rotation.axis_angle_to_quat((1.0, 1.0, 0.0), 1.0), rtol=1e-15)
    assert main(["light", str(scene / "env.exr"), "--order", "2", "-o", str(scene / "a.json"),
                 "--rotate", "axis:1e308,1e308,0,30", "-q"]) == 0
    assert capsys.readouterr().err == ""


@pytest.mark.parametrize("spec", ['{ axis = [0, 1, 0], degrees = "90" }',
                                  "{ axis = [0, 1, 0], degrees = true }",
                                  "{ quaternion = [true, 0, 0, 0] }"])
def test_rotation_table_values_must_be_numbers(scene, capsys, spec):
    # TOML is typed: a string or boolean angle was silently accepted through float()
    (scene / "typed.toml").write_text(f'[lighting]\nenvmap = "env.exr"\nrotate = {spec}\n'
                                      '[[object]]\nmesh = "ball.ply"\n')
    assert main(["precompute", str(scene / "typed.toml"), "-o", str(scene / "typed.npz"),
                 "--mode", "unshadowed", "-q"]) == 1
    _one_error_line(capsys, "must be numbers")


def test_camera_width_as_a_float_says_integer(scene, capsys):
    # "width must be a number, got 256.0" was wrong about what is wrong
    (scene / "fw.toml").write_text(SCENE.format(width="8.0"))
    assert main(["precompute", str(scene / "fw.toml"), "-o", str(scene / "fw.npz"), "-q"]) == 1
    _one_error_line(capsys, "width must be an integer", "8.0")


def test_light_writes_no_json_when_the_preview_cannot_be_written(tmp_path):
    (tmp_path / "taken.png").mkdir()  # the preview's name is taken by a folder
    out2 = tmp_path / "l2.json"
    assert main(["light", str(GRACE), "--order", "2", "-o", str(out2), "-q",
                 "--preview", str(tmp_path / "taken.png")]) == 1
    assert not out2.exists()


def test_transfer_file_with_bad_mode_or_albedo_is_refused(tmp_path):
    import numpy as np

    from prt.errors import PrtError
    from prt.io import transferfile

    base = dict(coeffs=np.zeros((3, 4), np.float32), positions=np.eye(3),
                normals=np.eye(3), faces=np.array([[0, 1, 2]]), albedo=np.full((3, 3), 0.5),
                object_id=np.zeros(3), double_sided=np.zeros(1, bool), object_names=["a"],
                order=2, mode="shadowed", samples=4, bounces=0, seed=0, scene_hash="x")
    transferfile.TransferData(**base)
    with pytest.raises(PrtError, match="unknown transfer mode"):
        transferfile.TransferData(**{**base, "mode": "magic"})
    with pytest.raises(PrtError, match="albedo"):
        transferfile.TransferData(**{**base, "albedo": np.full((3, 3), 1.5)})
