"""The versioned, self-describing transfer file (``.npz``) that ``prt precompute`` writes.

Contents (docs/ARCHITECTURE.md, "Transfer file"): ``format_version``, ``prt_version``,
``convention`` (:data:`prt.CONVENTION`), ``kind`` (the transfer kind, :mod:`prt.kinds`)
and the kind's own members (``coeffs`` (V, C) or (V, C, 3) float32 or float16 for the
vector kinds), ``positions`` (V, 3) float64, ``normals`` (V, 3) float32, ``faces`` (F, 3)
int32, ``albedo`` (V, 3) float32, ``object_id`` (V,) int32, ``order``, ``mode``,
``samples``, ``bounces``, ``seed``, ``scene_hash``; also ``double_sided`` (F,) bool,
``object_names`` (K,) str, ``face_twin`` (F,) int32 and ``n_traced_faces`` (the twin
layer of double-sided surfaces, :mod:`prt.geometry.twins`); ``vertex_transfer`` when
it is not ``"point"`` (a file without it holds the vertex points' transfer, as every
file written before the setting existed). Every entry is a plain ``.npy`` member (no
pickles), readable by ``numpy.load``.

Format version 3 stores the kind explicitly; version-2 files (no ``kind``) still load,
their kind being the one their mode produces (:data:`prt.settings.MODE_KIND`).

The file is written atomically and byte-reproducibly (members in a fixed order, fixed
zip timestamps), so the same inputs give the same bytes. :func:`load` refuses a file
whose format version, convention or scene hash differs from what the caller expects,
saying which; any other unreadable, truncated or corrupt file is a one-line
:class:`PrtError` naming the file.
"""

from __future__ import annotations

import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

import prt
from prt import atomic
from prt.errors import PrtError
from prt.geometry.twins import TwinLayer
from prt.geometry.world import SceneMesh, Surface
from prt.kinds import registry
from prt.settings import MODE_KIND, MODES, VERTEX_TRANSFERS
from prt.types import PathLike

#: Bump when the layout or meaning of any entry changes. 2: twin layer (face_twin,
#: n_traced_faces) for double-sided surfaces. 3: the transfer kind is stored (``kind``)
#: and its members are the kind's own.
FORMAT_VERSION = 3

#: Versions this prt reads.
READABLE_VERSIONS = (2, 3)

_SCALARS = ("format_version", "prt_version", "convention", "order", "mode", "samples",
            "bounces", "seed", "scene_hash", "n_traced_faces")
_ARRAYS = ("positions", "normals", "faces", "albedo", "object_id", "double_sided",
           "object_names", "face_twin")


