"""Triangle meshes: loading (through trimesh), cleaning, ground grids.

Files: OBJ, PLY, STL, OFF, and glTF 2.0 (``.gltf`` / ``.glb``). An OBJ/PLY/STL/OFF file is
one mesh (OBJ groups are merged). A glTF file is a node hierarchy: :func:`load_parts`
returns one :class:`MeshPart` per node that carries a triangle mesh, its vertices taken to
the glTF scene's frame by the node's world transform (the product of the TRS or
``matrix`` transforms from the root down, glTF 2.0 section 3.5.2), named by the node (trimesh
makes repeated names unique in file order: ``wheel``, ``wheel_1``, ...; unnamed nodes get
trimesh's generated names), sorted by name. A node whose transform
mirrors (negative determinant) has its triangles' winding turned around, as glTF
requires, so normals stay outside. glTF is +Y up and right-handed like prt: no axis
change. Points and lines (non-triangle primitives) are ignored; a file without
triangles is an error.

Cleaning does what a user expects of a mesh for per-vertex shading, in this order:
weld duplicate vertices (the teapot's patch seams are separate copies of the same
points), drop degenerate faces (repeated indices after welding or an area below
:data:`prt.constants.DEGENERATE_AREA`), drop unreferenced vertices. :class:`CleanReport`
counts what was done. Normals (smooth, crease-split) are :mod:`prt.geometry.normals`.

Arrays: vertices (V, 3) float64, faces (F, 3) int64 with counter-clockwise winding seen
from outside (the right-hand rule gives the outward normal), normals (V, 3) unit.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from types import ModuleType

import numpy as np
from numpy.typing import ArrayLike, NDArray

from prt import atomic
from prt.constants import DEGENERATE_AREA, WELD_TOLERANCE
from prt.errors import PrtError
from prt.settings import positive_int
from prt.types import PathLike

#: Mesh file suffixes prt reads (lower case); the glTF ones may hold several parts.
SUFFIXES = (".obj", ".ply", ".stl", ".off", ".gltf", ".glb")
GLTF_SUFFIXES = (".gltf", ".glb")


@dataclass(frozen=True)
class MeshPart:
    """One mesh of a file: ``name`` (the glTF node's; the file's stem otherwise),
    ``vertices`` (V, 3) float64 in the file's scene frame, ``faces`` (F, 3) int64."""

    name: str
    vertices: np.ndarray
    faces: np.ndarray


def check_suffix(path: PathLike, where: str) -> None:
    """A PrtError naming ``where`` unless ``path`` has a mesh suffix prt reads."""
    if Path(path).suffix.lower() not in SUFFIXES:
        raise PrtError(f"{where}: unsupported format {Path(path).suffix!r} (use "
                       f"{', '.join(SUFFIXES)})")


@dataclass(frozen=True)
class CleanReport:
    """What :func:`clean` changed: counts of welded vertices, degenerate faces and
    unreferenced vertices removed."""

    welded: int
    degenerate: int
    unreferenced: int

    def __str__(self) -> str:
        return (f"welded {self.welded} duplicate vertices, removed {self.degenerate} "
                f"degenerate faces and {self.unreferenced} unreferenced vertices")


def mesh_files(path: PathLike) -> list[Path]:
    """The files a mesh is read from: the file, and for a ``.gltf`` the external buffers
    its ``buffers[].uri`` name (relative to it; ``data:`` URIs are inside the file), so a
    hash over them sees every byte of geometry. Unreadable JSON gives just the file (the
    loader reports it)."""
    import json

    path = Path(path)
    if path.suffix.lower() != ".gltf":
        return [path]
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
        uris = [b.get("uri") for b in doc.get("buffers", [])]
    except (OSError, ValueError, AttributeError, TypeError):
        return [path]
    from urllib.parse import unquote

    return [path] + [path.parent / unquote(u) for u in uris
                     if isinstance(u, str) and not u.startswith("data:")]


def import_trimesh() -> ModuleType:
    """The ``trimesh`` module, imported on first use (it is slow to import) with a
    Ctrl-C held until the import ends (:func:`prt.atomic.uninterrupted`): trimesh wraps
    its optional imports in ``except BaseException``, which would swallow the
    ``KeyboardInterrupt`` and let the command run on."""
    with atomic.uninterrupted():
        import trimesh
    return trimesh


