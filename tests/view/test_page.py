"""The ``prt view`` page in headless Chromium (WebGL2 on SwiftShader) against ``prt render``.

The page shades per vertex and lets the GPU interpolate across each face, perspective
correct, with one sample at each pixel centre: ``prt render --spp 1`` does the same
(barycentric interpolation of vertex radiance at the pixel centre). What is left is
float32 GPU arithmetic against prt's float64, one 8-bit rounding, and pixels on a
silhouette whose centre sits within rounding of an edge (covered in one and not the
other): those are excluded by comparing interior pixels only (same coverage in their
3 x 3 neighbourhood).
"""

import http.server
import threading

import numpy as np
import pytest
from PIL import Image
from support.browser import Served, canvas, open_page, relative_rmse
from support.browser import interior as browser_interior

from prt.cli import build_parser, main
from prt.cli import view as cliview
from prt.geometry import rotation
from prt.sh import rotation_matrix
from prt.view import server

#: Largest relative RMSE (of 8-bit display values, interior pixels) the issue allows.
TOLERANCE = 0.01


def render(scene, tmp_path, *extra, transfer="t.npz"):
    """``prt render`` (its default 4 samples per pixel, as the page's default) of the test
    scene: (H, W, 3) uint8 and the interior mask."""
    out = tmp_path / "ref.png"
    assert main(["render", str(scene / "scene.toml"), "-t", str(scene / transfer), "-q",
                 "-o", str(out), *extra]) == 0
    return np.asarray(Image.open(out).convert("RGB")), interior(scene, transfer)


def interior(scene, transfer, toml="scene.toml"):
    """Pixels whose 3 x 3 neighbourhood sees one object (support.browser.interior)."""
    return browser_interior(scene / toml, scene / transfer)


@pytest.fixture(scope="module")
def files(scene):
    args = build_parser().parse_args([
        "view", str(scene / "scene.toml"), "-t", str(scene / "t.npz"), "-t",
        str(scene / "u.npz"), "-t", str(scene / "i.npz"), "--envmap", str(scene / "sky.exr"),
        str(scene / "sky2.exr"), str(scene / "probe.exr")])
    return server.page_files(cliview.page_data(args).all_files())


def frames(browser, files, *rotations):
    """Serve ``files``, open the page and capture its canvas as it opens and then at
    each light rotation (unit quaternions, in turn): (the images, the page's errors)."""
    served = Served(files)
    try:
        pg, errors = open_page(browser, served.url)
        images = [canvas(pg)]
        for q in rotations:
            pg.evaluate(f"window.prt.setLightRotation({list(map(float, q))})")
            images.append(canvas(pg))
        pg.close()
    finally:
        served.close()
    return images, errors


@pytest.fixture(scope="module")
def page(browser, files):
    served = Served(files)
    pg, errors = open_page(browser, served.url)
    yield pg
    assert errors == [], errors  # no console errors over the whole module
    pg.close()
    served.close()


def test_first_frame_is_prt_render_of_the_scene(page, scene, tmp_path):
    ref, interior = render(scene, tmp_path)
    img = canvas(page)
    assert img.shape == ref.shape == (48, 64, 3)
    assert interior.mean() > 0.8 and (~interior).sum() > 10  # both object and background
    err = relative_rmse(img, ref, interior)
    assert err <= TOLERANCE, err
    # measured: ~0.07%, no interior pixel more than one 8-bit code value off
    assert np.abs(img.astype(int) - ref)[interior].max() <= 2
    # and the picture is not trivially equal: the object, its shadow and the sky differ
    assert ref[interior].std() > 20


def test_rotated_lighting_is_prt_render_rotate(page, scene, tmp_path):
    q = rotation.quat_normalize([0.8, 0.2, -0.5, 0.3])
    page.evaluate(f"window.prt.setLightRotation({q.tolist()})")
    try:
        img = canvas(page)
    finally:
        page.evaluate("window.prt.setLightRotation([1, 0, 0, 0])")
    spec = "quat:" + ",".join(f"{x:.17g}" for x in q)
    ref, interior = render(scene, tmp_path, "--rotate", spec)
    unrotated, _ = render(scene, tmp_path)
    assert relative_rmse(img, ref, interior) <= TOLERANCE
    assert relative_rmse(img, unrotated, interior) > 5 * TOLERANCE  # it did turn


