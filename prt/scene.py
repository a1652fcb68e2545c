"""TOML scene files: camera, lighting, transfer settings, objects and a ground plane.

The schema is the one in docs/ARCHITECTURE.md ("Scene file"). Paths are relative to the
scene file. Every table is checked strictly: an unknown key, a wrong type or an
impossible value is a :class:`PrtError` naming the file, the table, the key and (when it
can be found) the line. Object transforms are composed as homogeneous 4x4 matrices with
:mod:`prt.rotation`: either ``matrix`` (4 rows of 4) or ``translate`` / ``rotate`` /
``scale`` (applied scale, then rotate, then translate); non-invertible ones are refused.

:meth:`Scene.build` loads, cleans (:func:`prt.mesh.clean`) and transforms every mesh into
one welded world-space :class:`SceneMesh`, the input of :func:`prt.transfer.compute`;
double-sided objects get a twin layer (:func:`with_twins`) so each side has its own
transfer.
"""

import hashlib
import logging
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from prt import mesh as meshmod
from prt import rotation
from prt.camera import Camera
from prt.constants import DEFAULT_TOLERANCE, SINGULAR_DET
from prt.errors import PrtError
from prt.transfer import MODES, check_settings

log = logging.getLogger("prt")

_TOP = ("camera", "lighting", "transfer", "object", "ground")
_CAMERA = ("origin", "target", "up", "vfov", "width", "height")
_LIGHTING = ("envmap", "layout", "rotate")
_TRANSFER = ("order", "mode", "samples", "bounces", "tolerance", "seed")
_OBJECT = ("name", "mesh", "albedo", "double_sided", "crease_angle", "translate", "rotate",
           "scale", "matrix")
_GROUND = ("center", "size", "resolution", "albedo", "double_sided")
LAYOUTS = ("latlong", "angular")


@dataclass(frozen=True)
class Lighting:
    """The ``[lighting]`` table: environment map path (absolute), layout ("latlong",
    "angular" or None to guess from the image) and rotation as a unit quaternion
    (w, x, y, z), (4,) float64; rotating lighting by R means L'(w) = L(R^-1 w)."""

    envmap: Path
    layout: str | None
    rotation: np.ndarray


@dataclass(frozen=True)
class TransferSettings:
    """The ``[transfer]`` table (defaults: order 5, shadowed, 256 samples, seed 0, and
    interreflection iterated to convergence: ``tolerance`` =
    :data:`prt.constants.DEFAULT_TOLERANCE`). ``bounces`` in the table asks for a fixed
    count instead (``tolerance`` is then None and ``bounces`` is used)."""

    order: int = 5
    mode: str = "shadowed"
    samples: int = 256
    bounces: int = 2
    tolerance: float | None = DEFAULT_TOLERANCE
    seed: int = 0


@dataclass(frozen=True)
class SceneObject:
    """One ``[[object]]``: mesh path (absolute), object-to-world matrix (4, 4), linear
    RGB albedo (3,) in [0, 1], double-sided flag, crease angle in degrees (edges
    sharper than it stay hard: :func:`prt.mesh.crease_normals`)."""

    name: str
    mesh: Path
    matrix: np.ndarray
    albedo: np.ndarray
    double_sided: bool
    crease_angle: float = meshmod.CREASE_ANGLE


@dataclass(frozen=True)
class Ground:
    """The ``[ground]`` plane: horizontal (+Y normal) grid through ``center``."""

    center: np.ndarray
    size: np.ndarray
    resolution: int
    albedo: np.ndarray
    double_sided: bool = False