def load_parts(path: PathLike) -> list[MeshPart]:
    """Read the triangle meshes of a file: one part for OBJ/PLY/STL/OFF, one per mesh
    node of a glTF file with its node transform applied (see the module notes).

    Raises
    ------
    PrtError
        Unsupported suffix, missing, unreadable or corrupt file, a file without
        triangles, NaN/Inf coordinates, or face indices outside the vertex list.
    """
    trimesh = import_trimesh()
    path = Path(path)
    where = f"mesh {str(path)!r}"
    check_suffix(path, where)
    if not path.is_file():
        raise PrtError(f"{where} not found")
    gltf = path.suffix.lower() in GLTF_SUFFIXES
    try:
        # process=False keeps the file's vertices; cleaning is ours and reports counts.
        loaded = trimesh.load(str(path), process=False, force=None if gltf else "mesh")
    except Exception as exc:  # trimesh raises many types for corrupt input
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise PrtError(f"{where} is unreadable or corrupt: {msg}") from None
    if not gltf or not isinstance(loaded, trimesh.Scene):
        raw = [(path.stem, np.eye(4), loaded)]
    else:
        raw = []
        for node in loaded.graph.nodes_geometry:
            matrix, geometry = loaded.graph[node]
            raw.append((str(node), np.asarray(matrix, dtype=np.float64),
                        loaded.geometry[geometry]))
    parts = []
    seen: dict = {}
    for name, matrix, geom in sorted(raw, key=lambda r: r[0]):
        faces = np.asarray(getattr(geom, "faces", np.empty((0, 3))))
        vertices = np.asarray(getattr(geom, "vertices", np.empty((0, 3))), dtype=np.float64)
        if faces.size == 0 or vertices.size == 0:
            continue  # points, lines: nothing to shade
        seen[name] = seen.get(name, 0) + 1
        unique = name if seen[name] == 1 else f"{name}#{seen[name]}"
        v, f = check_mesh(vertices, faces, where=f"{where}, part {unique!r}")
        v = v @ matrix[:3, :3].T + matrix[:3, 3]
        if np.linalg.det(matrix[:3, :3]) < 0:
            f = f[:, ::-1]  # a mirroring node: glTF flips the front face, keep CCW outside
        parts.append(MeshPart(unique, v, np.ascontiguousarray(f)))
    if not parts:
        raise PrtError(f"{where} has no triangles (empty or not a mesh file)")
    if not all(np.isfinite(p.vertices).all() for p in parts):
        raise PrtError(f"{where}: a node transform makes coordinates NaN/Inf")
    return parts


def load_mesh(path: PathLike) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Read one triangle mesh from a file (:data:`SUFFIXES`); polygons are triangulated
    and the parts of a glTF file (:func:`load_parts`) concatenated.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    vertices : (V, 3) float64
    faces : (F, 3) int64

    Raises
    ------
    PrtError
        As :func:`load_parts`.
    """
    parts = load_parts(path)
    offsets = np.cumsum([0] + [p.vertices.shape[0] for p in parts])
    return (np.concatenate([p.vertices for p in parts]),
            np.concatenate([p.faces + o for p, o in zip(parts, offsets, strict=False)]))


def check_mesh(vertices: ArrayLike, faces: ArrayLike,
               where: str = "mesh") -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Validate raw arrays: shapes, finite coordinates, indices in range.

    Returns (vertices (V, 3) float64, faces (F, 3) int64).
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces)
    if v.ndim != 2 or v.shape[1] != 3 or v.shape[0] == 0:
        raise PrtError(f"{where}: vertices must have shape (V, 3) with V > 0, got {v.shape}")
    if f.ndim != 2 or f.shape[1] != 3 or f.shape[0] == 0:
        raise PrtError(f"{where}: faces must have shape (F, 3) with F > 0, got {f.shape}")
    if not np.issubdtype(f.dtype, np.integer):
        raise PrtError(f"{where}: face indices must be integers, got {f.dtype}")
    bad = ~np.isfinite(v).all(axis=1)
    if bad.any():
        raise PrtError(f"{where}: {int(bad.sum())} vertices have NaN/Inf coordinates "
                       f"(first at index {int(np.argmax(bad))})")
    f = f.astype(np.int64)
    if f.min() < 0 or f.max() >= v.shape[0]:
        raise PrtError(f"{where}: face indices must be in [0, {v.shape[0]}), got "
                       f"[{int(f.min())}, {int(f.max())}]")
    return v, f


def diagonal(vertices: ArrayLike) -> float:
    """Length of the bounding-box diagonal; 1.0 for a single point (avoids a zero scale)."""
    v = np.asarray(vertices, dtype=np.float64)
    d = float(np.linalg.norm(v.max(axis=0) - v.min(axis=0)))
    return d if d > 0.0 else 1.0


def face_areas(vertices: np.ndarray, faces: np.ndarray) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Triangle areas (F,) and unnormalised normals (F, 3) = cross(p1 - p0, p2 - p0)."""
    p0, p1, p2 = (vertices[faces[:, k]] for k in range(3))
    cr = np.cross(p1 - p0, p2 - p0)
    return 0.5 * np.linalg.norm(cr, axis=1), cr


