"""The versioned, self-describing transfer file (``.npz``) that ``prt precompute`` writes.

Contents (docs/ARCHITECTURE.md, "Transfer file"): ``format_version``, ``prt_version``,
``convention`` (:data:`prt.CONVENTION`), ``coeffs`` ((V, C) or (V, C, 3) float32 or
float16), ``positions`` (V, 3) float64, ``normals`` (V, 3) float32, ``faces`` (F, 3) int32,
``albedo`` (V, 3) float32, ``object_id`` (V,) int32, ``order``, ``mode``, ``samples``,
``bounces``, ``seed``, ``scene_hash``; also ``double_sided`` (F,) bool,
``object_names`` (K,) str, ``face_twin`` (F,) int32 and ``n_traced_faces`` (the twin
layer of double-sided surfaces, :class:`prt.scene.SceneMesh`). Every entry is a plain
``.npy`` member (no pickles), readable by ``numpy.load``.

The file is written atomically and byte-reproducibly (members in a fixed order, fixed
zip timestamps), so the same inputs give the same bytes. :func:`load` refuses a file
whose format version, convention or scene hash differs from what the caller expects,
saying which; any other unreadable, truncated or corrupt file is a one-line
:class:`PrtError` naming the file.
"""

import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import prt
from prt import atomic
from prt.errors import PrtError

#: Bump when the layout or meaning of any entry changes. 2: twin layer (face_twin,
#: n_traced_faces) for double-sided surfaces.
FORMAT_VERSION = 2

_SCALARS = ("format_version", "prt_version", "convention", "order", "mode", "samples",
            "bounces", "seed", "scene_hash", "n_traced_faces")
_ARRAYS = ("coeffs", "positions", "normals", "faces", "albedo", "object_id",
           "double_sided", "object_names", "face_twin")
_ZIP_TIME = (1980, 1, 1, 0, 0, 0)  # the zip epoch: no wall-clock time in the bytes


@dataclass
class TransferData:
    """Everything a renderer needs from a precompute.

    Attributes
    ----------
    coeffs : (V, C) or (V, C, 3) float32 (float16 on request); C = order**2, ordered
        l*(l+1)+m; per linear RGB channel when interreflected. Transfer of incident
        radiance (no albedo): L_o = (rho / pi) sum_i T_i L_i.
    positions : (V, 3) float64, world units
    normals : (V, 3) float32, unit
    faces : (F, 3) int32
    albedo : (V, 3) float32, linear RGB
    object_id : (V,) int32, index into ``object_names``
    double_sided : (F,) bool
    object_names : list of str
    face_twin : (F,) int32, the face on the other side (-1: single-sided); default: none
    n_traced_faces : int, faces[:n_traced_faces] are traced, the rest are twins;
        default: all faces. A hit on the back of traced face f with face_twin[f] >= 0
        shades with face face_twin[f], barycentric weights (1-u-v, u, v) on (a, b, c)
        becoming (1-u-v, v, u) on its vertices (a', c', b').
    order, samples, bounces, seed : int
    mode : str, "unshadowed" | "shadowed" | "interreflected"
    scene_hash : str, sha256 hex of the scene and mesh files
    prt_version, convention : str, as written (default: this prt)
    format_version : int
    """

    coeffs: np.ndarray
    positions: np.ndarray
    normals: np.ndarray
    faces: np.ndarray
    albedo: np.ndarray
    object_id: np.ndarray
    double_sided: np.ndarray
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
    face_twin: np.ndarray | None = None
    n_traced_faces: int | None = None

    @classmethod
    def from_result(cls, mesh, result, scene_hash, coeffs=None):
        """Bundle a ``prt.scene.SceneMesh`` and a ``prt.transfer.TransferResult``.

        ``coeffs`` overrides ``result.coeffs`` (e.g. the same values cast to float16).
        """
        return cls(
            coeffs=result.coeffs if coeffs is None else coeffs, positions=mesh.positions,
            normals=mesh.normals, faces=mesh.faces, albedo=mesh.albedo,
            object_id=mesh.object_id, double_sided=mesh.double_sided,
            object_names=mesh.names, order=result.order, mode=result.mode,
            samples=result.samples, bounces=result.bounces, seed=result.seed,
            scene_hash=scene_hash, face_twin=getattr(mesh, "face_twin", None),
            n_traced_faces=getattr(mesh, "n_traced_faces", None))

    def __post_init__(self):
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
        F = self.faces.shape[0] if self.faces.ndim == 2 else 0
        if self.face_twin is None:
            self.face_twin = np.full(F, -1, dtype=np.int32)
        self.face_twin = np.asarray(self.face_twin, dtype=np.int32)
        self.n_traced_faces = F if self.n_traced_faces is None else int(self.n_traced_faces)
        _check(self, "transfer data")


