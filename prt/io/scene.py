"""TOML scene files: camera, lighting, transfer settings, objects and a ground plane.

The schema is the one in docs/ARCHITECTURE.md ("Scene file"). Paths are relative to the
scene file. Every table is checked strictly: an unknown key, a wrong type or an
impossible value is a :class:`PrtError` naming the file, the table, the key and (when it
can be found) the line. Object transforms are composed as homogeneous 4x4 matrices with
:mod:`prt.geometry.rotation`: either ``matrix`` (4 rows of 4) or ``translate`` / ``rotate`` /
``scale`` (applied scale, then rotate, then translate); non-invertible ones are refused.

:meth:`Scene.build` loads, cleans and transforms every mesh into one welded world-space
:class:`prt.geometry.world.SceneMesh`, the input of :func:`prt.transfer.compute.compute`;
double-sided objects get a twin layer (:mod:`prt.geometry.twins`) so each side has its
own transfer. Errors give the line of the key inside its own table
(:class:`prt.io.tomlcheck.Context`).
"""

from __future__ import annotations

import hashlib
import tomllib
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from prt import settings
from prt.constants import SINGULAR_DET
from prt.errors import ParamError, PrtError
from prt.geometry import rotation, world
from prt.geometry.camera import Camera
from prt.geometry.material import Material
from prt.geometry.mesh import check_suffix, mesh_files
from prt.geometry.normals import CREASE_ANGLE
from prt.io.tomlcheck import Context, albedo_of, bool_of, check_keys, file_of, vec_of
from prt.types import PathLike

_TOP = ("camera", "lighting", "transfer", "object", "ground")
_CAMERA = ("origin", "target", "up", "vfov", "width", "height")
_LIGHTING = ("envmap", "layout", "rotate")
_TRANSFER = ("order", "mode", "samples", "bounces", "tolerance", "seed", "refine",
             "vertex_transfer", "cluster", "compress")
_OBJECT = ("name", "mesh", "part", "albedo", "material", "double_sided", "crease_angle", "translate",
           "rotate", "scale", "matrix")
_GROUND = ("center", "size", "resolution", "albedo", "material", "double_sided")
_MATERIAL = ("type", "diffuse", "specular", "exponent")


@dataclass(frozen=True)
class Lighting:
    """The ``[lighting]`` table: environment map path (absolute), layout ("latlong",
    "angular" or None to guess from the image) and rotation as a unit quaternion
    (w, x, y, z), (4,) float64; rotating lighting by R means L'(w) = L(R^-1 w)."""

    envmap: Path
    layout: str | None
    rotation: np.ndarray


@dataclass(frozen=True)
class SceneObject:
    """One ``[[object]]``: mesh path (absolute), object-to-world matrix (4, 4), linear
    RGB albedo (3,) in [0, 1] (the material's diffuse reflectance), double-sided flag,
    crease angle in degrees (edges sharper than it stay hard:
    :func:`prt.geometry.mesh.crease_normals`), material
    (:class:`prt.geometry.material.Material`; None: diffuse with ``albedo``), and the
    ``part`` of a glTF file to take (a node name, :func:`prt.geometry.mesh.load_parts`;
    None: every part, each an object of its own named ``name/part``)."""

    name: str
    mesh: Path
    matrix: np.ndarray
    albedo: np.ndarray
    double_sided: bool
    crease_angle: float = CREASE_ANGLE
    material: Material | None = None
    part: str | None = None


@dataclass(frozen=True)
class Ground:
    """The ``[ground]`` plane: horizontal (+Y normal) grid through ``center``."""

    center: np.ndarray
    size: np.ndarray
    resolution: int
    albedo: np.ndarray
    double_sided: bool = False
    material: Material | None = None


@dataclass(frozen=True)
class Scene:
    """A parsed scene file. ``camera`` and ``lighting`` are None when the file has no
    such table (a precompute needs neither). ``hash`` is the sha256 (hex) of the scene
    file's bytes and of every mesh file's bytes, in object order, the ``[transfer]
    cluster`` line left out (where a transfer is computed does not change it).
    ``cluster`` is that line's value (``local:N`` or a Dask scheduler address) or None;
    ``compress`` the ``[transfer] compress`` table (:class:`prt.settings.Compression`:
    the precompute writes the transfer CPCA-compressed, :mod:`prt.compress`) or None."""

    path: Path
    camera: Camera | None
    lighting: Lighting | None
    transfer: settings.TransferSettings
    objects: tuple
    ground: Ground | None
    hash: str
    cluster: str | None = None
    compress: settings.Compression | None = None

    @property
    def glossy(self) -> bool:
        """True when some object (or the ground) has a glossy material."""
        parts = list(self.objects) + ([self.ground] if self.ground is not None else [])
        return any(p.material is not None and p.material.glossy for p in parts)

    def build(self) -> world.SceneMesh:
        """Load, clean and transform every object into one
        :class:`prt.geometry.world.SceneMesh`, with a twin layer for the double-sided
        ones (:func:`prt.geometry.world.build`)."""
        return world.build(self.objects, self.ground, where=str(self.path))