@dataclass
class TransferData(Surface):
    """Everything a renderer needs from a precompute: the mesh (the
    :class:`prt.geometry.world.Surface` arrays: positions (V, 3) float64, normals (V, 3)
    float32, faces (F, 3) int32, albedo (V, 3) float32, object_id (V,) int32 into
    ``object_names``, double_sided (F,) bool), its transfer and how it was computed.

    Attributes
    ----------
    coeffs : ndarray, the plain form of the transfer kind ``kind``: (V, C) (``scalar``)
        or (V, C, 3) (``channel``, per linear RGB channel) float32 (float16 on request);
        C = order**2, ordered l*(l+1)+m. Transfer of incident radiance (no albedo):
        L_o = (rho / pi) sum_i T_i L_i.
    object_names : list of str
    order, samples, bounces, seed : int
    mode : str, "unshadowed" | "shadowed" | "interreflected"
    scene_hash : str, sha256 hex of the scene and mesh files
    prt_version, convention : str, as written (default: this prt)
    format_version : int
    twins : prt.geometry.twins.TwinLayer, default: none (every face traced)
    kind : str, the transfer kind (default: the one ``mode`` produces)
    vertex_transfer : str, the vertex definition
        (:attr:`prt.settings.TransferSettings.vertex_transfer`)
    """

    coeffs: Any  # the plain form of ``kind``: an array, or the kind's structured transfer
    object_names: list
    order: int
    mode: str
    samples: int
    bounces: int
    seed: int
    scene_hash: str
    prt_version: str = prt.__version__
    convention: str = prt.CONVENTION
    format_version: int = FORMAT_VERSION
    # None (the default) asks for the default, which __post_init__ puts in (no twins; the
    # mode's kind): after construction neither is None
    twins: TwinLayer = None  # type: ignore[assignment]
    kind: str = None  # type: ignore[assignment]
    vertex_transfer: str = "point"

    @classmethod
    def from_result(cls, mesh: SceneMesh, result: Any, scene_hash: str, coeffs: Any = None) -> TransferData:
        """Bundle a :class:`prt.geometry.world.SceneMesh` and a
        :class:`prt.transfer.compute.TransferResult`.

        ``coeffs`` overrides ``result.coeffs`` (e.g. the same values cast to float16).
        """
        st = result.settings
        twins = getattr(mesh, "twins", None)  # a mesh-like object without one: no twins
        if twins is None:
            twins = TwinLayer.none(np.shape(mesh.faces)[0])
        return cls(
            coeffs=result.coeffs if coeffs is None else coeffs, positions=mesh.positions,
            normals=mesh.normals, faces=mesh.faces, albedo=mesh.albedo,
            object_id=mesh.object_id, double_sided=mesh.double_sided,
            object_names=mesh.names, order=st.order, mode=st.mode, samples=st.samples,
            bounces=result.bounces, seed=st.seed, scene_hash=scene_hash,
            twins=twins, kind=result.kind, vertex_transfer=st.vertex_transfer)

    def __post_init__(self) -> None:
        if not isinstance(getattr(self.coeffs, "kind", None), str):  # a bare array
            self.coeffs = np.asarray(self.coeffs)
            if self.coeffs.dtype not in (np.float32, np.float16):
                self.coeffs = self.coeffs.astype(np.float32)
        self.positions = np.asarray(self.positions, dtype=np.float64)
        self.normals = np.asarray(self.normals, dtype=np.float32)
        self.faces = np.asarray(self.faces, dtype=np.int32)
        self.albedo = np.asarray(self.albedo, dtype=np.float32)
        self.object_id = np.asarray(self.object_id, dtype=np.int32)
        self.double_sided = np.asarray(self.double_sided, dtype=bool)
        self.object_names = [str(n) for n in self.object_names]
        _check(self, "transfer data")


def _finite(a, rows=1 << 16):
    """Whether every value of ``a`` is finite, in blocks of rows (no full-size mask)."""
    return all(np.isfinite(a[i:i + rows]).all() for i in range(0, a.shape[0], rows))