@dataclass
class SceneMesh:
    """All objects welded into one world-space triangle mesh.

    Attributes
    ----------
    positions : (V, 3) float64, world units
    normals : (V, 3) float64, unit, smooth (angle-weighted) in world space
    faces : (F, 3) int64, counter-clockwise seen from the front (the normal side)
    albedo : (V, 3) float32, linear RGB of the vertex's object
    object_id : (V,) int32, index into ``names``
    double_sided : (F,) bool, the face's object flag
    names : list of str, object names (the ground plane is "ground", last)
    reports : list of prt.mesh.CleanReport, one per mesh object
    face_twin : (F,) int32, the face on the other side of the same triangle, -1 for a
        single-sided face (set in both directions: face_twin[face_twin[f]] == f)
    n_traced_faces : int, faces[:n_traced_faces] are the original faces, the only ones
        put into Embree; faces[n_traced_faces:] are twins (see :func:`with_twins`)

    A double-sided object is stored as two one-sided layers: every vertex of it has a
    twin (same position, albedo and object id, negated normal), stored after all the
    original vertices, and every face (a, b, c) a twin (a', c', b') over the twin vertices,
    so each side carries its own transfer. A ray or camera hit on the back of traced
    face f with ``face_twin[f] >= 0`` shades with face ``face_twin[f]``, its
    barycentrics remapped for the reversed winding: weights (1-u-v, u, v) on (a, b, c)
    are weights (1-u-v, v, u) on (a', c', b'). Defaults (None) mean no twins.
    """

    positions: np.ndarray
    normals: np.ndarray
    faces: np.ndarray
    albedo: np.ndarray
    object_id: np.ndarray
    double_sided: np.ndarray
    names: list = field(default_factory=list)
    reports: list = field(default_factory=list)
    face_twin: np.ndarray | None = None
    n_traced_faces: int | None = None

    def __post_init__(self):
        F = np.shape(self.faces)[0]
        if self.face_twin is None:
            self.face_twin = np.full(F, -1, dtype=np.int32)
        if self.n_traced_faces is None:
            self.n_traced_faces = F


def with_twins(mesh: SceneMesh) -> SceneMesh:
    """``mesh`` with a twin layer for its double-sided faces (see :class:`SceneMesh`).

    Every vertex used by a double-sided face is copied (same position, albedo, object
    id; negated normal) after the existing vertices, and every double-sided face
    (a, b, c) gets a twin (a', c', b') after the existing faces. Existing indices do not
    change. A mesh that already has twins is returned unchanged.
    """
    if np.any(np.asarray(mesh.face_twin) >= 0) or not np.any(mesh.double_sided):
        return mesh
    F = np.asarray(mesh.faces)
    V = mesh.positions.shape[0]
    two = np.flatnonzero(mesh.double_sided)
    src = np.unique(F[two])  # the vertices to copy, in index order
    new_index = np.full(V, -1, dtype=np.int64)
    new_index[src] = V + np.arange(src.shape[0])
    tf = new_index[F[two]][:, [0, 2, 1]]  # reversed winding: the normal flips
    n_f = F.shape[0]
    face_twin = np.full(n_f + two.shape[0], -1, dtype=np.int32)
    face_twin[two] = n_f + np.arange(two.shape[0])
    face_twin[n_f:] = two
    return SceneMesh(
        positions=np.concatenate([mesh.positions, mesh.positions[src]]),
        normals=np.concatenate([mesh.normals, -mesh.normals[src]]),
        faces=np.concatenate([F, tf]).astype(F.dtype),
        albedo=np.concatenate([mesh.albedo, mesh.albedo[src]]),
        object_id=np.concatenate([mesh.object_id, mesh.object_id[src]]),
        double_sided=np.concatenate([mesh.double_sided, np.ones(two.shape[0], bool)]),
        names=list(mesh.names), reports=list(mesh.reports), face_twin=face_twin,
        n_traced_faces=n_f)


@dataclass(frozen=True)
class Scene:
    """A parsed scene file. ``camera`` and ``lighting`` are None when the file has no
    such table (a precompute needs neither). ``hash`` is the sha256 (hex) of the scene
    file's bytes and of every mesh file's bytes, in object order."""

    path: Path
    camera: Camera | None
    lighting: Lighting | None
    transfer: TransferSettings
    objects: tuple
    ground: Ground | None
    hash: str

    def build(self) -> SceneMesh:
        """Load, clean and transform every object into one :class:`SceneMesh`, with a
        twin layer for the double-sided ones (:func:`with_twins`)."""
        parts = []
        reports = []
        for obj in self.objects:
            v, f = meshmod.load_mesh(obj.mesh)
            v, f, report = meshmod.clean(v, f, where=f"{self.path}: object {obj.name!r}")
            if report.welded or report.degenerate or report.unreferenced:
                log.info("%s: %s", obj.name, report)
            reports.append(report)
            w = rotation.apply_points(obj.matrix, v)
            if np.linalg.det(obj.matrix[:3, :3]) < 0:
                f = f[:, ::-1]  # a mirror turns the winding around; keep normals outside
            # normals in world space, after the transform (non-uniform scale changes
            # them and the dihedral angles); hard edges split their vertices
            w, f, n, _ = meshmod.crease_normals(w, f, obj.crease_angle)
            parts.append((w, f, n, obj.albedo, obj.double_sided))
        if self.ground is not None:
            g = self.ground
            v, f = meshmod.ground_plane(g.center, g.size, g.resolution)
            parts.append((v, f, meshmod.vertex_normals(v, f), g.albedo, g.double_sided))
        P, N, F, A, I, D = [], [], [], [], [], []
        offset = 0
        for k, (v, f, n, alb, two) in enumerate(parts):
            P.append(v)
            N.append(n)
            F.append(f + offset)
            A.append(np.broadcast_to(alb, v.shape))
            I.append(np.full(v.shape[0], k, dtype=np.int32))
            D.append(np.full(f.shape[0], two, dtype=bool))
            offset += v.shape[0]
        names = [o.name for o in self.objects] + (["ground"] if self.ground else [])
        return with_twins(SceneMesh(
            positions=np.concatenate(P), normals=np.concatenate(N),
            faces=np.concatenate(F).astype(np.int64),
            albedo=np.concatenate(A).astype(np.float32), object_id=np.concatenate(I),
            double_sided=np.concatenate(D), names=names, reports=reports))


