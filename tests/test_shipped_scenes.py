"""The shipped scenes: every one loads, its meshes are clean, its camera sees its object,
and the lighting rotation maps the USC ICT probes onto their true directions.

Cheap checks only (no precompute): loading, cleaning and projecting a few thousand points.
"""

import math
import tomllib

import numpy as np
import pytest
from support import SCENES

from prt.geometry import mesh, rotation
from prt.geometry.camera import Camera
from prt.io import exr
from prt.lighting import layout as maplayout

SCENE_FILES = sorted(SCENES.glob("*.toml"))
MESH_FILES = sorted((SCENES / "meshes").rglob("*.ply"))
#: Meshes that must be closed (no boundary edge): the armadillo and the Cornell boxes.
CLOSED = {"armadillo.ply", "largebox.ply", "smallbox.ply"}
#: The repository stays small: no shipped asset above this many bytes.
MAX_ASSET_BYTES = 512 * 1024


def _toml(path):
    with open(path, "rb") as f:
        return tomllib.load(f)


def _edge_counts(faces):
    edges = np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    _, count = np.unique(edges, axis=0, return_counts=True)
    return int((count == 1).sum()), int((count > 2).sum())


def test_there_are_at_least_three_scenes_with_their_assets():
    names = {p.stem for p in SCENE_FILES}
    assert {"bunny", "armadillo", "cornell"} <= names
    assert (SCENES / "README.md").is_file()
    for path in MESH_FILES + sorted((SCENES / "envmaps").glob("*.exr")):
        assert path.stat().st_size <= MAX_ASSET_BYTES, f"{path} is too large to ship"


@pytest.mark.parametrize("path", MESH_FILES, ids=lambda p: p.name)
def test_shipped_meshes_are_clean(path):
    v, f = mesh.load_mesh(path)
    # Already clean: cleaning changes nothing (no duplicate, degenerate or unused vertex).
    v2, f2, report = mesh.clean(v, f, where=str(path))
    assert (report.welded, report.degenerate, report.unreferenced) == (0, 0, 0)
    assert np.array_equal(v2, v) and np.array_equal(f2, f)
    boundary, non_manifold = _edge_counts(f)
    assert non_manifold == 0
    if path.name in CLOSED:
        assert boundary == 0
        # Outward winding: the divergence theorem gives the enclosed volume as
        # sum over faces of p0 . (p1 x p2) / 6, positive for outward (CCW) faces.
        p0, p1, p2 = (v[f[:, k]] for k in range(3))
        assert np.einsum("ij,ij->", p0, np.cross(p1, p2)) / 6.0 > 0.0


@pytest.mark.parametrize("name", ["bunny.ply", "armadillo.ply", "teapot.ply"])
def test_objects_stand_on_the_ground(name):
    v, _ = mesh.load_mesh(SCENES / "meshes" / name)
    lo, hi = v.min(axis=0), v.max(axis=0)
    # float32 storage: positions are exact to ~6e-8 relative of the object's size.
    tol = 1e-6 * float(np.max(hi - lo))
    assert abs(lo[1]) <= tol
    assert abs(lo[0] + hi[0]) <= 2 * tol and abs(lo[2] + hi[2]) <= 2 * tol


def _ict_direction(u, v):
    """USC ICT lat-long mapping (SOURCES.md): theta = pi (2u - 1), phi = pi v."""
    theta, phi = math.pi * (2 * u - 1), math.pi * v
    return np.array([math.sin(phi) * math.sin(theta), math.cos(phi),
                     -math.sin(phi) * math.cos(theta)])