def _check(d, where):
    if d.mode not in MODES:
        raise PrtError(f"{where}: unknown transfer mode {d.mode!r} (one of {', '.join(MODES)})")
    if d.kind is None:
        d.kind = MODE_KIND[d.mode]
    kind = registry.get(d.kind)
    if d.albedo.size and not (np.all(np.isfinite(d.albedo)) and d.albedo.min() >= 0.0
                              and d.albedo.max() <= 1.0):
        raise PrtError(f"{where}: albedo must be finite and in [0, 1] (got values in "
                       f"[{np.nanmin(d.albedo):.3g}, {np.nanmax(d.albedo):.3g}])")
    V = d.positions.shape[0]
    C = int(d.order) ** 2
    want = kind.plain_shape(V, C)
    problems = []
    if d.positions.ndim != 2 or d.positions.shape[1] != 3:
        problems.append(f"positions {d.positions.shape}")
    try:
        bad = None if kind.check(d.coeffs) == (V, C) else ""
    except PrtError as exc:
        if not isinstance(d.coeffs, np.ndarray):  # a structured kind says what is wrong
            raise PrtError(f"{where}: {exc}") from None
        bad = f": {exc}"
    if bad is not None:
        problems.append(f"coeffs {np.shape(d.coeffs)} (expected {want} for order {d.order}, "
                        f"kind {kind.name}{bad})")
    for name in ("normals", "albedo"):
        if getattr(d, name).shape != (V, 3):
            problems.append(f"{name} {getattr(d, name).shape}")
    if d.object_id.shape != (V,):
        problems.append(f"object_id {d.object_id.shape}")
    if d.faces.ndim != 2 or d.faces.shape[1] != 3:
        problems.append(f"faces {d.faces.shape}")
    elif d.faces.size and (d.faces.min() < 0 or d.faces.max() >= V):
        problems.append("face indices out of range")
    n_f = d.faces.shape[0] if d.faces.ndim == 2 else 0
    if d.double_sided.shape != (n_f,):
        problems.append(f"double_sided {d.double_sided.shape}")
    if problems:
        raise PrtError(f"{where}: inconsistent shapes: {'; '.join(problems)}")
    arrays = {"positions": d.positions, "normals": d.normals,
              **{f"coeffs ({k})" if k != "coeffs" else k: a
                 for k, a in kind.to_members(d.coeffs).items()
                 if np.issubdtype(np.asarray(a).dtype, np.floating)}}
    nonfinite = [name for name, a in arrays.items() if not _finite(np.asarray(a))]
    if nonfinite:  # NaN would shade every frame black or NaN with no word of where it came from
        raise PrtError(f"{where}: {' and '.join(nonfinite)} contain NaN or Inf")
    try:
        d.twins = TwinLayer.of(None if d.twins is None else d.twins.face_twin,
                               None if d.twins is None else d.twins.n_traced, n_f)
    except PrtError as exc:
        raise PrtError(f"{where}: inconsistent twin layer: {exc}") from None


def save(path: PathLike, data: TransferData) -> None:
    """Write ``data`` to ``path`` (.npz) atomically and byte-reproducibly."""
    if not isinstance(data, TransferData):
        raise PrtError(f"save needs a TransferData, got {type(data).__name__}")
    members = {
        "format_version": np.int64(FORMAT_VERSION),
        "prt_version": np.str_(data.prt_version),
        "convention": np.str_(data.convention),
        "order": np.int64(data.order),
        "mode": np.str_(data.mode),
        "samples": np.int64(data.samples),
        "bounces": np.int64(data.bounces),
        "seed": np.int64(data.seed),
        "scene_hash": np.str_(data.scene_hash),
        "kind": np.str_(data.kind),
        **registry.get(data.kind).to_members(data.coeffs),
        "positions": data.positions,
        "normals": data.normals,
        "faces": data.faces,
        "albedo": data.albedo,
        "object_id": data.object_id,
        "double_sided": data.double_sided,
        "object_names": np.array(data.object_names, dtype=np.str_).reshape(-1),
        "face_twin": data.twins.face_twin,
        "n_traced_faces": np.int64(data.twins.n_traced),
    }
    if data.vertex_transfer != "point":  # files of the point keep their bytes
        members["vertex_transfer"] = np.str_(data.vertex_transfer)
    with atomic.atomic_path(path) as tmp:
        atomic.save_npz(tmp, members)


def load(path: PathLike, scene_hash: str | None = None) -> TransferData:
    """Read a transfer file.

    Parameters
    ----------
    path : str or Path
    scene_hash : str, optional; when given the file must have been computed from a
        scene with this hash (:attr:`prt.io.scene.Scene.hash`)

    Raises
    ------
    PrtError
        Missing or corrupt file, a format version or convention this prt does not
        read, or a scene hash mismatch (the message says which).
    """
    path = Path(path)
    if not path.is_file():
        raise PrtError(f"transfer file {str(path)!r} not found")
    try:
        # read the zip ourselves: numpy.load guesses the format of a non-zip file and
        # then blames pickles, which says nothing useful about a garbage file
        with zipfile.ZipFile(path) as zf:
            return _read(path, zf, scene_hash)
    except PrtError:
        raise
    except _UNREADABLE as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise PrtError(f"{path}: not a prt transfer file, or truncated or corrupt "
                       f"({type(exc).__name__}: {msg})") from None


