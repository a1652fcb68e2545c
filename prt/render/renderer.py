"""One frame: shade the vertices, interpolate at the visibility buffer, add the background.

A :class:`Renderer` is built once per camera (it traces the visibility buffer, the only
ray tracing of rendering) and then turns lighting coefficients into images at
interactive rates:

1. lighting (C, 3) radiance coefficients, optionally rotated by R with
   :func:`prt.sh.rotation.rotation_matrix` (the rotated lighting is L'(w) = L(R^-1 w));
2. per-vertex outgoing radiance with :func:`prt.shading.shade.shade` (albedo / pi times
   T . L') on the transfer packed once by :func:`prt.shading.shade.prepare` at
   construction, in the order its kernel streams fastest (``slots=True``: for
   compressed vector transfer the cluster-sorted tiles' slots, the faces renumbered
   and the albedo permuted once here);
3. interpolation, box filter and coverage compositing with :mod:`prt.render.vbuffer`;
4. the background where samples miss (:mod:`prt.render.background`): the environment map
   seen through the camera (at R^-1 d for view direction d), its band-limited SH
   reconstruction (the same lighting that shades the object, so the two always agree),
   or a flat linear-RGB colour.

Images are (H, W, 3) float32 linear radiance in the environment map's units, row 0 at the
top.
"""

from __future__ import annotations

import copy
import dataclasses
import time
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from prt.errors import PrtError
from prt.geometry.camera import Camera
from prt.geometry.raycast import RayScene
from prt.geometry.rays import trace_origin
from prt.geometry.twins import TwinLayer
from prt.io.transferfile import TransferData
from prt.render import background as backgrounds
from prt.render.background import Background
from prt.render.glossy import GlossyPixels
from prt.render.inline import Frame
from prt.render.vbuffer import DEFAULT_SPP, PixelWeights, VisibilityBuffer
from prt.sh.basis import evaluate
from prt.sh.layout import order_of
from prt.sh.rotation import rotation_matrix
from prt.shading.shade import PackedTransfer, prepare, shade

__all__ = ["Renderer", "fit_order"]


def fit_order(light: ArrayLike, n_coeffs: int) -> NDArray[np.float64]:
    """Lighting (C', 3) truncated or zero-padded to ``n_coeffs`` rows.

    Truncation is exact for shading: the transfer has no coefficients beyond its own
    order, so higher lighting bands contribute nothing to T . L.
    """
    light = np.asarray(light, dtype=np.float64)
    if light.ndim != 2 or light.shape[1] != 3:
        raise PrtError(f"lighting coefficients must have shape (C, 3), got {light.shape}")
    order_of(light.shape[0])  # raises unless C is a square
    if light.shape[0] >= n_coeffs:
        return np.ascontiguousarray(light[:n_coeffs])
    out = np.zeros((n_coeffs, 3))
    out[: light.shape[0]] = light
    return out