@pytest.mark.parametrize("path", SCENE_FILES, ids=lambda p: p.stem)
def test_lighting_rotation_turns_the_ict_probe_into_prt_directions(path):
    """The shipped maps are ICT lat-long probes: prt reads pixel (i, j) toward d_prt,
    the probe meant d_ict; the scene's rotation R must give R d_prt = d_ict for every
    pixel (rotating lighting by R moves what was seen toward d to R d)."""
    light = _toml(path)["lighting"]
    q = rotation.from_spec(light.get("rotate"))
    R = rotation.quat_to_matrix(q)
    img = exr.read(path.parent / light["envmap"]).pixels
    H, W = img.shape[:2]
    assert W == 2 * H and np.all(np.isfinite(img)) and img.min() >= 0.0
    lum = img[..., :3] @ np.array([0.2126, 0.7152, 0.0722])
    rows, cols = np.unravel_index(np.argsort(lum, axis=None)[-5:], lum.shape)
    for i, j in [*zip(rows, cols, strict=True), (0, 0), (H // 2, W // 4), (H - 1, W - 1)]:
        u, v = (j + 0.5) / W, (i + 0.5) / H
        d_prt = maplayout.latlong_to_direction(u, v)
        np.testing.assert_allclose(R @ d_prt, _ict_direction(u, v), atol=1e-12)


@pytest.mark.parametrize("path", SCENE_FILES, ids=lambda p: p.stem)
def test_scene_camera_is_valid(path):
    cam = _toml(path)["camera"]
    c = Camera(**cam)
    assert (c.width, c.height) == (384, 384)


@pytest.fixture(scope="module")
def built():
    """Every shipped scene, loaded and built once: {stem: (Scene, SceneMesh)}."""
    from prt.io import scene

    out = {}
    for path in SCENE_FILES:
        sc = scene.load(path)
        out[path.stem] = (sc, sc.build())
    return out


@pytest.mark.parametrize("stem", [p.stem for p in SCENE_FILES])
def test_scene_loads_and_builds_a_clean_mesh(built, stem):
    sc, m = built[stem]
    assert sc.camera is not None and sc.lighting is not None
    assert sc.lighting.envmap.is_file()
    assert sc.transfer.order == 5 and sc.transfer.mode == "interreflected"
    V, F = len(m.positions), len(m.faces)
    assert 3_000 < V < 40_000 and F > V  # small enough for the demo, fine enough to shade
    assert np.all(np.isfinite(m.positions)) and m.faces.min() >= 0 and m.faces.max() < V
    np.testing.assert_allclose(np.linalg.norm(m.normals, axis=1), 1.0, atol=1e-9)
    p0, p1, p2 = (m.positions[m.faces[:, k]] for k in range(3))
    area = 0.5 * np.linalg.norm(np.cross(p1 - p0, p2 - p0), axis=1)
    assert area.min() > 0.0
    assert np.all((m.albedo >= 0.0) & (m.albedo <= 1.0))
    # Building the scene welded nothing and dropped nothing: the shipped meshes are clean.
    assert all((r.welded, r.degenerate, r.unreferenced) == (0, 0, 0) for r in m.reports)


@pytest.mark.parametrize("stem", [p.stem for p in SCENE_FILES])
def test_camera_sees_every_object(built, stem):
    """Trace a 48x48 visibility buffer from the scene camera: every named object (not the
    ground) covers at least 1% of the frame, and the object is not cut by the frame edge
    (for single-object scenes no object pixel lies on the border)."""
    from prt.geometry.raycast import RayScene
    from prt.render.vbuffer import VisibilityBuffer

    sc, m = built[stem]
    cam = sc.camera.resized(48, 48)
    vb = VisibilityBuffer.trace(cam, RayScene(m.positions, m.faces), spp=1)
    prim = vb.prim[..., 0]
    face_obj = np.where(prim >= 0, m.object_id[m.faces[np.maximum(prim, 0), 0]], -1)
    names = [n for n in m.names if n != "ground"]
    for k, name in enumerate(m.names):
        if name == "ground":
            continue
        coverage = np.mean(face_obj == k)
        assert coverage >= 0.01, f"{stem}: object {name!r} covers {coverage:.1%} of the frame"
        if len(names) == 1:
            border = np.concatenate([face_obj[0], face_obj[-1], face_obj[:, 0], face_obj[:, -1]])
            assert not np.any(border == k), f"{stem}: {name!r} is cut by the frame edge"


def test_assets_are_reproduced_byte_for_byte_by_their_script():
    """tools/make_scene_assets.py --verify rebuilds every mesh and map from shared/data and
    compares bytes. Needs the source data and the `assets` extra (fast-simplification);
    skipped where either is missing (a fresh CI venv has no decimation library)."""
    pytest.importorskip("fast_simplification")
    import importlib.util

    tool = SCENES.parent / "tools" / "make_scene_assets.py"
    spec = importlib.util.spec_from_file_location("make_scene_assets", tool)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    if not all((mod.DEFAULT_DATA / rel).is_file() for rel in mod.SOURCE_SHA256):
        pytest.skip(f"source data not found in {mod.DEFAULT_DATA}")
    assert mod.main(["--verify"]) == 0