#: What reading a foreign, truncated or damaged file can raise: zip structure and CRC
#: errors, deflate errors, .npy header errors, short reads, odd member contents.
_UNREADABLE = (OSError, EOFError, ValueError, TypeError, KeyError, IndexError,
               zipfile.BadZipFile, zipfile.LargeZipFile, zlib.error, NotImplementedError,
               RuntimeError, UnicodeDecodeError, OverflowError)


def _read(path, zf, scene_hash):
    files = {n[:-4] for n in zf.namelist() if n.endswith(".npy")}

    def z(name):
        with zf.open(name + ".npy") as f:
            return np.lib.format.read_array(f, allow_pickle=False)

    if "format_version" not in files:
        raise PrtError(f"{path}: not a prt transfer file (no format_version)")
    version = int(z("format_version"))
    if version not in READABLE_VERSIONS:
        raise PrtError(f"{path}: transfer format version {version}, but this prt "
                       f"reads versions {', '.join(map(str, READABLE_VERSIONS))}: re-run "
                       "prt precompute")
    missing = [k for k in _SCALARS + _ARRAYS if k not in files]
    if version >= 3 and "kind" not in files:
        missing.append("kind")
    if missing:
        raise PrtError(f"{path}: transfer file lacks {', '.join(missing)}")
    mode = str(z("mode"))
    # version 2 stored no kind: it is the one the file's mode produces
    kind_name = str(z("kind")) if version >= 3 else MODE_KIND.get(mode, "scalar")
    kind = registry.get(kind_name) if kind_name in registry.names() else None
    if kind is None:
        raise PrtError(f"{path}: unknown transfer kind {kind_name!r} (this prt knows "
                       f"{', '.join(registry.names())}): written by a newer prt?")
    absent = [m for m in kind.members if m not in files]
    if absent:
        raise PrtError(f"{path}: transfer file lacks {', '.join(absent)} (kind {kind_name})")
    convention = str(z("convention"))
    if convention != prt.CONVENTION:
        raise PrtError(f"{path}: convention {convention!r} differs from this prt's "
                       f"{prt.CONVENTION!r}: re-run prt precompute")
    file_hash = str(z("scene_hash"))
    if scene_hash is not None and file_hash != scene_hash:
        raise PrtError(f"{path}: scene hash {file_hash[:12]}... does not match the "
                       f"scene's {scene_hash[:12]}... (the scene or a mesh changed "
                       "since the precompute): re-run prt precompute")
    vertex_transfer = str(z("vertex_transfer")) if "vertex_transfer" in files else "point"
    if vertex_transfer not in VERTEX_TRANSFERS:
        raise PrtError(f"{path}: unknown vertex_transfer {vertex_transfer!r} (this prt "
                       f"knows {', '.join(VERTEX_TRANSFERS)})")
    try:
        return TransferData(
            coeffs=kind.from_members(z), positions=z("positions"), normals=z("normals"),
            faces=z("faces"), albedo=z("albedo"), object_id=z("object_id"),
            double_sided=z("double_sided"), object_names=list(z("object_names")),
            order=int(z("order")), mode=mode, samples=int(z("samples")),
            bounces=int(z("bounces")), seed=int(z("seed")), scene_hash=file_hash,
            prt_version=str(z("prt_version")), convention=convention,
            format_version=version, kind=kind_name,
            twins=TwinLayer(z("face_twin"), int(z("n_traced_faces"))),
            vertex_transfer=vertex_transfer)
    except PrtError as exc:  # inconsistent contents: say which file
        raise PrtError(f"{path}: corrupt transfer file: {exc}") from None