# ----------------------------------------------------------------------- parsing


class _Ctx:
    """Error context: the file, its text (for line numbers) and the current table."""

    def __init__(self, path, text):
        self.path = path
        self.lines = text.splitlines()

    def line_of(self, key):
        pat = re.compile(r"^\s*" + re.escape(key) + r"\s*=")
        for n, line in enumerate(self.lines, 1):
            if pat.match(line):
                return n
        return None

    def error(self, table, key, msg):
        line = self.line_of(key) if key else None
        at = f":{line}" if line else ""
        where = f"[{table}] " if table else ""
        return PrtError(f"{self.path}{at}: {where}{msg}")


def _check_keys(ctx, table, data, allowed):
    if not isinstance(data, dict):
        raise ctx.error(None, table, f"'{table}' must be a table")
    for key in data:
        if key not in allowed:
            raise ctx.error(table, key, f"unknown key {key!r} (allowed: {', '.join(allowed)})")


def _vec(ctx, table, data, key, n, default=None):
    if key not in data:
        if default is None:
            raise ctx.error(table, None, f"missing key {key!r}")
        return np.asarray(default, dtype=np.float64)
    val = data[key]
    ok = (isinstance(val, list) and len(val) == n
          and all(isinstance(x, int | float) and not isinstance(x, bool) for x in val))
    if not ok:
        raise ctx.error(table, key, f"{key} must be a list of {n} numbers, got {val!r}")
    a = np.asarray(val, dtype=np.float64)
    if not np.all(np.isfinite(a)):
        raise ctx.error(table, key, f"{key} must be finite, got {val!r}")
    return a


def _albedo(ctx, table, data, default):
    a = _vec(ctx, table, data, "albedo", 3, default)
    if np.any(a < 0.0) or np.any(a > 1.0):
        raise ctx.error(table, "albedo", f"albedo must be in [0, 1] (linear RGB), "
                        f"got {a.tolist()}")
    return a


def _bool(ctx, table, data, key, default):
    val = data.get(key, default)
    if not isinstance(val, bool):
        raise ctx.error(table, key, f"{key} must be true or false, got {val!r}")
    return val


def _file(ctx, table, data, key, base):
    val = data.get(key)
    if not isinstance(val, str) or not val:
        raise ctx.error(table, key if key in data else None,
                        f"{key} must be a file path (string), got {val!r}")
    return (base / val).resolve()


def _camera(ctx, data):
    _check_keys(ctx, "camera", data, _CAMERA)
    kw = {}
    for key in ("origin", "target", "up"):
        if key in data or key != "up":
            kw[key] = tuple(_vec(ctx, "camera", data, key, 3))
    for key, kind in (("vfov", (int, float)), ("width", int), ("height", int)):
        if key in data:
            val = data[key]
            if isinstance(val, bool) or not isinstance(val, kind):
                what = "a number" if key == "vfov" else "an integer number of pixels"
                raise ctx.error("camera", key, f"{key} must be {what}, got {val!r}")
            kw[key] = val
    try:
        return Camera(**kw)
    except PrtError as exc:
        raise ctx.error("camera", None, str(exc)) from None