def test_map_and_transfer_pickers(page, scene, tmp_path):
    page.evaluate("window.prt.setMap(1)")
    try:
        img = canvas(page)
    finally:
        page.evaluate("window.prt.setMap(0)")
    ref, interior = render(scene, tmp_path, "--envmap", str(scene / "sky2.exr"))
    assert relative_rmse(img, ref, interior) <= TOLERANCE
    page.evaluate("window.prt.setTransfer(1)")
    try:
        img = canvas(page)
    finally:
        page.evaluate("window.prt.setTransfer(0)")
    ref, interior = render(scene, tmp_path, transfer="u.npz")
    shadowed, _ = render(scene, tmp_path)
    assert relative_rmse(img, ref, interior) <= TOLERANCE
    assert relative_rmse(img, shadowed, interior) > 2 * TOLERANCE  # shadows are gone


def test_coloured_transfer_and_an_angular_map(page, scene, tmp_path):
    page.evaluate("window.prt.setTransfer(2)")  # interreflected: 3 x 9 floats per vertex
    try:
        img = canvas(page)
        page.evaluate("window.prt.setMap(2)")
        probe = canvas(page)
    finally:
        page.evaluate("window.prt.setMap(0)")
        page.evaluate("window.prt.setTransfer(0)")
    assert page.evaluate("window.prt.info.transfers[2].channels") == 3
    ref, interior = render(scene, tmp_path, transfer="i.npz")
    assert relative_rmse(img, ref, interior) <= TOLERANCE
    ref, interior = render(scene, tmp_path, "--envmap", str(scene / "probe.exr"),
                           transfer="i.npz")
    assert relative_rmse(probe, ref, interior) <= TOLERANCE
    assert relative_rmse(probe, img, interior) > 2 * TOLERANCE


@pytest.mark.parametrize("transfer", ["g.npz", "gc.npz"])
def test_glossy_transfer_shaded_per_pixel(browser, scene, tmp_path, transfer):
    # g.npz: raw matrices; gc.npz: CPCA-compressed hard (2 clusters, 1 component: ~9%
    # off the raw picture, so only the page's own combine of the compressed form matches)
    if transfer == "gc.npz" and not (scene / transfer).exists():
        assert main(["compress", str(scene / "g.npz"), "-o", str(scene / transfer),
                     "--clusters", "2", "--components", "1", "-q"]) == 0
    args = build_parser().parse_args(["view", str(scene / "glossy.toml"), "-t",
                                      str(scene / transfer)])
    info = cliview.page_data(args).info["transfers"][0]
    assert (info["glossy"]["cpca"] is not None) == (transfer == "gc.npz")
    q = rotation.quat_normalize([0.9, 0.1, 0.4, -0.2])
    (img, turned), errors = frames(browser, server.page_files(cliview.page_data(args).all_files()), q)
    assert errors == []
    out = tmp_path / "g.png"
    for picture, extra in ((img, []), (turned, ["--rotate", "quat:" + ",".join(
            f"{x:.17g}" for x in q)])):
        assert main(["render", str(scene / "glossy.toml"), "-t", str(scene / transfer),
                     "-q", "-o", str(out), *extra]) == 0
        ref = np.asarray(Image.open(out).convert("RGB"))
        mask = interior(scene, transfer, "glossy.toml")
        assert relative_rmse(picture, ref, mask) <= TOLERANCE
        if transfer == "gc.npz" and not extra:
            assert main(["render", str(scene / "glossy.toml"), "-t", str(scene / "g.npz"),
                         "-q", "-o", str(out)]) == 0
            raw = np.asarray(Image.open(out).convert("RGB"))
            assert relative_rmse(picture, raw, mask) > 5 * TOLERANCE


def test_page_sh_rotation_is_prt_rotation_matrix(page):
    rng = np.random.default_rng(3)
    for q in [*rng.normal(size=(3, 4)), [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]]:
        q = rotation.quat_normalize(q)
        D = np.array(page.evaluate(f"window.prt.rotationMatrix({q.tolist()}, 7)"))
        np.testing.assert_allclose(D, rotation_matrix(q, 7), rtol=0, atol=1e-5)
        assert np.abs(D).max() > 0.1


