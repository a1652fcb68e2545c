"""prt.io.scene: parsing the TOML schema, strict keys with file and line, transforms, the
welded world mesh, the scene hash, and the shipped scenes."""

import math

import numpy as np
import pytest
import trimesh
from support import SCENES

from prt.errors import PrtError
from prt.geometry import rotation
from prt.geometry.camera import Camera
from prt.io import scene
from prt.settings import DEFAULT_REFINE_TOLERANCE, Refinement, TransferSettings

BASE = """\
[camera]
origin = [0.0, 1.0, 4.0]
target = [0.0, 0.5, 0.0]
vfov = 40.0
width = 64
height = 48

[lighting]
envmap = "sky.exr"
rotate = {{ euler = [0, 90, 0] }}

[transfer]
order = 4
mode = "interreflected"
samples = 64
bounces = 3
seed = 7

[[object]]
name = "ball"
mesh = "ball.ply"
albedo = [0.8, 0.5, 0.2]
double_sided = true
translate = [1.0, 2.0, 3.0]
rotate = {{ axis = [0, 1, 0], degrees = 90 }}
scale = 2.0
{extra}
"""


@pytest.fixture
def folder(tmp_path):
    trimesh.creation.icosphere(1).export(tmp_path / "ball.ply")
    trimesh.creation.box().export(tmp_path / "box.obj")
    return tmp_path


def write(folder, text, name="s.toml"):
    p = folder / name
    p.write_text(text)
    return p


def test_full_scene(folder):
    p = write(folder, BASE.format(extra="[ground]\nsize = [4.0, 4.0]\nresolution = 8\n"))
    sc = scene.load(p)
    assert isinstance(sc.camera, Camera) and sc.camera.width == 64 and sc.camera.up == (0, 1, 0)
    assert sc.lighting.envmap == (folder / "sky.exr").resolve()
    assert sc.lighting.layout is None
    assert rotation.quat_equal(sc.lighting.rotation, rotation.euler_to_quat([0, 90, 0]))
    assert sc.transfer == TransferSettings(order=4, mode="interreflected", samples=64,
                                           bounces=3, seed=7)
    (obj,) = sc.objects
    assert obj.name == "ball" and obj.double_sided
    np.testing.assert_allclose(obj.albedo, [0.8, 0.5, 0.2])
    # scale, then rotate 90 degrees about +Y (x -> -z), then translate
    np.testing.assert_allclose(rotation.apply_points(obj.matrix, [[1.0, 0, 0]]),
                               [[1.0, 2.0, 3.0 - 2.0]], atol=1e-12)
    assert len(sc.hash) == 64

    m = sc.build()
    src = trimesh.creation.icosphere(1)
    V, F = len(src.vertices), len(src.faces)
    # the double-sided ball gets a twin layer after the ground: V + 81 + V vertices,
    # F + 128 traced faces then F twin faces
    assert m.positions.shape == (V + 81 + V, 3) and m.names == ["ball", "ground"]
    # the ball: radius 2 about (1, 2, 3); its normals stay radial and outward
    c = m.positions[:V] - [1.0, 2.0, 3.0]
    np.testing.assert_allclose(np.linalg.norm(c, axis=1), 2.0, atol=1e-6)
    assert np.all(np.sum(m.normals[:V] * c, axis=1) > 0.99 * 2.0)
    np.testing.assert_allclose(m.normals[V:V + 81], np.tile([0, 1, 0.0], (81, 1)), atol=1e-15)
    assert m.object_id.tolist() == [0] * V + [1] * 81 + [0] * V
    np.testing.assert_allclose(m.albedo[0], [0.8, 0.5, 0.2], atol=1e-7)
    np.testing.assert_allclose(m.albedo[V + 80], [0.7, 0.7, 0.7], atol=1e-7)
    assert m.double_sided.tolist() == [True] * F + [False] * 128 + [True] * F
    assert m.faces.max() == len(m.positions) - 1
    # twins: same positions, albedo and object, negated normals, reversed winding
    assert m.twins.n_traced == F + 128 and m.twins.face_twin.dtype == np.int32
    np.testing.assert_array_equal(m.twins.face_twin, np.r_[np.arange(F) + F + 128,
                                                     np.full(128, -1), np.arange(F)])
    tw = np.arange(V) + V + 81
    np.testing.assert_array_equal(m.positions[tw], m.positions[:V])
    np.testing.assert_array_equal(m.normals[tw], -m.normals[:V])
    np.testing.assert_array_equal(m.albedo[tw], m.albedo[:V])
    np.testing.assert_array_equal(m.faces[F + 128:], m.faces[:F][:, [0, 2, 1]] + V + 81)


