"""Large frames in bands of rows, and the memory a render or a relight needs.

Tracing the visibility buffer of a frame costs about 100 bytes per camera sample at its
peak (float64 rays, hits, their side-classified copies), ~440 bytes per pixel at 4 spp:
a 16384 x 16384 frame would need ~120 GB at once. :func:`render` traces and resolves the
frame one band of rows at a time (:meth:`prt.geometry.camera.Camera.band`, sharing the
packed transfer and the Embree scene: :meth:`prt.render.renderer.Renderer.for_camera`),
so only the image itself (12 bytes per pixel, float32 RGB) and one band's buffers are
held. Every pixel is computed exactly as the untiled path computes it (the same rays,
jittered positions included, and the same per-pixel kernels), so the image is the same
bit for bit.

A relight keeps its visibility buffer for every frame, so it cannot be banded; its
estimate counts the whole buffer (:func:`relight_bytes`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from prt import memory
from prt.geometry.camera import Camera
from prt.io.transferfile import TransferData
from prt.kinds import registry
from prt.render.background import Background
from prt.render.renderer import Renderer

#: Bytes a band may use while it is traced: 256 MiB keeps the per-band overhead (one
#: Python round trip, one shading pass over the vertices) below 1% of a band's tracing.
BAND_BYTES = 256 << 20

#: Peak bytes per camera sample while a buffer is traced (float64 origins, directions
#: and their intermediates, hits, the classified copies), and per pixel (the centre
#: directions, the coverage, the background of the open pixels).
BYTES_PER_SAMPLE = 110
BYTES_PER_PIXEL = 300
#: Bytes a renderer keeps per camera sample and per pixel for its interpolation weights
#: (:class:`prt.render.vbuffer.PixelWeights`): 12 bytes a (pixel, vertex) pair, at most
#: three pairs a sample (each sample on a triangle of its own; the bunny at 2 and 4 spp
#: measured 3.4-3.6 pairs a covered pixel), and the pixel's offset and missed fraction.
WEIGHT_BYTES_PER_SAMPLE = 36
WEIGHT_BYTES_PER_PIXEL = 12


def band_rows(width: int, spp: int, budget: int = BAND_BYTES, sample_bytes: int = 0) -> int:
    """Rows per band so that a band's buffers stay under ``budget`` bytes (at least 1);
    ``sample_bytes``: what the transfer kind keeps per sample besides
    (:meth:`prt.kinds.base.TransferKind.sample_bytes`)."""
    per_row = width * (spp * (BYTES_PER_SAMPLE + sample_bytes) + BYTES_PER_PIXEL)
    return max(1, int(budget // per_row))


def _transfer_bytes(n_vertices, n_coeffs, kind):
    # the transfer as loaded and packed once, the per-vertex radiance and mesh
    return 2 * n_vertices * registry.get(kind).bytes_per_vertex(n_coeffs) + 64 * n_vertices


def _output_bytes(pixels, suffix, transparent):
    """Bytes of writing a (H, W, 3) float32 image of ``pixels`` pixels as ``suffix``."""
    if suffix == ".exr":
        return pixels * 12  # the channel planes handed to OpenEXR
    if suffix == ".hdr":
        return pixels * (24 + 8 + 4 + 8)  # float64 copy, exponents, RGBE bytes, RLE buffer
    # finite check, 8-bit pixels, Pillow's copy; straight colour for an alpha channel
    return pixels * (3 + 4 + 4) + (pixels * 36 if transparent else 0)


def render_bytes(width: int, height: int, spp: int, n_vertices: int, n_coeffs: int, kind: str,
                 suffix: str = ".png", transparent: bool = False) -> int:
    """Estimated peak bytes of :func:`render` plus writing the image."""
    pixels = width * height
    extra = registry.get(kind).sample_bytes(n_coeffs)
    rows = min(height, band_rows(width, spp, sample_bytes=extra))
    band = rows * width * (spp * (BYTES_PER_SAMPLE + extra) + BYTES_PER_PIXEL)
    image = pixels * (12 + (4 if transparent else 0))
    return (image + band + _transfer_bytes(n_vertices, n_coeffs, kind)
            + _output_bytes(pixels, suffix, transparent))


def relight_bytes(width: int, height: int, spp: int, n_vertices: int, n_coeffs: int, kind: str) -> int:
    """Estimated peak bytes of a relighting animation: the whole visibility buffer (kept
    for every frame: 12 bytes per sample, the directions and coverage) and its
    interpolation weights, tracing it, and one frame and its 8-bit copies."""
    pixels = width * height
    extra = registry.get(kind).sample_bytes(n_coeffs)
    return (pixels * (spp * (BYTES_PER_SAMPLE + 12 + WEIGHT_BYTES_PER_SAMPLE + extra)
                      + BYTES_PER_PIXEL + WEIGHT_BYTES_PER_PIXEL + 12 + 11)
            + _transfer_bytes(n_vertices, n_coeffs, kind))


def check(what: str, need: int) -> None:
    """Refuse a render or relight that does not fit (:func:`prt.memory.require`)."""
    memory.require(what, need, "reduce --size or --spp")


def render(data: TransferData, camera: Camera, light: ArrayLike, spp: int = 4,
           rotation: ArrayLike | None = None, background: Background | None = None, rows: int | None = None,
           alpha: bool = False) -> tuple[NDArray[np.float32], NDArray[np.float32] | None, Renderer]:
    """One frame of ``camera``, traced and resolved in bands of rows.

    Parameters
    ----------
    data : prt.io.transferfile.TransferData, the precomputed scene
    camera : prt.geometry.camera.Camera, the whole frame
    spp : int, visibility samples per pixel
    light, rotation, background : as for :meth:`prt.render.renderer.Renderer.frame`
    rows : int, optional, rows per band (default :func:`band_rows`)
    alpha : bool, also return the (H, W) float32 coverage

    Returns
    -------
    image (H, W, 3) float32 linear radiance, coverage (H, W) float32 or None, and the
    renderer of the last band (its ``timings`` summed over the bands).
    """
    H, W = camera.height, camera.width
    extra = registry.get(data.kind).sample_bytes(data.order ** 2)
    rows = band_rows(W, spp, sample_bytes=extra) if rows is None else max(1, int(rows))
    img = np.empty((H, W, 3), np.float32)
    cover = np.empty((H, W), np.float32) if alpha else None
    renderer: Renderer | None = None
    timings: dict[str, float] = {}
    for lo in range(0, H, rows):
        band = camera.band(lo, min(H, lo + rows))
        renderer = (Renderer.from_transfer(data, band, spp=spp) if renderer is None
                    else renderer.for_camera(band))
        renderer.frame(light, rotation=rotation, background=background,
                       out=img[lo:lo + band.height])
        if cover is not None:
            cover[lo:lo + band.height] = renderer.vbuffer.alpha
        for k, ms in renderer.timings.items():
            timings[k] = timings.get(k, 0.0) + ms
    assert renderer is not None  # H >= 1: at least one band
    renderer.timings = timings
    return img, cover, renderer
