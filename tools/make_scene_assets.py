"""Build the shipped scene assets in ``scenes/`` from the third-party data in ``shared/data``.

Run once; its output is committed, so a fresh clone never needs the source data or the
decimation library. Every step is deterministic, so re-running it reproduces the committed
files byte for byte (the check ``--verify`` does exactly that).

What it does (scenes/README.md repeats this with the credits):

* **Stanford bunny** (69,451 faces): welded, decimated to 16,000 faces with quadric error
  metrics (fast-simplification, through trimesh), then placed with its footprint centred on
  the origin and its lowest point at y = 0, so it stands on the ground plane at y = 0.
* **Armadillo** (86,482 faces, already a decimated version of the 173k-vertex scan):
  decimated to 20,000 faces and placed the same way.
* **Utah teapot** (6,320 faces): welded only (its patch seams repeat 403 positions), placed
  the same way; it is in its original units (about 6 wide) and the scene scales it.
* **Cornell box** (Mitsuba 3's meshes, millimetres): scaled to metres, and every quad
  (walls, floor, ceiling, the boxes' sides) re-tessellated into a regular grid of cells no
  larger than 14 mm, because prt shades per vertex and a wall made of one quad has only four
  vertices to carry its shadows. The luminaire and the ceiling's second quad (a coplanar
  patch under the luminaire, facing up) are dropped: prt lights scenes with an environment
  map only, so light enters through the open front.
* **Environment maps**: the 256 x 128 Grace Cathedral and Uffizi lat-long EXRs, copied
  byte for byte (their sha256 is checked against SOURCES.md).

Usage::

    pip install -e '.[assets]'        # trimesh + fast-simplification
    python tools/make_scene_assets.py [--data ../shared/data] [--verify]

Meshes are written as binary little-endian PLY (float32 positions, int32 faces): about a
third of the size of the same mesh as OBJ text, and read by trimesh.
"""

import argparse
import hashlib
import shutil
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SCENES = ROOT / "scenes"
DEFAULT_DATA = ROOT.parent / "shared" / "data"

#: sha256 of every input, as listed in shared/data/SOURCES.md: the assets are rebuilt only
#: from the exact bytes that document describes.
SOURCE_SHA256 = dict(line.split()[::-1] for line in """
1eb35d1e21ce99e5ce911353b6be278990713448dd9e8f5c9387f9de39b32205  meshes/stanford-bunny.obj
c007ebd11e541a2b1ab86a4c376653579281265f2c6c786a4a7bf47ba84d6879  meshes/armadillo.obj
1b5396fedd74b577e32cef41146582c2f2e1a050d5b4915193c0ac1ad4187ed4  meshes/teapot.obj
d9ad4e16b1f7e56a1de78a3a6f2d1f79cf1170ca8de52250f26b29e47f7d6f24  meshes/cbox/cbox_back.obj
1c7965dfa93cd11e7ba9a33d00bddc75e993d3cfe431e065427a1e687e1de89d  meshes/cbox/cbox_ceiling.obj
e13dd8c621b72b826cc79dd965ad472fe11c4007a7c62340f4d53058611c1789  meshes/cbox/cbox_floor.obj
54797f7261b4c1a64f666d0896fc6c2a788b865a639d671935f2571122faefe5  meshes/cbox/cbox_greenwall.obj
2a2f13ee32725e5ea05e5e4161fcb0a3367027ec470728ceb5dbab0f17b23340  meshes/cbox/cbox_redwall.obj
23826d912d35685bbf1fa48e45826bc2e588f4e3fc6ea2c9900693da7249fd47  meshes/cbox/cbox_largebox.obj
15888f8cf12d0d791166d772fce279682d45322a3ca57bff49f63a667f7a0df2  meshes/cbox/cbox_smallbox.obj
6444cbb3ad8e9120523c21c6f0cd25022f29b915f5b1a64b3ba3f547d95a20e2  envmaps/grace_latlong_256x128.exr
8e60918ae93a1c3c518c2dbd02b96fe7c7f8c66971c3614da2383104ef9ef76f  envmaps/uffizi_latlong_256x128.exr
""".strip().splitlines())