def _lighting(ctx, data, base):
    _check_keys(ctx, "lighting", data, _LIGHTING)
    env = _file(ctx, "lighting", data, "envmap", base)
    layout = data.get("layout")
    if layout is not None and layout not in LAYOUTS:
        raise ctx.error("lighting", "layout", f"layout must be one of {', '.join(LAYOUTS)}, "
                        f"got {layout!r}")
    try:
        q = rotation.from_spec(data.get("rotate"), where="rotate")
    except PrtError as exc:
        raise ctx.error("lighting", "rotate", str(exc)) from None
    return Lighting(envmap=env, layout=layout, rotation=q)


def _transfer(ctx, data):
    _check_keys(ctx, "transfer", data, _TRANSFER)
    d = TransferSettings()
    if "bounces" in data and "tolerance" in data:
        raise ctx.error("transfer", "tolerance", "give bounces or tolerance, not both")
    vals = {k: data.get(k, getattr(d, k)) for k in _TRANSFER}
    if "bounces" in data:
        vals["tolerance"] = None  # a fixed count was asked for
    for key in ("order", "samples", "bounces", "seed"):
        if isinstance(vals[key], bool) or not isinstance(vals[key], int):
            raise ctx.error("transfer", key, f"{key} must be an integer, got {vals[key]!r}")
    if vals["mode"] not in MODES:
        raise ctx.error("transfer", "mode", f"mode must be one of {', '.join(MODES)}, "
                        f"got {vals['mode']!r}")
    try:
        order, mode, samples, bounces, tol, seed = check_settings(
            vals["order"], vals["mode"], vals["samples"], vals["bounces"], vals["tolerance"],
            vals["seed"])
    except PrtError as exc:
        bad = next((k for k in _TRANSFER if k in str(exc).split()[0]), None)
        raise ctx.error("transfer", bad, str(exc)) from None
    return TransferSettings(order, mode, samples, bounces, tol, seed)


def _matrix(ctx, table, data):
    """Object-to-world 4x4 matrix of an object table."""
    trs = [k for k in ("translate", "rotate", "scale") if k in data]
    if "matrix" in data:
        if trs:
            raise ctx.error(table, "matrix", f"give matrix or translate/rotate/scale, "
                            f"not both (found {trs[0]!r} too)")
        val = data["matrix"]
        ok = (isinstance(val, list) and len(val) == 4
              and all(isinstance(r, list) and len(r) == 4 for r in val)
              and all(isinstance(x, int | float) and not isinstance(x, bool)
                      for r in val for x in r))
        if not ok:
            raise ctx.error(table, "matrix", "matrix must be 4 rows of 4 numbers")
        M = np.asarray(val, dtype=np.float64)
        if not np.all(np.isfinite(M)):
            raise ctx.error(table, "matrix", "matrix must be finite")
    else:
        t = _vec(ctx, table, data, "translate", 3, (0.0, 0.0, 0.0))
        try:
            q = rotation.from_spec(data.get("rotate"), where="rotate")
        except PrtError as exc:
            raise ctx.error(table, "rotate", str(exc)) from None
        s = data.get("scale", 1.0)
        if isinstance(s, int | float) and not isinstance(s, bool):
            s = np.full(3, float(s))
        else:
            s = _vec(ctx, table, data, "scale", 3)
        if not np.all(np.isfinite(s)) or np.any(s == 0.0):
            raise ctx.error(table, "scale", f"scale must be finite and non-zero, got "
                            f"{data.get('scale')!r} (a zero scale flattens the object)")
        M = rotation.affine_from_trs(t, q, s)
    A = M[:3, :3]
    big = max(float(np.max(np.abs(A))), 1e-300)
    if abs(np.linalg.det(A / big)) < SINGULAR_DET:
        raise ctx.error(table, "matrix" if "matrix" in data else "scale",
                        "transform is not invertible (its 3x3 part is singular): the object "
                        "would be flattened")
    try:
        rotation.affine_inverse(M)
    except PrtError as exc:
        raise ctx.error(table, "matrix", str(exc)) from None
    return M


