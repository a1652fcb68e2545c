"""One frame: shade the vertices, interpolate at the visibility buffer, add the background.

A :class:`Renderer` is built once per camera (it traces the visibility buffer, the only
ray tracing of rendering) and then turns lighting coefficients into images at
interactive rates:

1. lighting (C, 3) radiance coefficients, optionally rotated by R with
   ``prt.sh.rotation_matrix`` (the rotated lighting is L'(w) = L(R^-1 w));
2. per-vertex outgoing radiance with ``prt.shade.shade`` (albedo / pi times T . L') on
   the transfer packed once by ``prt.shade.prepare`` at construction;
3. interpolation, box filter and coverage compositing with ``prt.vbuffer``;
4. the background where samples miss: the environment map seen through the camera
   (``prt.envmap.lookup`` at R^-1 d for view direction d), its band-limited SH
   reconstruction (the same lighting that shades the object, so the two always agree),
   or a flat linear-RGB colour.

Images are (H, W, 3) float32 linear radiance in the environment map's units, row 0 at the
top.
"""

import dataclasses
import time
from dataclasses import dataclass

import numpy as np
from numba import prange

from prt import sh
from prt._jit import pjit
from prt.errors import PrtError
from prt.shade import prepare, shade
from prt.vbuffer import DEFAULT_SPP, VisibilityBuffer

__all__ = ["Renderer", "Background", "fit_order"]


# The two per-frame background products below are small numba kernels rather than numpy
# matmuls: BLAS (OpenBLAS) keeps its worker threads spinning after each call, and they then
# steal the second core from the parallel shading kernel that follows (measured: shading
# 0.3 ms -> 3 ms per frame at 35k vertices).


@pjit
def _sh_background_kernel(Y, L, rows, out):
    """out[rows[p], c] = sum_i Y[p, i] L[i, c]: the SH reconstruction at direction p."""
    N, C = Y.shape
    for p in prange(N):
        r = 0.0
        g = 0.0
        b = 0.0
        for i in range(C):
            y = np.float64(Y[p, i])
            r += y * L[i, 0]
            g += y * L[i, 1]
            b += y * L[i, 2]
        out[rows[p], 0] = r
        out[rows[p], 1] = g
        out[rows[p], 2] = b


@pjit
def _inverse_rotate_kernel(d, R, out):
    """out[p] = R^T d[p] = R^-1 d[p] for a rotation matrix R (3, 3)."""
    for p in prange(d.shape[0]):
        x = d[p, 0]
        y = d[p, 1]
        z = d[p, 2]
        for k in range(3):
            out[p, k] = R[0, k] * x + R[1, k] * y + R[2, k] * z


def fit_order(light, n_coeffs):
    """Lighting (C', 3) truncated or zero-padded to ``n_coeffs`` rows.

    Truncation is exact for shading: the transfer has no coefficients beyond its own
    order, so higher lighting bands contribute nothing to T . L.
    """
    light = np.asarray(light, dtype=np.float64)
    if light.ndim != 2 or light.shape[1] != 3:
        raise PrtError(f"lighting coefficients must have shape (C, 3), got {light.shape}")
    sh.order_of(light.shape[0])  # raises unless C is a square
    if light.shape[0] >= n_coeffs:
        return np.ascontiguousarray(light[:n_coeffs])
    out = np.zeros((n_coeffs, 3))
    out[: light.shape[0]] = light
    return out


@dataclass(frozen=True)
class Background:
    """What the camera sees where it misses the scene.

    Attributes
    ----------
    kind : {"envmap", "sh", "color", "transparent"}
        ``"envmap"``: the map's pixels (bilinear) toward each pixel-centre view
        direction, rotated like the lighting; ``"sh"``: the reconstruction of the frame's
        lighting coefficients (all of their bands) in that direction; ``"color"``: a flat
        colour; ``"transparent"``: black, with the coverage (``vbuffer.alpha``) meant as
        the image's alpha (premultiplied colour, see ``prt.image.to_display``).
    color : (3,) linear RGB for ``"color"``
    envmaps : tuple of prt.envmap.EnvMap for ``"envmap"``; several are blended with the
        frame's cross-fade weights
    """

    kind: str = "color"
    color: tuple = (0.0, 0.0, 0.0)
    envmaps: tuple = ()

    def __post_init__(self):
        if self.kind not in ("envmap", "sh", "color", "transparent"):
            raise PrtError(f"background must be 'envmap', 'sh', 'transparent' or a colour, "
                           f"got {self.kind!r}")
        if self.kind == "transparent":
            object.__setattr__(self, "color", (0.0, 0.0, 0.0))
        c = np.asarray(self.color, dtype=np.float64)
        if c.shape != (3,) or not np.all(np.isfinite(c)):
            raise PrtError(f"background colour must be 3 finite numbers, got {self.color!r}")
        object.__setattr__(self, "color", tuple(float(x) for x in c))
        if self.kind == "envmap" and not self.envmaps:
            raise PrtError("an 'envmap' background needs an environment map (--envmap)")
        object.__setattr__(self, "envmaps", tuple(self.envmaps))

    @classmethod
    def parse(cls, text, envmaps=()):
        """From a command-line value: ``envmap``, ``sh``, ``transparent``, ``black``,
        ``white``, ``grey`` or ``R,G,B`` (linear)."""
        t = str(text).strip().lower()
        if t in ("envmap", "sh", "transparent"):
            return cls(t, envmaps=envmaps)
        named = {"black": (0.0, 0.0, 0.0), "white": (1.0, 1.0, 1.0), "grey": (0.18,) * 3,
                 "gray": (0.18,) * 3}
        if t in named:
            return cls("color", named[t])
        try:
            rgb = tuple(float(x) for x in t.split(","))
        except ValueError:
            rgb = ()
        if len(rgb) != 3:
            raise PrtError(f"--background must be envmap, sh, transparent, black, white, "
                           f"grey or R,G,B (linear), got {text!r}")
        return cls("color", rgb)