# ----------------------------------------------------------------------- parsing


def _camera(ctx, data):
    check_keys(ctx, "camera", data, _CAMERA)
    kw: dict[str, Any] = {}
    for key in ("origin", "target", "up"):
        if key in data or key != "up":
            kw[key] = tuple(vec_of(ctx, "camera", data, key, 3))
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
    check_keys(ctx, "lighting", data, _LIGHTING)
    env = file_of(ctx, "lighting", data, "envmap", base)
    layout = data.get("layout")
    if layout is not None:
        try:
            settings.check_layout(layout)
        except ParamError as exc:
            raise ctx.error("lighting", "layout", str(exc)) from None
    try:
        q = rotation.from_spec(data.get("rotate"), where="rotate")
    except PrtError as exc:
        raise ctx.error("lighting", "rotate", str(exc)) from None
    return Lighting(envmap=env, layout=layout, rotation=q)


def _transfer(ctx, data):
    """The ``[transfer]`` table over the defaults of :class:`prt.settings.TransferSettings`
    (converged interreflection unless ``bounces`` is given)."""
    check_keys(ctx, "transfer", data, _TRANSFER)
    # where, not what (_cluster); what is done after the transfer (_compress)
    data = {k: v for k, v in data.items() if k not in ("cluster", "compress")}
    for key in ("order", "samples", "bounces", "seed"):
        val = data.get(key, 0)
        if isinstance(val, bool) or not isinstance(val, int):
            raise ctx.error("transfer", key, f"{key} must be an integer, got {val!r}")
    try:
        return settings.TransferSettings().override(**data)
    except ParamError as exc:  # the parameter is the key: its line in [transfer]
        raise ctx.error("transfer", exc.param, str(exc)) from None


def _compress(ctx, data):
    """``[transfer] compress = { clusters = K, components = N }``: CPCA compression of
    the finished transfer (:class:`prt.settings.Compression`), or None."""
    if "compress" not in data:
        return None
    try:
        return settings.Compression.of(data["compress"])
    except ParamError as exc:
        raise ctx.error("transfer", "compress", str(exc)) from None


def _cluster(ctx, data):
    """``[transfer] cluster``: where the precompute runs (``local:N`` or a Dask scheduler
    address, :func:`prt.settings.check_cluster`), or None. An execution option, kept out
    of the settings: the transfer computed is the same wherever it runs."""
    if "cluster" not in data:
        return None
    try:
        return settings.check_cluster(data["cluster"])
    except ParamError as exc:
        raise ctx.error("transfer", "cluster", str(exc)) from None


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
        t = vec_of(ctx, table, data, "translate", 3, (0.0, 0.0, 0.0))
        try:
            q = rotation.from_spec(data.get("rotate"), where="rotate")
        except PrtError as exc:
            raise ctx.error(table, "rotate", str(exc)) from None
        s = data.get("scale", 1.0)
        if isinstance(s, int | float) and not isinstance(s, bool):
            s = np.full(3, float(s))
        else:
            s = vec_of(ctx, table, data, "scale", 3)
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
    ctx.name(table, ("object", k))
    check_keys(ctx, table, data, _OBJECT)
    path = file_of(ctx, table, data, "mesh", base)
    part = data.get("part")
    if part is not None and (not isinstance(part, str) or not part):
        raise ctx.error(table, "part", f"part must be a node name (string), got {part!r}")
    name = data.get("name", part or path.stem)
    if not isinstance(name, str) or not name:
        raise ctx.error(table, "name", f"name must be a non-empty string, got {name!r}")
    table = f"object {name!r}"
    ctx.name(table, ("object", k))
    try:
        check_suffix(path, f"mesh {str(path)!r}")
    except PrtError as exc:
        raise ctx.error(table, "mesh", str(exc)) from None
    if not path.is_file():
        raise ctx.error(table, "mesh", f"mesh file {str(path)!r} not found")
    crease = data.get("crease_angle", CREASE_ANGLE)
    if (isinstance(crease, bool) or not isinstance(crease, int | float)
            or not 0.0 <= crease <= 180.0):
        raise ctx.error(table, "crease_angle",
                        f"crease_angle must be a number of degrees in [0, 180], got {crease!r}")
    material = _material(ctx, table, data, (0.8, 0.8, 0.8))
    return SceneObject(name=name, mesh=path, matrix=_matrix(ctx, table, data),
                       albedo=material.diffuse,
                       double_sided=bool_of(ctx, table, data, "double_sided", False),
                       crease_angle=float(crease), material=material, part=part)