class Renderer:
    """Relight a precomputed scene from one camera.

    Parameters
    ----------
    camera : prt.geometry.camera.Camera
    positions : (V, 3) float, world-space vertex positions
    faces : (F, 3) int, vertex indices (CCW)
    coeffs : float32/float16 transfer in the plain form of its kind (e.g. (V, C) or
        (V, C, 3), :mod:`prt.kinds`)
    albedo : (V, 3) float, linear RGB
    spp : int, visibility-buffer samples per pixel
    scene : prt.geometry.raycast.RayScene, optional, reuse an existing Embree scene (of
        ``faces[:twins.n_traced]``)
    twins : prt.geometry.twins.TwinLayer, optional, the twin layer of double-sided
        surfaces (default: none, every face traced): a camera sample on the back of a
        face with a twin shows the twin (:mod:`prt.render.vbuffer`)
    kind : str, optional, the transfer kind of ``coeffs`` (:mod:`prt.kinds`; inferred
        from the shape when None)
    normals : (V, 3) float, unit vertex normals; needed by a view-dependent kind, whose
        surfaces are shaded per pixel (:mod:`prt.render.glossy`)

    Attributes
    ----------
    vbuffer : prt.render.vbuffer.VisibilityBuffer, traced once here
    transfer : prt.shading.shade.PackedTransfer, the transfer packed once here for every frame
    order : int, SH order of the transfer
    timings : dict, milliseconds of the last :meth:`frame`: ``shade``, ``interpolate``
        (resolve and composite) and ``background``
    """

    def __init__(self, camera: Camera, positions: ArrayLike, faces: ArrayLike, coeffs: Any, albedo: ArrayLike,
                 spp: int = DEFAULT_SPP, scene: RayScene | None = None, twins: TwinLayer | None = None,
                 kind: str | None = None, normals: ArrayLike | None = None) -> None:
        if not isinstance(coeffs, PackedTransfer) and not isinstance(
                getattr(coeffs, "kind", None), str):  # a bare array
            coeffs = np.asarray(coeffs)
            if coeffs.dtype not in (np.float32, np.float16):
                coeffs = coeffs.astype(np.float32)
        # Packed once here (the one copy) so every frame streams its kind's packed layout:
        # same results as the plain array, bit for bit, at memory speed.
        self.transfer = prepare(coeffs, kind)
        V = self.transfer.n_vertices
        positions = np.asarray(positions, dtype=np.float64)
        if positions.shape != (V, 3):
            raise PrtError(f"positions must be ({V}, 3) to match the transfer, got "
                           f"{positions.shape}")
        positions_world = positions
        self.faces = np.ascontiguousarray(faces, dtype=np.int32)
        self.albedo = np.ascontiguousarray(np.broadcast_to(
            np.asarray(albedo, dtype=np.float32), (V, 3)))
        self.order = order_of(self.transfer.n_coeffs)
        self.camera = camera
        F = self.faces.shape[0]
        twins = TwinLayer.none(F) if twins is None else twins
        if twins.n_faces != F:
            raise PrtError(f"the twin layer has {twins.n_faces} faces, the mesh {F}")
        n_traced = twins.n_traced
        shift = np.zeros(3)
        if scene is None:
            # far from the world origin, trace about the scene's centre (float32 rays:
            # see prt.geometry.rays.trace_origin); the camera moves with it
            shift = trace_origin(positions)
            positions = positions - shift
            scene = RayScene(positions, self.faces[:n_traced])
        elif scene.n_faces != n_traced:
            raise PrtError(f"the ray scene has {scene.n_faces} faces but the mesh traces "
                           f"{n_traced} (twins.n_traced): build it from faces[:n_traced]")
        self.scene = scene
        self.spp = spp
        self._shift = shift
        self._mesh = (positions, self.faces, twins)
        self._positions_world = positions_world
        self._radiance = np.empty((V, 3), np.float32)
        # A kind with an order of its own (compressed vector transfer: cluster-sorted
        # tiles) is shaded in it every frame, its faces renumbered and its albedo
        # permuted once here, so that its kernel streams albedo and radiance in order
        # instead of scattering them (prt.shading.shade.shade, slots=True).
        P = self.transfer
        self._frame_faces, self._frame_albedo = self.faces, self.albedo
        self._frame_radiance = self._radiance
        if P.slot_of is not None and not P.kind.per_pixel:
            self._frame_faces = np.ascontiguousarray(P.slot_of[self.faces])
            self._frame_albedo = np.zeros((P.n_slots, 3), np.float32)
            self._frame_albedo[P.slot_of] = self.albedo
            self._frame_radiance = np.empty((P.n_slots, 3), np.float32)
        self._normals = None
        self._transferred: np.ndarray | None = None  # per-pixel kinds: this frame's transferred radiance
        if self.transfer.kind.per_pixel:
            if normals is None or np.shape(normals) != (V, 3):
                raise PrtError(f"a {self.transfer.kind.name} transfer is shaded per pixel: "
                               f"give the ({V}, 3) vertex normals")
            self._normals = np.asarray(normals, dtype=np.float64)
        self._trace(camera)

    def _trace(self, camera):
        """Trace the visibility buffer of ``camera`` and what depends on it."""
        self.camera = camera
        traced = camera
        if np.any(self._shift != 0.0):
            traced = dataclasses.replace(
                camera, origin=tuple(np.subtract(camera.origin, self._shift)),
                target=tuple(np.subtract(camera.target, self._shift)))
        self.vbuffer = VisibilityBuffer.trace(traced, self.scene, self.spp, mesh=self._mesh)
        self._weights = PixelWeights(self.vbuffer, self._frame_faces)  # fixed per camera
        # a view-dependent kind reads each vertex's direction toward the eye; fixed per
        # camera, like the visibility buffer
        self._view = None
        self._pixels: GlossyPixels | None = None
        if self.transfer.kind.view_dependent:
            eye = np.asarray(camera.origin, dtype=np.float64) - self._positions_world
            norm = np.linalg.norm(eye, axis=1, keepdims=True)
            back = -np.asarray(camera.basis()[0], dtype=np.float64)  # a vertex at the eye
            self._view = np.where(norm > 0.0, eye / np.where(norm > 0.0, norm, 1.0), back)
        if self._normals is not None:
            _, dirs = camera.rays(self.vbuffer.spp)
            self._pixels = GlossyPixels(self.vbuffer, dirs, self.faces, self._normals,
                                        self.albedo, self.transfer.data, self.order)
        # SH order -> (N, C) float32 basis at the background directions
        self._basis: dict[int, np.ndarray] = {}
        # Pixels where the background shows (some sample misses): the only ones whose
        # background is computed, since it is weighted by 1 - alpha.
        self._open = np.flatnonzero(self.vbuffer.alpha.ravel() < 1.0)
        self.timings = {}

    def for_camera(self, camera: Camera) -> Renderer:
        """A renderer of the same transfer and ray scene seen by ``camera`` (e.g. a band
        of rows, :meth:`prt.geometry.camera.Camera.band`): it shares the packed transfer
        and the Embree scene and traces only its own visibility buffer."""
        other = copy.copy(self)
        other._radiance = np.empty_like(self._radiance)
        other._frame_radiance = (other._radiance if self._frame_radiance is self._radiance
                                 else np.empty_like(self._frame_radiance))
        other._trace(camera)
        return other

    @classmethod
    def from_transfer(cls, data: TransferData, camera: Camera, spp: int = DEFAULT_SPP,
                      scene: RayScene | None = None) -> Renderer:
        """From a :class:`prt.io.transferfile.TransferData` (coeffs, positions, faces,
        albedo, twins). ``scene``: an Embree scene of the traced faces to share between
        renderers of the same geometry."""
        return cls(camera, data.positions, data.faces, data.coeffs, data.albedo, spp,
                   scene=scene, twins=data.twins, kind=data.kind,
                   normals=getattr(data, "normals", None))

    @property
    def shape(self) -> tuple[int, int]:
        """(H, W) of the frames."""
        return self.vbuffer.shape

    def vertex_radiance(self, light: ArrayLike) -> NDArray[np.float32]:
        """Per-vertex outgoing radiance (V, 3) float32 for lighting (C', 3) (any order),
        toward the camera position (view-dependent kinds)."""
        return shade(self.transfer, fit_order(light, self.transfer.n_coeffs), self.albedo,
                     out=self._radiance, view=self._view)

    def _surface_radiance(self, light):
        """What the visibility buffer interpolates: every vertex's radiance, or for a
        view-dependent kind the diffuse vertices' (glossy ones 0, shaded per pixel)."""
        light = fit_order(light, self.transfer.n_coeffs)
        if self._pixels is None:
            return shade(self.transfer, light, self._frame_albedo, out=self._frame_radiance,
                         view=self._view, slots=True)
        tk = self.transfer.kind
        if tk.shade_diffuse(self.transfer.data, self.transfer.n_vertices, light,
                            self.albedo, self._radiance):
            raise PrtError("shading produced NaN/Inf: the transfer or albedo contains NaN "
                           "or Inf (corrupt transfer file?)")
        self._transferred = tk.transferred(self.transfer.data, light, self._transferred)
        return self._radiance

    @staticmethod
    def rotated(light: ArrayLike, rotation: ArrayLike | None = None) -> NDArray[np.float64]:
        """Lighting (C', 3) rotated by R (a unit quaternion (w, x, y, z) or a 3x3 matrix):
        L'(w) = L(R^-1 w), via the SH rotation matrices; float64."""
        light = np.asarray(light, dtype=np.float64)
        if rotation is None:
            return light
        return rotation_matrix(rotation, order_of(light.shape[0])) @ light

    def _sh_basis(self, order):
        if order not in self._basis:
            d = self.vbuffer.directions.reshape(-1, 3)[self._open]
            self._basis[order] = evaluate(d, order).astype(np.float32)
        return self._basis[order]

    def background(self, bg: Background, light: np.ndarray, rotation: ArrayLike | None = None,
                   weights: ArrayLike | None = None) -> np.ndarray:
        """Background image (H, W, 3) float32, or a (3,) colour for a flat one.

        Only pixels that some sample misses are computed; fully covered pixels hold 0.

        ``light`` is the frame's (already rotated) lighting for ``"sh"``; ``rotation``
        (the frame's lighting rotation R) and ``weights`` (cross-fade weights, one per
        envmap) apply to ``"envmap"``.
        """
        H, W = self.shape
        if bg.kind in ("color", "transparent"):
            return np.asarray(bg.color, np.float32)
        d = self.vbuffer.directions.reshape(-1, 3)[self._open]
        basis = self._sh_basis(order_of(np.shape(light)[0])) if bg.kind == "sh" else None
        out = np.zeros((H * W, 3), np.float32)
        out[self._open] = backgrounds.radiance(bg, d, light, rotation, weights, basis)
        return out.reshape(H, W, 3)

    def frame(self, light: ArrayLike, rotation: ArrayLike | None = None, background: Background | None = None,
              weights: ArrayLike | None = None, out: np.ndarray | None = None) -> NDArray[np.float32]:
        """Render one frame.

        Parameters
        ----------
        light : (C', 3) float, radiance SH coefficients of the (unrotated) lighting, any
            order (the shading uses the transfer's order, the SH background all bands)
        rotation : (4,) unit quaternion (w, x, y, z) or (3, 3) matrix, optional
            Rotate the lighting by R: L'(w) = L(R^-1 w), via the SH rotation matrices.
        background : prt.render.background.Background, optional (default black)
        weights : (M,) float, cross-fade weights of ``background.envmaps`` (default 1)
        out : (H, W, 3) float32, optional, reused across frames (and returned)

        Returns
        -------
        (H, W, 3) float32 linear radiance: ``out``, or a new
        :class:`prt.render.inline.Frame` (an ndarray that Jupyter displays inline).
        """
        bg = backgrounds.Background() if background is None else background
        t0 = time.perf_counter()
        light = self.rotated(light, rotation)
        radiance = self._surface_radiance(light)
        t1 = time.perf_counter()
        back = self.background(bg, light, rotation, weights)
        t2 = time.perf_counter()
        if out is None:
            out = np.empty(self.shape + (3,), np.float32).view(Frame)
        img = self._weights.apply(radiance, back, out)
        if self._pixels is not None:
            assert self._transferred is not None  # per-pixel kinds: set by _surface_radiance
            self._pixels.add(self._transferred, img)
        t3 = time.perf_counter()
        self.timings = {"shade": 1e3 * (t1 - t0), "background": 1e3 * (t2 - t1),
                        "interpolate": 1e3 * (t3 - t2)}
        return img