def _object(ctx, k, data, base):
    table = f"object #{k + 1}"
    _check_keys(ctx, table, data, _OBJECT)
    path = _file(ctx, table, data, "mesh", base)
    name = data.get("name", path.stem)
    if not isinstance(name, str) or not name:
        raise ctx.error(table, "name", f"name must be a non-empty string, got {name!r}")
    table = f"object {name!r}"
    if path.suffix.lower() not in meshmod.SUFFIXES:
        raise ctx.error(table, "mesh", f"mesh {str(path)!r}: unsupported format "
                        f"{path.suffix!r} (use .obj or .ply)")
    if not path.is_file():
        raise ctx.error(table, "mesh", f"mesh file {str(path)!r} not found")
    crease = data.get("crease_angle", meshmod.CREASE_ANGLE)
    if (isinstance(crease, bool) or not isinstance(crease, int | float)
            or not 0.0 <= crease <= 180.0):
        raise ctx.error(table, "crease_angle",
                        f"crease_angle must be a number of degrees in [0, 180], got {crease!r}")
    return SceneObject(name=name, mesh=path, matrix=_matrix(ctx, table, data),
                       albedo=_albedo(ctx, table, data, (0.8, 0.8, 0.8)),
                       double_sided=_bool(ctx, table, data, "double_sided", False),
                       crease_angle=float(crease))


def _ground(ctx, data):
    _check_keys(ctx, "ground", data, _GROUND)
    center = _vec(ctx, "ground", data, "center", 3, (0.0, 0.0, 0.0))
    size = _vec(ctx, "ground", data, "size", 2)
    if np.any(size <= 0):
        raise ctx.error("ground", "size", f"size must be positive, got {size.tolist()}")
    res = data.get("resolution", 64)
    if isinstance(res, bool) or not isinstance(res, int) or res < 1:
        raise ctx.error("ground", "resolution", f"resolution must be a positive integer, "
                        f"got {res!r}")
    return Ground(center=center, size=size, resolution=res,
                  albedo=_albedo(ctx, "ground", data, (0.7, 0.7, 0.7)),
                  double_sided=_bool(ctx, "ground", data, "double_sided", False))


def scene_hash(scene_bytes, mesh_paths):
    """sha256 (hex) over the scene file's bytes and each mesh file's bytes, in order;
    each part is length-prefixed so different splits cannot collide."""
    h = hashlib.sha256(b"prt-scene-hash-v1\0")
    for data in [scene_bytes] + [Path(p).read_bytes() for p in mesh_paths]:
        h.update(len(data).to_bytes(8, "little"))
        h.update(data)
    return h.hexdigest()


def load(path) -> Scene:
    """Parse and validate a scene file.

    Parameters
    ----------
    path : str or Path of a ``.toml`` scene (docs/ARCHITECTURE.md, "Scene file")

    Returns
    -------
    Scene

    Raises
    ------
    PrtError
        Missing file, TOML syntax error (with line and column), unknown key, wrong
        type, impossible value, missing mesh file, non-invertible transform.
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise PrtError(f"scene file {str(path)!r} not found") from None
    except OSError as exc:
        raise PrtError(f"scene file {str(path)!r} cannot be read: {exc.strerror}") from None
    try:
        text = raw.decode("utf-8")
        data = tomllib.loads(text)
    except UnicodeDecodeError:
        raise PrtError(f"{path}: not a UTF-8 text file (is it a TOML scene?)") from None
    except tomllib.TOMLDecodeError as exc:
        raise PrtError(f"{path}: TOML syntax error: {exc}") from None
    ctx = _Ctx(path, text)
    for key in data:
        if key not in _TOP:
            raise ctx.error(None, key, f"unknown table or key {key!r} "
                            f"(allowed: {', '.join(_TOP)})")
    base = path.resolve().parent
    camera = _camera(ctx, data["camera"]) if "camera" in data else None
    lighting = _lighting(ctx, data["lighting"], base) if "lighting" in data else None
    transfer = _transfer(ctx, data.get("transfer", {}))
    objs = data.get("object", [])
    if isinstance(objs, dict) or not isinstance(objs, list):
        raise ctx.error(None, "object", "objects must be an array of tables: write [[object]]")
    objects = tuple(_object(ctx, k, o, base) for k, o in enumerate(objs))
    ground = _ground(ctx, data["ground"]) if "ground" in data else None
    if not objects and ground is None:
        raise PrtError(f"{path}: the scene has no [[object]] and no [ground]: nothing to shade")
    return Scene(path=path, camera=camera, lighting=lighting, transfer=transfer,
                 objects=objects, ground=ground,
                 hash=scene_hash(raw, [o.mesh for o in objects]))