def _material(ctx, table, data, default_albedo):
    """The ``material`` table of an object or the ground (prt.geometry.material), or a
    diffuse material of its ``albedo`` when it has none."""
    if "material" not in data:
        return Material.make("diffuse", albedo_of(ctx, table, data, default_albedo))
    if "albedo" in data:
        raise ctx.error(table, "albedo", "give albedo or a material table, not both "
                        "(the material's diffuse is the albedo)")
    spec = data["material"]
    if not isinstance(spec, dict):
        raise ctx.error(table, "material", f"material must be a table, got {spec!r}")
    for key in spec:
        if key not in _MATERIAL:
            raise ctx.error(table, "material", f"material: unknown key {key!r} (allowed: "
                            f"{', '.join(_MATERIAL)})")
    kind = spec.get("type")
    if kind is None:
        raise ctx.error(table, "material", "material needs a type (diffuse or glossy)")
    if kind == "glossy":
        missing = [k for k in ("diffuse", "specular", "exponent") if k not in spec]
        if missing:
            raise ctx.error(table, "material", f"a glossy material needs "
                            f"{', '.join(missing)}")
    args = {k: v for k, v in spec.items() if k != "type"}
    if kind == "diffuse":
        args.setdefault("diffuse", default_albedo)
    try:
        return Material.make(kind, **args)
    except PrtError as exc:
        raise ctx.error(table, "material", f"material: {exc}") from None


def _ground(ctx, data):
    check_keys(ctx, "ground", data, _GROUND)
    center = vec_of(ctx, "ground", data, "center", 3, (0.0, 0.0, 0.0))
    size = vec_of(ctx, "ground", data, "size", 2)
    if np.any(size <= 0):
        raise ctx.error("ground", "size", f"size must be positive, got {size.tolist()}")
    res = data.get("resolution", 64)
    if isinstance(res, bool) or not isinstance(res, int) or res < 1:
        raise ctx.error("ground", "resolution", f"resolution must be a positive integer, "
                        f"got {res!r}")
    material = _material(ctx, "ground", data, (0.7, 0.7, 0.7))
    return Ground(center=center, size=size, resolution=res, albedo=material.diffuse,
                  double_sided=bool_of(ctx, "ground", data, "double_sided", False),
                  material=material)


def scene_hash(scene_bytes: bytes, mesh_paths: Iterable[PathLike]) -> str:
    """sha256 (hex) over the scene file's bytes and each mesh file's bytes, in order (a
    ``.gltf`` with the external buffers it names, :func:`prt.geometry.mesh.mesh_files`);
    each part is length-prefixed so different splits cannot collide."""
    h = hashlib.sha256(b"prt-scene-hash-v1\0")
    files = [f for p in mesh_paths for f in mesh_files(p)]
    for data in [scene_bytes] + [_read(f) for f in files]:
        h.update(len(data).to_bytes(8, "little"))
        h.update(data)
    return h.hexdigest()


def _read(path):
    try:
        return Path(path).read_bytes()
    except OSError as exc:
        raise PrtError(f"mesh data {str(path)!r} cannot be read: "
                       f"{exc.strerror or exc}") from None


def load(path: PathLike) -> Scene:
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
    ctx = Context(path, text)
    for key in data:
        if key not in _TOP:
            raise ctx.error(None, key, f"unknown table or key {key!r} "
                            f"(allowed: {', '.join(_TOP)})")
    base = path.resolve().parent
    camera = _camera(ctx, data["camera"]) if "camera" in data else None
    lighting = _lighting(ctx, data["lighting"], base) if "lighting" in data else None
    transfer = _transfer(ctx, data.get("transfer", {}))
    cluster = _cluster(ctx, data.get("transfer", {}))
    compress = _compress(ctx, data.get("transfer", {}))
    objs = data.get("object", [])
    if isinstance(objs, dict) or not isinstance(objs, list):
        raise ctx.error(None, "object", "objects must be an array of tables: write [[object]]")
    objects = tuple(_object(ctx, k, o, base) for k, o in enumerate(objs))
    ground = _ground(ctx, data["ground"]) if "ground" in data else None
    if not objects and ground is None:
        raise PrtError(f"{path}: the scene has no [[object]] and no [ground]: nothing to shade")
    skip = ctx.line_of("transfer", "cluster") if cluster is not None else None
    if skip is not None:  # the same transfer wherever it runs: hash the rest
        skip -= 1
        raw = "".join(line for n, line in enumerate(text.splitlines(keepends=True))
                      if n != skip).encode("utf-8")
    return Scene(path=path, camera=camera, lighting=lighting, transfer=transfer,
                 objects=objects, ground=ground,
                 hash=scene_hash(raw, [o.mesh for o in objects]), cluster=cluster,
                 compress=compress)