BUNNY_FACES = 16_000
ARMADILLO_FACES = 20_000
#: fast-simplification's aggressiveness per mesh: the lowest of its settings tried (3, 5, 7,
#: 9 and the default) whose result has no non-manifold edge (an edge shared by more than
#: two faces); ``edge_counts`` re-checks it on every build.
BUNNY_AGGRESSION = 5
ARMADILLO_AGGRESSION = 3
#: Largest grid cell for the Cornell box, in metres: about 40 cells across a 0.55 m wall,
#: fine enough for the boxes' contact shadows at per-vertex resolution.
CBOX_CELL = 0.014
CBOX_PARTS = ("back", "ceiling", "floor", "greenwall", "redwall", "largebox", "smallbox")


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def check_sources(data: Path) -> None:
    for rel, digest in SOURCE_SHA256.items():
        path = data / rel
        if not path.is_file():
            sys.exit(f"make_scene_assets: missing input {path} (pass --data)")
        if sha256(path) != digest:
            sys.exit(f"make_scene_assets: {path} does not match the sha256 in SOURCES.md")


def write_ply(path: Path, vertices: np.ndarray, faces: np.ndarray, comment: str) -> None:
    """Binary little-endian PLY with float32 positions and int32 triangle indices.

    Written by hand (not trimesh's exporter) so the bytes depend only on the arrays: the
    files are reproducible and contain no library version.
    """
    v = np.ascontiguousarray(vertices, dtype="<f4")
    f = np.ascontiguousarray(faces, dtype="<i4")
    header = (
        "ply\nformat binary_little_endian 1.0\n"
        f"comment {comment}\n"
        f"element vertex {len(v)}\nproperty float x\nproperty float y\nproperty float z\n"
        f"element face {len(f)}\nproperty list uchar int vertex_indices\nend_header\n"
    )
    rows = np.empty(len(f), dtype=[("n", "u1"), ("idx", "<i4", (3,))])
    rows["n"] = 3
    rows["idx"] = f
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(header.encode("ascii") + v.tobytes() + rows.tobytes())


def place_on_ground(vertices: np.ndarray) -> np.ndarray:
    """Translate so the bounding box is centred on x = z = 0 and the lowest point is y = 0."""
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    shift = np.array([-(lo[0] + hi[0]) / 2, -lo[1], -(lo[2] + hi[2]) / 2])
    return vertices + shift


def load_welded(path: Path):
    import trimesh

    # process=True merges duplicate positions and drops unreferenced vertices.
    mesh = trimesh.load(path, process=True, force="mesh")
    mesh.remove_unreferenced_vertices()
    return mesh


def edge_counts(faces: np.ndarray):
    """(boundary, non_manifold): edges used by exactly one face, and by more than two."""
    edges = np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    _, count = np.unique(edges, axis=0, return_counts=True)
    return int((count == 1).sum()), int((count > 2).sum())


def decimate(mesh, faces: int, aggression: int, closed: bool):
    """Quadric-error decimation to ``faces`` triangles (fast-simplification via trimesh).

    Fails loudly when the result has non-manifold edges, or boundary edges for a mesh that
    must stay ``closed``: the committed meshes are clean by construction.
    """
    out = mesh.simplify_quadric_decimation(face_count=faces, aggression=aggression)
    out.merge_vertices()
    out.remove_unreferenced_vertices()
    boundary, non_manifold = edge_counts(out.faces)
    if non_manifold or (closed and boundary):
        sys.exit(f"make_scene_assets: decimation left {non_manifold} non-manifold and "
                 f"{boundary} boundary edges; change the aggression setting")
    return out


def read_obj_polygons(path: Path):
    """Vertices (V,3) and polygons (list of index lists, 0-based) of a plain OBJ file.

    Consecutive triangles (a, b, c), (a, c, d), as the Cornell box's boxes store their
    quads, are merged back into the quad (a, b, c, d).
    """
    verts, polys = [], []
    for line in path.read_text().splitlines():
        parts = line.split()
        if not parts:
            continue
        if parts[0] == "v":
            verts.append([float(x) for x in parts[1:4]])
        elif parts[0] == "f":
            polys.append([int(p.split("/")[0]) - 1 for p in parts[1:]])
    merged = []
    for poly in polys:
        prev = merged[-1] if merged else None
        if (len(poly) == 3 and prev is not None and len(prev) == 3
                and poly[0] == prev[0] and poly[1] == prev[2]):
            merged[-1] = prev + [poly[2]]
        else:
            merged.append(poly)
    return np.array(verts, dtype=np.float64), merged