def test_exported_folder_served_statically_renders_the_same(browser, scene, tmp_path):
    out = tmp_path / "site"
    assert main(["view", str(scene / "scene.toml"), "-t", str(scene / "t.npz"),
                 "--export", str(out), "-q"]) == 0
    assert {p.name for p in out.iterdir()} >= {"index.html", "prt-view.js", "scene.json",
                                               "mesh.bin", "transfer-0.bin", "envmap-0.bin"}

    class Quiet(http.server.SimpleHTTPRequestHandler):
        def __init__(self, *a, **k):
            super().__init__(*a, directory=str(out), **k)

        def log_message(self, *a):
            pass

    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Quiet)
    threading.Thread(target=httpd.serve_forever, daemon=True).start()
    try:
        pg, errors = open_page(browser, f"http://127.0.0.1:{httpd.server_address[1]}/")
        img = canvas(pg)
        pg.close()
    finally:
        httpd.shutdown()
        httpd.server_close()
    ref, interior = render(scene, tmp_path)
    assert relative_rmse(img, ref, interior) <= TOLERANCE
    assert errors == []


def test_exposure_slider_and_tone_map_match_prt_render(browser, scene, tmp_path):
    args = build_parser().parse_args(["view", str(scene / "scene.toml"), "-t",
                                      str(scene / "t.npz"), "--tonemap", "aces",
                                      "--exposure", "1.5"])
    served = Served(server.page_files(cliview.page_data(args).all_files()))
    try:
        pg, errors = open_page(browser, served.url)
        first = canvas(pg)
        pg.fill("#exposure", "-2")  # the slider itself, as a user moves it
        pg.wait_for_function("document.getElementById('exposure-value').textContent"
                             ".startsWith('-2.0')")
        pg.wait_for_timeout(150)  # its frame (requestAnimationFrame)
        darker = canvas(pg)
        pg.close()
    finally:
        served.close()
    assert errors == []
    for picture, ev in ((first, "1.5"), (darker, "-2")):
        ref, mask = render(scene, tmp_path, "--tonemap", "aces", "--exposure", ev)
        assert relative_rmse(picture, ref, mask) <= TOLERANCE
    assert darker.mean() < 0.6 * first.mean()


def test_mouse_orbit_zoom_light_drag_reset_and_screenshot(browser, files, scene, tmp_path):
    served = Served(files)
    try:
        pg, errors = open_page(browser, served.url)
        box = pg.locator("#view").bounding_box()
        cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
        first = canvas(pg)

        def drag(dx, dy, shift=False, button="left"):
            if shift:
                pg.keyboard.down("Shift")
            pg.mouse.move(cx, cy)
            pg.mouse.down(button=button)
            pg.mouse.move(cx + dx, cy + dy, steps=4)
            pg.mouse.up(button=button)
            if shift:
                pg.keyboard.up("Shift")
            pg.wait_for_timeout(100)  # the frame of the last move (requestAnimationFrame)
            return canvas(pg)

        def changed(a, b):
            return np.abs(a.astype(int) - b).mean()

        orbit = drag(40, 0)
        assert changed(orbit, first) > 1
        q0 = pg.evaluate("window.prt.info.rotation")
        pg.click("#reset")
        pg.wait_for_timeout(100)
        assert changed(canvas(pg), first) == 0
        lit = drag(40, 10, shift=True)
        assert changed(lit, first) > 1
        # a light drag turns only the light (and the background with it): the picture is
        # prt render --rotate of the rotation the drag made
        q = pg.evaluate("window.prt.lightRotation")
        assert abs(q[0]) < 0.999
        ref, mask = render(scene, tmp_path, "--rotate", "quat:" + ",".join(map(repr, q)))
        assert relative_rmse(lit, ref, mask) <= TOLERANCE
        right = drag(-40, -10, button="right")  # the second button turns it too, back
        assert changed(right, lit) > 1
        pg.click("#reset")
        pg.mouse.move(cx, cy)
        pg.mouse.wheel(0, 300)  # zoom out
        pg.wait_for_timeout(100)
        assert changed(canvas(pg), first) > 1
        with pg.expect_download() as dl:
            pg.click("#screenshot")
        assert dl.value.suggested_filename == "prt-view.png"
        assert q0 == pg.evaluate("window.prt.info.rotation")
        pg.close()
    finally:
        served.close()
    assert errors == []