def _check(d, where):
    from prt.transfer import MODES

    if d.mode not in MODES:
        raise PrtError(f"{where}: unknown transfer mode {d.mode!r} (one of {', '.join(MODES)})")
    if d.albedo.size and not (np.all(np.isfinite(d.albedo)) and d.albedo.min() >= 0.0
                              and d.albedo.max() <= 1.0):
        raise PrtError(f"{where}: albedo must be finite and in [0, 1] (got values in "
                       f"[{np.nanmin(d.albedo):.3g}, {np.nanmax(d.albedo):.3g}])")
    V = d.positions.shape[0]
    C = int(d.order) ** 2
    want = (V, C) if d.mode != "interreflected" else (V, C, 3)
    problems = []
    if d.positions.ndim != 2 or d.positions.shape[1] != 3:
        problems.append(f"positions {d.positions.shape}")
    if d.coeffs.shape != want:
        problems.append(f"coeffs {d.coeffs.shape} (expected {want} for order {d.order}, "
                        f"mode {d.mode})")
    for name in ("normals", "albedo"):
        if getattr(d, name).shape != (V, 3):
            problems.append(f"{name} {getattr(d, name).shape}")
    if d.object_id.shape != (V,):
        problems.append(f"object_id {d.object_id.shape}")
    if d.faces.ndim != 2 or d.faces.shape[1] != 3:
        problems.append(f"faces {d.faces.shape}")
    elif d.faces.size and (d.faces.min() < 0 or d.faces.max() >= V):
        problems.append("face indices out of range")
    n_f = d.faces.shape[0]
    if d.double_sided.shape != (n_f,):
        problems.append(f"double_sided {d.double_sided.shape}")
    tw = d.face_twin
    if tw.shape != (n_f,):
        problems.append(f"face_twin {tw.shape}")
    elif not 0 <= d.n_traced_faces <= n_f:
        problems.append(f"n_traced_faces {d.n_traced_faces} of {n_f} faces")
    elif n_f:
        has = np.flatnonzero(tw >= 0)
        if (tw.min() < -1 or tw.max() >= n_f or np.any(tw[tw[has]] != has)
                or np.any(tw[has] == has) or np.any(tw[d.n_traced_faces:] < 0)
                or np.any(tw[d.n_traced_faces:] >= d.n_traced_faces)
                or np.any((tw[:d.n_traced_faces] >= 0)
                          & (tw[:d.n_traced_faces] < d.n_traced_faces))):
            problems.append("face_twin does not pair traced faces with twins both ways")
    if problems:
        raise PrtError(f"{where}: inconsistent shapes: {'; '.join(problems)}")


def save(path, data: TransferData) -> None:
    """Write ``data`` to ``path`` (.npz) atomically and byte-reproducibly."""
    if not isinstance(data, TransferData):
        raise PrtError(f"save needs a TransferData, got {type(data).__name__}")
    members = {
        "format_version": np.int64(data.format_version),
        "prt_version": np.str_(data.prt_version),
        "convention": np.str_(data.convention),
        "order": np.int64(data.order),
        "mode": np.str_(data.mode),
        "samples": np.int64(data.samples),
        "bounces": np.int64(data.bounces),
        "seed": np.int64(data.seed),
        "scene_hash": np.str_(data.scene_hash),
        "coeffs": data.coeffs,
        "positions": data.positions,
        "normals": data.normals,
        "faces": data.faces,
        "albedo": data.albedo,
        "object_id": data.object_id,
        "double_sided": data.double_sided,
        "object_names": np.array(data.object_names, dtype=np.str_).reshape(-1),
        "face_twin": data.face_twin,
        "n_traced_faces": np.int64(data.n_traced_faces),
    }
    with atomic.atomic_path(path) as tmp:
        with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_STORED) as zf:
            for name, arr in members.items():
                info = zipfile.ZipInfo(name + ".npy", date_time=_ZIP_TIME)
                info.compress_type = zipfile.ZIP_STORED
                info.external_attr = 0o644 << 16
                with zf.open(info, "w", force_zip64=True) as f:
                    np.lib.format.write_array(f, np.asarray(arr), allow_pickle=False)


def load(path, scene_hash=None) -> TransferData:
    """Read a transfer file.

    Parameters
    ----------
    path : str or Path
    scene_hash : str, optional; when given the file must have been computed from a
        scene with this hash (:attr:`prt.scene.Scene.hash`)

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
    if version != FORMAT_VERSION:
        raise PrtError(f"{path}: transfer format version {version}, but this prt "
                       f"reads version {FORMAT_VERSION}: re-run prt precompute")
    missing = [k for k in _SCALARS + _ARRAYS if k not in files]
    if missing:
        raise PrtError(f"{path}: transfer file lacks {', '.join(missing)}")
    convention = str(z("convention"))
    if convention != prt.CONVENTION:
        raise PrtError(f"{path}: convention {convention!r} differs from this prt's "
                       f"{prt.CONVENTION!r}: re-run prt precompute")
    file_hash = str(z("scene_hash"))
    if scene_hash is not None and file_hash != scene_hash:
        raise PrtError(f"{path}: scene hash {file_hash[:12]}... does not match the "
                       f"scene's {scene_hash[:12]}... (the scene or a mesh changed "
                       "since the precompute): re-run prt precompute")
    try:
        return TransferData(
            coeffs=z("coeffs"), positions=z("positions"), normals=z("normals"),
            faces=z("faces"), albedo=z("albedo"), object_id=z("object_id"),
            double_sided=z("double_sided"), object_names=list(z("object_names")),
            order=int(z("order")), mode=str(z("mode")), samples=int(z("samples")),
            bounces=int(z("bounces")), seed=int(z("seed")), scene_hash=file_hash,
            prt_version=str(z("prt_version")), convention=convention,
            format_version=version, face_twin=z("face_twin"),
            n_traced_faces=int(z("n_traced_faces")))
    except PrtError as exc:  # inconsistent contents: say which file
        raise PrtError(f"{path}: corrupt transfer file: {exc}") from None