def grid_quad(corners: np.ndarray, cell: float):
    """Bilinear grid over the quad ``corners`` (4,3) in order, cells no larger than ``cell``.

    Each edge pair gets ceil(longest / cell) divisions, so two quads sharing an edge of the
    same length put their grid vertices at the same points and weld into one surface.
    Triangles keep the quad's winding (a, b, c, d).
    """
    a, b, c, d = corners
    nu = max(1, int(np.ceil(max(np.linalg.norm(b - a), np.linalg.norm(c - d)) / cell - 1e-9)))
    nv = max(1, int(np.ceil(max(np.linalg.norm(d - a), np.linalg.norm(c - b)) / cell - 1e-9)))
    s = np.linspace(0.0, 1.0, nu + 1)[None, :, None]
    t = np.linspace(0.0, 1.0, nv + 1)[:, None, None]
    pts = (1 - t) * ((1 - s) * a + s * b) + t * ((1 - s) * d + s * c)  # (nv+1, nu+1, 3)
    idx = np.arange((nv + 1) * (nu + 1)).reshape(nv + 1, nu + 1)
    p00, p10 = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel()
    p01, p11 = idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    tris = np.concatenate([np.stack([p00, p10, p11], 1), np.stack([p00, p11, p01], 1)])
    return pts.reshape(-1, 3), tris


def weld(vertices: np.ndarray, faces: np.ndarray, digits: int = 7):
    """Merge positions equal after rounding to ``digits`` decimals (metres: 0.1 um)."""
    key = np.round(vertices, digits)
    uniq, inverse = np.unique(key, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    # Keep the first original position of each group (not the rounded one).
    first = np.full(len(uniq), -1)
    for i in range(len(vertices) - 1, -1, -1):
        first[inverse[i]] = i
    return vertices[first], inverse[faces]


def cornell_part(path: Path, part: str):
    verts, polys = read_obj_polygons(path)
    verts = verts / 1000.0  # millimetres -> metres
    if part == "ceiling":
        polys = polys[:1]  # the second quad is a coplanar patch under the luminaire
    vs, fs, base = [], [], 0
    for poly in polys:
        assert len(poly) == 4, f"{path}: expected quads, got a {len(poly)}-gon"
        pts, tris = grid_quad(verts[poly], CBOX_CELL)
        vs.append(pts)
        fs.append(tris + base)
        base += len(pts)
    return weld(np.concatenate(vs), np.concatenate(fs))


def build(data: Path, out: Path) -> list[str]:
    """Write every asset under ``out`` and return one summary line per file."""
    lines = []

    def emit(rel, v, f, comment):
        write_ply(out / rel, v, f, comment)
        lines.append(f"{rel}: {len(v)} vertices, {len(f)} faces, {(out / rel).stat().st_size} B")

    bunny = decimate(load_welded(data / "meshes/stanford-bunny.obj"), BUNNY_FACES,
                     BUNNY_AGGRESSION, closed=False)
    emit("meshes/bunny.ply", place_on_ground(bunny.vertices), bunny.faces,
         f"Stanford Bunny (Stanford 3D Scanning Repository), decimated to {BUNNY_FACES} faces")
    arma = decimate(load_welded(data / "meshes/armadillo.obj"), ARMADILLO_FACES,
                    ARMADILLO_AGGRESSION, closed=True)
    emit("meshes/armadillo.ply", place_on_ground(arma.vertices), arma.faces,
         f"Stanford Armadillo (Stanford 3D Scanning Repository), decimated to "
         f"{ARMADILLO_FACES} faces")
    teapot = load_welded(data / "meshes/teapot.obj")
    emit("meshes/teapot.ply", place_on_ground(teapot.vertices), teapot.faces,
         "Utah teapot (Martin Newell), welded")
    for part in CBOX_PARTS:
        v, f = cornell_part(data / f"meshes/cbox/cbox_{part}.obj", part)
        emit(f"meshes/cbox/{part}.ply", v, f,
             f"Cornell Box {part} (Cornell PCG; Mitsuba 3 data), metres, {CBOX_CELL} m grid")
    for name in ("grace", "uffizi"):
        dst = out / "envmaps" / f"{name}.exr"
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(data / f"envmaps/{name}_latlong_256x128.exr", dst)
        lines.append(f"envmaps/{name}.exr: copied, {dst.stat().st_size} B")
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=DEFAULT_DATA, help="the shared data folder")
    ap.add_argument("--verify", action="store_true",
                    help="rebuild into a temporary folder and compare with scenes/ byte for byte")
    args = ap.parse_args(argv)
    check_sources(args.data)
    if not args.verify:
        for line in build(args.data, SCENES):
            print(line)
        return 0
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        build(args.data, Path(tmp))
        bad = [str(p.relative_to(tmp)) for p in sorted(Path(tmp).rglob("*")) if p.is_file()
               and (not (SCENES / p.relative_to(tmp)).is_file()
                    or (SCENES / p.relative_to(tmp)).read_bytes() != p.read_bytes())]
    if bad:
        print("differs from scenes/: " + ", ".join(bad))
        return 1
    print("scenes/ assets are reproduced byte for byte")
    return 0


if __name__ == "__main__":
    sys.exit(main())