def test_cube_map_background_and_lighting_match_prt_render(browser, scene, tmp_path):
    # a cube map (6:1 strip of 8 x 8 faces) of random texels: every face, its orientation
    # and the filter across face edges show in the background, which is most of the frame
    from prt.io import exr
    from prt.lighting import cube

    rng = np.random.default_rng(11)
    strip = rng.uniform(0.05, 1.0, size=(8, 48, 3)).astype(np.float32)
    strip[2:4, 4 * 8 + 2:4 * 8 + 4] = (30.0, 25.0, 20.0)  # a sun on the +Z face
    exr.write(tmp_path / "cube.exr", strip)
    # the same faces each mirrored left-right: a page that read a face mirrored
    mirrored = np.concatenate([strip[:, 8 * f:8 * f + 8][:, ::-1] for f in range(6)], axis=1)
    exr.write(tmp_path / "mirrored.exr", mirrored)
    args = build_parser().parse_args(["view", str(scene / "scene.toml"), "-t",
                                      str(scene / "t.npz"), "--envmap",
                                      str(tmp_path / "cube.exr")])
    page_data = cliview.page_data(args)
    assert page_data.info["maps"][0]["layout"] == "cube"
    assert page_data.info["cube_frames"] == cube.FRAMES.ravel().tolist()
    q = rotation.quat_normalize([0.4, 0.5, -0.6, 0.3])  # shows other faces and edges
    (img, turned), errors = frames(browser, server.page_files(page_data.all_files()), q)
    assert errors == []
    cubemap = ["--envmap", str(tmp_path / "cube.exr")]
    ref, mask = render(scene, tmp_path, *cubemap)
    assert (~mask).sum() > 10 and mask.mean() > 0.8
    assert relative_rmse(img, ref, mask) <= TOLERANCE
    spec = "quat:" + ",".join(f"{x:.17g}" for x in q)
    ref_turned, _ = render(scene, tmp_path, *cubemap, "--rotate", spec)
    assert relative_rmse(turned, ref_turned, mask) <= TOLERANCE
    assert relative_rmse(turned, ref, mask) > 5 * TOLERANCE  # it did turn
    # the test can fail: the mirrored faces' picture is far from the page's
    wrong, _ = render(scene, tmp_path, "--envmap", str(tmp_path / "mirrored.exr"))
    assert relative_rmse(img, wrong, mask) > 5 * TOLERANCE


def test_antialiasing_is_prt_renders_default_spp_on_every_pixel(page, browser, scene, tmp_path):
    # the page's default 4 samples per pixel are prt render's 2 x 2 stratified grid,
    # resolved as prt.render.vbuffer does: silhouette pixels match too, not only interior
    ref, interior = render(scene, tmp_path)
    img = canvas(page)
    edges = ~interior
    assert page.evaluate("window.prt.info.spp") == 4
    everywhere = relative_rmse(img, ref, np.ones(interior.shape, bool))
    at_edges = relative_rmse(img, ref, edges)
    args = build_parser().parse_args(["view", str(scene / "scene.toml"), "-t",
                                      str(scene / "t.npz"), "--spp", "1"])
    (aliased,), errors = frames(browser, server.page_files(cliview.page_data(args).all_files()))
    assert errors == []
    print("one sample per pixel against prt render's default:")
    aliased_edges = relative_rmse(aliased, ref, edges)
    assert everywhere <= TOLERANCE and at_edges <= 2 * TOLERANCE
    assert aliased_edges > 3 * at_edges  # the test can fail: one sample is visibly off
    one, _ = render(scene, tmp_path, "--spp", "1")
    assert relative_rmse(aliased, one, interior | edges) <= 2 * TOLERANCE
