"""Banded rendering (issue 14, item 1): a frame traced and resolved in bands of rows is
the untiled frame bit for bit, whatever the band height, spp (stratified or jittered),
background and lighting rotation; the memory estimates bound what a render needs."""

import numpy as np
import pytest
import trimesh

from prt.geometry.camera import Camera
from prt.io import transferfile
from prt.lighting import envmap
from prt.render import tiles
from prt.render.background import Background
from prt.render.renderer import Renderer
from prt.transfer.compute import compute

CAM = Camera(origin=(0.3, 1.2, 3.0), target=(0.0, 0.5, 0.0), vfov=50.0, width=53, height=41)


@pytest.fixture(scope="module")
def data():
    """A shadowed ball over a ground square, as a transfer file holds it."""
    from prt.geometry import world
    from prt.io import scene as scenemod

    class Obj:  # one object the way prt.io.scene describes it
        name, albedo, double_sided, crease_angle = "ball", np.array([0.7, 0.5, 0.3]), False, 60.0
        matrix = np.eye(4)

    import tempfile
    from pathlib import Path

    d = Path(tempfile.mkdtemp())
    trimesh.creation.icosphere(2, radius=0.5).apply_translation([0, 0.5, 0]).export(d / "b.ply")
    Obj.mesh = d / "b.ply"
    ground = scenemod.Ground(center=(0.0, 0.0, 0.0), size=(3.0, 3.0), resolution=6,
                             albedo=np.array([0.5, 0.5, 0.5]), double_sided=False)
    mesh = world.build([Obj], ground)
    from prt.settings import TransferSettings

    res = compute(mesh, TransferSettings(order=3, mode="shadowed", samples=64, seed=1))
    return transferfile.TransferData.from_result(mesh, res, "0" * 64)


@pytest.fixture(scope="module")
def env():
    h, w = 16, 32
    y, x = np.mgrid[0:h, 0:w]
    px = np.stack([1 + x / w, 0.5 + y / h, 0.2 + 0 * x], axis=-1).astype(np.float32)
    return envmap.from_array(px, "latlong")


@pytest.mark.parametrize("spp,rows", [(1, 16), (4, 1), (3, 7)])  # 3: jittered samples
def test_bands_give_the_untiled_frame_bit_for_bit(data, env, spp, rows):
    light = envmap.project(env, 3)
    q = np.array([0.9, 0.1, 0.4, 0.0]) / np.linalg.norm([0.9, 0.1, 0.4, 0.0])
    whole = Renderer.from_transfer(data, CAM, spp=spp)
    for kind in ("envmap", "sh", "transparent", "color"):
        bg = Background(kind, (0.2, 0.3, 0.4)) if kind == "color" else Background(
            kind, envmaps=(env,))
        ref = whole.frame(light, rotation=q, background=bg)
        img, alpha, last = tiles.render(data, CAM, light, spp=spp, rotation=q,
                                        background=bg, rows=rows, alpha=True)
        assert img.tobytes() == ref.tobytes(), kind
        assert alpha.tobytes() == whole.vbuffer.alpha.tobytes()
        assert 0 < np.count_nonzero(alpha) < alpha.size  # object and background both show
        assert last.camera.height == (41 - 1) % rows + 1 and set(last.timings) == {
            "shade", "background", "interpolate"}


def test_a_one_row_frame_shows_its_background_not_pixel_0(data, env):
    # the resolve kernel took a (1, W, 3) background for a flat colour (pixel (0, 0)
    # repeated): every band of one row, and every 1-row image, had a wrong background
    cam = CAM.resized(53, 1)
    r = Renderer.from_transfer(data, cam, spp=1)
    bg = Background("envmap", envmaps=(env,))
    img = r.frame(np.zeros((9, 3)), background=bg)
    back = r.background(bg, np.zeros((9, 3)))
    np.testing.assert_array_equal(img[0], back[0] * (1 - r.vbuffer.alpha[0])[:, None])
    assert np.ptp(img[0, :, 0]) > 0.5


def test_the_band_height_keeps_a_band_under_its_budget():
    assert tiles.band_rows(16384, 4) == (256 << 20) // (16384 * (4 * 110 + 300))
    assert tiles.band_rows(16384, 256, budget=1) == 1


def test_a_16k_render_fits_this_machine_but_would_not_untiled():
    # the estimate of the banded path: the float32 image, its 8-bit copies, one band
    need = tiles.render_bytes(16384, 16384, 4, 723, 9, "scalar")
    pixels = 16384 ** 2
    assert 23 * pixels < need < 24 * pixels + (300 << 20)  # ~6.2 GB
    # a relight keeps the whole buffer: ~200 GB at this size, refused on any machine here
    assert tiles.relight_bytes(16384, 16384, 4, 723, 9, "scalar") > 700 * pixels