def test_matrix_equals_trs_and_mirror_keeps_normals_outside(folder):
    trs = scene.load(write(folder, BASE.format(extra="")))
    M = trs.objects[0].matrix
    rows = ", ".join("[" + ", ".join(repr(float(x)) for x in r) + "]" for r in M)
    text = BASE.format(extra="").replace('translate = [1.0, 2.0, 3.0]\n', "")
    text = text.replace('rotate = { axis = [0, 1, 0], degrees = 90 }\nscale = 2.0\n',
                        f"matrix = [{rows}]\n")
    mat = scene.load(write(folder, text, "m.toml"))
    np.testing.assert_allclose(mat.objects[0].matrix, M, atol=1e-15)
    mirror = BASE.format(extra="").replace("scale = 2.0", "scale = [-1.0, 1.0, 1.0]")
    m = scene.load(write(folder, mirror, "mirror.toml")).build()
    front = m.faces[:m.twins.n_traced].max() + 1  # the twin layer faces inwards
    c = m.positions[:front] - [1.0, 2.0, 3.0]
    assert np.all(np.sum(m.normals[:front] * c, axis=1) > 0)
    assert np.all(np.sum(m.normals[front:] * c, axis=1) < 0)


def test_defaults_and_optional_tables(folder):
    p = write(folder, '[[object]]\nmesh = "box.obj"\n')
    sc = scene.load(p)
    assert sc.camera is None and sc.lighting is None and sc.ground is None
    assert sc.transfer == TransferSettings()
    assert sc.objects[0].name == "box"
    np.testing.assert_array_equal(sc.objects[0].matrix, np.eye(4))
    m = sc.build()
    # the cube's 90-degree edges are sharper than the default crease angle: each corner
    # becomes three vertices, one per face, with the faces' own normals
    assert m.positions.shape == (24, 3) and m.faces.shape == (12, 3)
    assert np.allclose(np.abs(m.normals).max(axis=1), 1.0)
    smooth = scene.load(write(folder, '[[object]]\nmesh = "box.obj"\ncrease_angle = 180\n',
                              "smooth.toml")).build()
    assert smooth.positions.shape == (8, 3)
    np.testing.assert_allclose(np.abs(smooth.normals), 1 / np.sqrt(3), atol=1e-12)
    with pytest.raises(PrtError, match="crease_angle"):
        scene.load(write(folder, '[[object]]\nmesh = "box.obj"\ncrease_angle = 200\n',
                         "bad.toml"))
    tol = scene.load(write(folder, '[transfer]\ntolerance = 1e-3\n[ground]\nsize = [1, 1]\n',
                           "t.toml"))
    assert tol.transfer.tolerance == 1e-3 and tol.objects == ()


def test_hash_covers_scene_and_mesh_bytes(folder):
    p = write(folder, BASE.format(extra=""))
    h1 = scene.load(p).hash
    assert scene.load(p).hash == h1
    trimesh.creation.icosphere(2).export(folder / "ball.ply")
    h2 = scene.load(p).hash
    assert h2 != h1
    p.write_text(BASE.format(extra="") + "\n# a comment\n")
    assert scene.load(p).hash not in (h1, h2)


@pytest.mark.parametrize(("edit", "match"), [
    (("albedo = [0.8, 0.5, 0.2]", "albdo = [0.8, 0.5, 0.2]"), r"s\.toml:\d+: .*unknown key 'albdo'"),
    (("[camera]", "[camera]\nfov = 3"), r"s\.toml:\d+: \[camera\] unknown key 'fov'"),
    (("[lighting]", "[lights]\n[lighting]"), "unknown table or key 'lights'"),
    (("samples = 64", "samples = -64"), r"\[transfer\].*samples must be a positive integer, "
                                         "got -64"),
    (("mode = \"interreflected\"", "mode = \"glossy\""), "mode must be one of"),
    (("bounces = 3", "bounces = 3\ntolerance = 0.1"), "exclude each other"),
    (("scale = 2.0", "scale = 0.0"), "scale must be finite and non-zero"),
    (("scale = 2.0", "scale = [1.0, 1e-20, 1.0]"), "not invertible"),
    (("albedo = [0.8, 0.5, 0.2]", "albedo = [1.8, 0.5, 0.2]"), r"albedo must be in \[0, 1\]"),
    (("albedo = [0.8, 0.5, 0.2]", "albedo = [0.8, 0.5]"), "albedo must be a list of 3"),
    (("mesh = \"ball.ply\"", "mesh = \"nothere.obj\""), "nothere.obj' not found"),
    (("mesh = \"ball.ply\"", "mesh = \"ball.fbx\""), "unsupported format"),
    (("vfov = 40.0", "vfov = 400.0"), "vfov"),
    (("rotate = { axis", "rotate = { axes"), "unknown rotation key 'axes'"),
    (("seed = 7", "seed = 7\nseed = 8"), "TOML syntax error.*line"),
    (("double_sided = true", "double_sided = 1"), "double_sided must be true or false"),
    (("seed = 7", "seed = 7\nrefine = { max_vertices = 0 }"),
     r"s\.toml:18: \[transfer\] refine max_vertices must be an integer in 1\.\."),
    (("seed = 7", "seed = 7\nrefine = { max_vertices = 10, tol = 0.1 }"),
     r"\[transfer\] refine must be a table \{ max_vertices = N, tolerance = t \}"),
    (("seed = 7", "seed = 7\nrefine = { max_vertices = 10, tolerance = -1 }"),
     r"\[transfer\] refine tolerance must be a positive number, got -1"),
    (("seed = 7", "seed = 7\nvertex_transfer = \"corner\""),
     r"s\.toml:18: \[transfer\] vertex_transfer must be one of face_limit, point"),
])
def test_bad_scenes_name_file_key_and_line(folder, edit, match):
    text = BASE.format(extra="").replace(*edit, 1)
    assert text != BASE.format(extra="")
    with pytest.raises(PrtError, match=match) as info:
        scene.load(write(folder, text))
    assert "\n" not in str(info.value) and "s.toml" in str(info.value)