class Renderer:
    """Relight a precomputed scene from one camera.

    Parameters
    ----------
    camera : prt.camera.Camera
    positions : (V, 3) float, world-space vertex positions
    faces : (F, 3) int, vertex indices (CCW)
    coeffs : (V, C) or (V, C, 3) float32/float16, transfer (see ``prt.shade``)
    albedo : (V, 3) float, linear RGB
    spp : int, visibility-buffer samples per pixel
    scene : prt.raycast.RayScene, optional, reuse an existing Embree scene (of
        ``faces[:n_traced_faces]``)
    face_twin : (F,) int, optional, the opposite-side face of each face, -1 for a
        single-sided one (default: all -1). See ``prt.scene.SceneMesh``: a camera sample
        on the back of a face with a twin shows the twin (``prt.vbuffer``).
    n_traced_faces : int, optional, faces[:n_traced_faces] are the original faces, the
        only ones put into Embree (twin faces are coincident with them); default F

    Attributes
    ----------
    vbuffer : prt.vbuffer.VisibilityBuffer, traced once here
    transfer : prt.shade.PackedTransfer, the transfer packed once here for every frame
    order : int, SH order of the transfer
    timings : dict, milliseconds of the last :meth:`frame`: ``shade``, ``interpolate``
        (resolve and composite) and ``background``
    """

    def __init__(self, camera, positions, faces, coeffs, albedo, spp=DEFAULT_SPP, scene=None,
                 face_twin=None, n_traced_faces=None):
        from prt.raycast import RayScene
        from prt.transfer import trace_origin

        coeffs = np.asarray(coeffs)
        if coeffs.dtype not in (np.float32, np.float16):
            coeffs = coeffs.astype(np.float32)
        if coeffs.ndim not in (2, 3):
            raise PrtError(f"transfer coefficients must be (V, C) or (V, C, 3), got "
                           f"{coeffs.shape}")
        # Packed once here (the one copy) so every frame streams prt.shade's tiled layout:
        # same results as the plain array, bit for bit, at memory speed.
        self.transfer = prepare(coeffs)
        V = self.transfer.n_vertices
        positions = np.asarray(positions, dtype=np.float64)
        if positions.shape != (V, 3):
            raise PrtError(f"positions must be ({V}, 3) to match the transfer, got "
                           f"{positions.shape}")
        self.faces = np.ascontiguousarray(faces, dtype=np.int32)
        self.albedo = np.ascontiguousarray(np.broadcast_to(
            np.asarray(albedo, dtype=np.float32), (V, 3)))
        self.order = sh.order_of(self.transfer.n_coeffs)
        self.camera = camera
        F = self.faces.shape[0]
        n_traced = F if n_traced_faces is None else int(n_traced_faces)
        if not 1 <= n_traced <= F:
            raise PrtError(f"n_traced_faces must be in [1, {F}], got {n_traced_faces!r}")
        twin = np.full(F, -1, np.int32) if face_twin is None else face_twin
        traced_camera = camera
        if scene is None:
            # far from the world origin, trace about the scene's centre (float32 rays:
            # see prt.transfer.trace_origin); the camera moves with it
            shift = trace_origin(positions)
            if np.any(shift != 0.0):
                positions = positions - shift
                traced_camera = dataclasses.replace(
                    camera, origin=tuple(np.subtract(camera.origin, shift)),
                    target=tuple(np.subtract(camera.target, shift)))
            scene = RayScene(positions, self.faces[:n_traced])
        elif scene.n_faces != n_traced:
            raise PrtError(f"the ray scene has {scene.n_faces} faces but the mesh traces "
                           f"{n_traced} (n_traced_faces): build it from faces[:n_traced]")
        self.scene = scene
        self.vbuffer = VisibilityBuffer.trace(traced_camera, self.scene, spp,
                                              twins=(positions, self.faces, twin))
        self._radiance = np.empty((V, 3), np.float32)
        self._basis = {}  # SH order -> (N, C) float32 basis at the background directions
        # Pixels where the background shows (some sample misses): the only ones whose
        # background is computed, since it is weighted by 1 - alpha.
        self._open = np.flatnonzero(self.vbuffer.alpha.ravel() < 1.0)
        self.timings = {}

    @classmethod
    def from_transfer(cls, data, camera, spp=DEFAULT_SPP, scene=None):
        """From a ``prt.transferfile.TransferData`` (coeffs, positions, faces, albedo, and
        ``face_twin`` / ``n_traced_faces`` when the file has them: older files have no
        twins). ``scene``: an Embree scene of the traced faces to share between
        renderers of the same geometry."""
        return cls(camera, data.positions, data.faces, data.coeffs, data.albedo, spp,
                   scene=scene, face_twin=getattr(data, "face_twin", None),
                   n_traced_faces=getattr(data, "n_traced_faces", None))

    @property
    def shape(self):
        """(H, W) of the frames."""
        return self.vbuffer.shape

    def vertex_radiance(self, light):
        """Per-vertex outgoing radiance (V, 3) float32 for lighting (C', 3) (any order)."""
        return shade(self.transfer, fit_order(light, self.transfer.n_coeffs), self.albedo,
                     out=self._radiance)

    def _sh_basis(self, order):
        if order not in self._basis:
            d = self.vbuffer.directions.reshape(-1, 3)[self._open]
            self._basis[order] = sh.evaluate(d, order).astype(np.float32)
        return self._basis[order]

    def background(self, bg, light, rotation=None, weights=None):
        """Background image (H, W, 3) float32, or a (3,) colour for a flat one.

        Only pixels that some sample misses are computed; fully covered pixels hold 0.

        ``light`` is the frame's (already rotated) lighting for ``"sh"``; ``rotation``
        (the frame's lighting rotation R) and ``weights`` (cross-fade weights, one per
        envmap) apply to ``"envmap"``.
        """
        H, W = self.shape
        if bg.kind in ("color", "transparent"):
            return np.asarray(bg.color, np.float32)
        if bg.kind == "sh":
            light = np.ascontiguousarray(light, dtype=np.float64)
            Y = self._sh_basis(sh.order_of(light.shape[0]))
            out = np.zeros((H * W, 3), np.float32)
            _sh_background_kernel(Y, light, self._open, out)
            return out.reshape(H, W, 3)
        from prt import envmap as em
        from prt.rotation import as_matrix

        d = self.vbuffer.directions.reshape(-1, 3)[self._open]
        if rotation is not None:  # the map is read at R^-1 d
            rd = np.empty_like(d)
            _inverse_rotate_kernel(d, np.ascontiguousarray(as_matrix(rotation)), rd)
            d = rd
        w = np.ones(1) if weights is None else np.asarray(weights, dtype=np.float64)
        if w.shape != (len(bg.envmaps),):
            raise PrtError(f"{len(bg.envmaps)} background envmaps but {w.shape} weights")
        seen = np.zeros((d.shape[0], 3), np.float32)
        for m, wm in zip(bg.envmaps, w, strict=True):
            if wm != 0.0 and d.shape[0]:
                seen += np.float32(wm) * em.lookup(m, d)
        out = np.zeros((H * W, 3), np.float32)
        out[self._open] = seen
        return out.reshape(H, W, 3)

    def frame(self, light, rotation=None, background=None, weights=None, out=None):
        """Render one frame.

        Parameters
        ----------
        light : (C', 3) float, radiance SH coefficients of the (unrotated) lighting, any
            order (the shading uses the transfer's order, the SH background all bands)
        rotation : (4,) unit quaternion (w, x, y, z) or (3, 3) matrix, optional
            Rotate the lighting by R: L'(w) = L(R^-1 w), via the SH rotation matrices.
        background : Background, optional (default black)
        weights : (M,) float, cross-fade weights of ``background.envmaps`` (default 1)
        out : (H, W, 3) float32, optional, reused across frames

        Returns
        -------
        (H, W, 3) float32 linear radiance.
        """
        bg = Background() if background is None else background
        light = np.asarray(light, dtype=np.float64)
        t0 = time.perf_counter()
        if rotation is not None:
            light = sh.rotation_matrix(rotation, sh.order_of(light.shape[0])) @ light
        radiance = self.vertex_radiance(light)
        t1 = time.perf_counter()
        back = self.background(bg, light, rotation, weights)
        t2 = time.perf_counter()
        img = self.vbuffer.resolve(self.faces, radiance, back, out)
        t3 = time.perf_counter()
        self.timings = {"shade": 1e3 * (t1 - t0), "background": 1e3 * (t2 - t1),
                        "interpolate": 1e3 * (t3 - t2)}
        return img