def clean(vertices: ArrayLike, faces: ArrayLike,
          where: str = "mesh") -> tuple[NDArray[np.float64], NDArray[np.int64], CleanReport]:
    """Weld, remove degenerate faces, drop unreferenced vertices.

    Parameters
    ----------
    vertices : (V, 3) float64
    faces : (F, 3) int
    where : str, names the mesh in error messages.

    Returns
    -------
    vertices : (V', 3) float64
    faces : (F', 3) int64, winding kept.
    report : CleanReport

    Raises
    ------
    PrtError
        When no face survives (every triangle degenerate).
    """
    v, f = check_mesh(vertices, faces, where)
    diag = diagonal(v)
    # Weld: snap to a grid of pitch WELD_TOLERANCE * diag and merge equal cells. The
    # first vertex of each cell (in file order) is kept, so coordinates stay exact.
    keys = np.round((v - v.min(axis=0)) / (WELD_TOLERANCE * diag)).astype(np.int64)
    _, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.reshape(-1)
    order = np.argsort(first, kind="stable")  # keep file order among survivors
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    welded = v.shape[0] - first.size
    v = v[first[order]]
    f = rank[inverse[f]]
    # Degenerate faces: repeated indices or (near-)zero area.
    area, _ = face_areas(v, f)
    repeated = (f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 0] == f[:, 2])
    degenerate = repeated | (area <= DEGENERATE_AREA * diag * diag)
    f = f[~degenerate]
    if f.shape[0] == 0:
        raise PrtError(f"{where}: every face is degenerate (zero area); nothing to shade")
    # Unreferenced vertices (the file's own, and those only degenerate faces used).
    used = np.zeros(v.shape[0], dtype=bool)
    used[f.ravel()] = True
    remap = np.cumsum(used) - 1
    report = CleanReport(welded=int(welded), degenerate=int(degenerate.sum()),
                         unreferenced=int((~used).sum()))
    return v[used], remap[f].astype(np.int64), report


def ground_plane(center: ArrayLike, size: ArrayLike,
                 resolution: int) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """A horizontal grid (normal +Y) of ``resolution`` x ``resolution`` quads.

    Parameters
    ----------
    center : (3,) a point on the plane, the grid's centre (world units)
    size : (2,) extent in x and z (world units, > 0)
    resolution : int >= 1, quads per side; each quad is split into two triangles.

    Returns
    -------
    vertices : ((resolution + 1)**2, 3) float64, row-major over z then x
    faces : (2 resolution**2, 3) int64, counter-clockwise seen from +Y
    """
    c = np.asarray(center, dtype=np.float64)
    s = np.asarray(size, dtype=np.float64)
    if c.shape != (3,) or not np.all(np.isfinite(c)):
        raise PrtError(f"ground center must be 3 finite numbers, got {center!r}")
    if s.shape != (2,) or not np.all(np.isfinite(s)) or np.any(s <= 0):
        raise PrtError(f"ground size must be 2 positive numbers, got {size!r}")
    n = positive_int(resolution, "resolution")
    x = c[0] + s[0] * (np.arange(n + 1) / n - 0.5)
    z = c[2] + s[1] * (np.arange(n + 1) / n - 0.5)
    zz, xx = np.meshgrid(z, x, indexing="ij")
    verts = np.stack([xx.ravel(), np.full(xx.size, c[1]), zz.ravel()], axis=1)
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")  # i along z, j along x
    a = (i * (n + 1) + j).ravel()
    b, cc, d = a + 1, a + n + 1, a + n + 2  # +x, +z, +x+z
    # Seen from +Y (looking down -Y) with x right and z down the screen, (a, cc, b)
    # is counter-clockwise: cross(+z, +x) = +y.
    faces = np.concatenate([np.stack([a, cc, b], axis=1), np.stack([b, cc, d], axis=1)])
    return verts, faces.astype(np.int64)