def test_the_refine_table(folder):
    text = BASE.format(extra="").replace("seed = 7", "seed = 7\nrefine = { max_vertices = "
                                         "5000, tolerance = 0.02 }")
    st = scene.load(write(folder, text)).transfer
    assert st.refine == Refinement(5000, 0.02)
    text = BASE.format(extra="").replace("seed = 7", "seed = 7\nrefine = { max_vertices = 90 }")
    assert scene.load(write(folder, text)).transfer.refine == Refinement(90, DEFAULT_REFINE_TOLERANCE)
    assert scene.load(write(folder, BASE.format(extra=""))).transfer.refine is None


def test_the_vertex_transfer_key(folder):
    for vt in ("point", "face_limit"):
        text = BASE.format(extra="").replace("seed = 7", f'seed = 7\nvertex_transfer = "{vt}"')
        assert scene.load(write(folder, text)).transfer.vertex_transfer == vt
    assert scene.load(write(folder, BASE.format(extra=""))).transfer.vertex_transfer == \
        "point"  # the default


def test_non_invertible_matrix(folder):
    text = ('[[object]]\nmesh = "box.obj"\n'
            "matrix = [[1, 0, 0, 0], [0, 1, 0, 0], [1, 1, 0, 0], [0, 0, 0, 1]]\n")
    with pytest.raises(PrtError, match="s.toml:3: .*not invertible"):
        scene.load(write(folder, text))
    text = '[[object]]\nmesh = "box.obj"\nmatrix = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]\n'
    with pytest.raises(PrtError, match="4 rows of 4"):
        scene.load(write(folder, text))


def test_missing_empty_and_nan_files(folder):
    with pytest.raises(PrtError, match="not found"):
        scene.load(folder / "none.toml")
    with pytest.raises(PrtError, match="nothing to shade"):
        scene.load(write(folder, "[transfer]\norder = 3\n"))
    (folder / "empty.obj").write_text("# nothing\n")
    (folder / "nan.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 nan 0\nf 1 2 3\n")
    (folder / "corrupt.ply").write_bytes(b"ply\nformat ascii 1.0\nelement vertex 3\nend_header\n")
    for name, match in [("empty.obj", "no triangles"), ("nan.obj", "NaN"),
                        ("corrupt.ply", "corrupt|no triangles")]:
        sc = scene.load(write(folder, f'[[object]]\nmesh = "{name}"\n', "x.toml"))
        with pytest.raises(PrtError, match=match):
            sc.build()


@pytest.mark.parametrize("path", sorted(SCENES.glob("*.toml")), ids=lambda p: p.stem)
def test_shipped_scenes_load(path):
    sc = scene.load(path)
    assert sc.camera is not None and sc.lighting is not None
    assert sc.lighting.envmap.is_file()
    assert sc.transfer.order >= 1 and sc.objects
    assert abs(np.linalg.norm(sc.lighting.rotation) - 1) < 1e-12
    assert math.isfinite(sc.camera.vfov)


def test_shipped_bunny_builds():
    m = scene.load(SCENES / "bunny.toml").build()
    assert m.names == ["bunny", "ground"]
    np.testing.assert_allclose(np.linalg.norm(m.normals, axis=1), 1.0, atol=1e-12)
    assert m.positions.shape[0] == m.albedo.shape[0] == m.object_id.shape[0]


def test_non_uniform_scale_gives_the_ellipsoids_normals(folder):
    """Normals are recomputed from the world-space mesh: a unit sphere scaled by
    (2, 1, 1) has normals along the gradient (x / 4, y, z) of x^2/4 + y^2 + z^2, up to
    the tessellation error of the smooth normals (< 2 degrees for icosphere level 3)."""
    trimesh.creation.icosphere(3).export(folder / "ball.ply")
    text = BASE.format(extra="").replace("scale = 2.0", "scale = [2.0, 1.0, 1.0]")
    text = text.replace("rotate = { axis = [0, 1, 0], degrees = 90 }\n", "")
    m = scene.load(write(folder, text)).build()
    front = m.faces[:m.twins.n_traced].max() + 1  # the traced layer (twins are negated)
    p = m.positions[:front] - [1.0, 2.0, 3.0]
    g = p * [0.25, 1.0, 1.0]
    g /= np.linalg.norm(g, axis=1, keepdims=True)
    angle = np.degrees(np.arccos(np.clip(np.sum(g * m.normals[:front], axis=1), -1, 1)))
    assert angle.max() < 2.0
