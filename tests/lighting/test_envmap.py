"""Loading and validating environment maps (prt.lighting.envmap.load / from_array), the
layout guess, radiance lookup, and the orientation pin against ILM's labelled lat-long map."""

import math
from pathlib import Path

import numpy as np
import pytest
from support import DATA, GRACE

from prt.errors import PrtError
from prt.io import exr
from prt.lighting import envmap, projection
from prt.lighting import layout as maplayout
from prt.sh import rotation as shrot

SHARED_ORIENT = Path("/work/shared/data/envmaps/OrientationLatLong_level0_rgb.exr")
SMALL_ORIENT = DATA / "orientation_latlong_min4_256x128.exr"


def test_grace_loads_with_the_documented_sphere_average():
    """SOURCES.md: Grace sphere-average RGB (0.2700, 0.1755, 0.1304), quoted to 4 digits."""
    env = envmap.load(GRACE)
    assert env.layout == "latlong" and env.pixels.shape == (128, 256, 3)
    assert env.pixels.dtype == np.float32
    np.testing.assert_allclose(envmap.sphere_average(env), [0.2700, 0.1755, 0.1304], atol=6e-5)
    L = envmap.project(env, 3)
    np.testing.assert_allclose(L[0] / (2 * math.sqrt(math.pi)), envmap.sphere_average(env),
                               rtol=1e-12)
    assert env.directions.shape == (128, 256, 3)
    assert abs(env.solid_angles.sum() - 4 * math.pi) < 1e-12


def test_layout_guess_and_override(tmp_path, caplog):
    exr.write(tmp_path / "ll.exr", np.ones((4, 8, 3)))
    exr.write(tmp_path / "sq.exr", np.ones((8, 8, 3)))
    exr.write(tmp_path / "tagged.exr", np.ones((4, 8, 3)), {"envmap": "latlong"})
    exr.write(tmp_path / "cube.exr", np.ones((24, 4, 3)), {"envmap": "cube"})
    with caplog.at_level("INFO", logger="prt"):
        assert envmap.load(tmp_path / "ll.exr").layout == "latlong"
        assert envmap.load(tmp_path / "sq.exr").layout == "angular"
        assert envmap.load(tmp_path / "tagged.exr").layout == "latlong"
    assert "2:1 aspect" in caplog.text and "1:1 aspect" in caplog.text
    assert "envmap attribute" in caplog.text
    with pytest.raises(PrtError, match="cube map"):
        envmap.load(tmp_path / "cube.exr")
    with pytest.raises(PrtError, match="layout latlong does not fit.*exactly 2:1"):
        envmap.load(tmp_path / "sq.exr", layout="latlong")
    with pytest.raises(PrtError, match="an angular map is square"):
        envmap.load(tmp_path / "ll.exr", layout="angular")
    with pytest.raises(PrtError, match="layout must be one of"):
        envmap.load(tmp_path / "ll.exr", layout="cubemap")


def test_wrong_aspect_cannot_be_guessed(tmp_path):
    exr.write(tmp_path / "odd.exr", np.ones((4, 7, 3)))
    with pytest.raises(PrtError, match="layout cannot be guessed.*7x4"):
        envmap.load(tmp_path / "odd.exr")


def test_y_only_becomes_grey_and_alpha_is_dropped(tmp_path):
    import OpenEXR

    y = np.arange(32, dtype=np.float32).reshape(4, 8)
    OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION}, {"Y": y}).write(str(tmp_path / "y.exr"))
    env = envmap.load(tmp_path / "y.exr")
    assert np.array_equal(env.pixels, np.repeat(y[..., None], 3, axis=2))
    rgba = {c: np.full((4, 8), v, np.float32) for c, v in zip("RGBA", (1, 2, 3, 0.5), strict=True)}
    OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION}, rgba).write(str(tmp_path / "a.exr"))
    assert np.all(envmap.load(tmp_path / "a.exr").pixels == [1, 2, 3])
    OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION},
                 {"Z": y}).write(str(tmp_path / "z.exr"))
    with pytest.raises(PrtError, match="channels Z; need R, G, B or Y"):
        envmap.load(tmp_path / "z.exr")


def test_missing_and_foreign_files(tmp_path):
    with pytest.raises(PrtError, match="not found"):
        envmap.load(tmp_path / "nope.exr")
    with pytest.raises(PrtError, match="not a file"):
        envmap.load(tmp_path)
    (tmp_path / "a.png").write_bytes(b"\x89PNG\r\n\x1a\n")
    with pytest.raises(PrtError, match="neither OpenEXR nor Radiance HDR"):
        envmap.load(tmp_path / "a.png")
    (tmp_path / "t.exr").write_bytes(GRACE.read_bytes()[:5000])
    with pytest.raises(PrtError, match="truncated or corrupt"):
        envmap.load(tmp_path / "t.exr")


def test_zero_size():
    with pytest.raises(PrtError, match="empty"):
        envmap.from_array(np.zeros((0, 0, 3)), "latlong")
    with pytest.raises(PrtError, match="empty"):
        envmap.from_array(np.zeros((0, 5)), "angular")


def bad_pixels():
    p = np.ones((8, 16, 3), np.float32)
    p[0, 0, 0] = np.nan
    p[1, 1] = np.nan  # one pixel, three NaN channels: counted once
    p[2, 2, 1] = np.inf
    p[3, 3, 2] = -np.inf
    p[4, 4, 0] = -0.5
    p[5, 5, 2] = 7.0
    return p


def test_invalid_pixels_are_counted():
    with pytest.raises(PrtError) as exc:
        envmap.from_array(bad_pixels(), "latlong")
    msg = str(exc.value)
    assert "5 of 128 pixels" in msg and "2 NaN" in msg and "2 Inf" in msg
    # the library names its parameter (clamp); the CLI says --clamp (test_cli_light)
    assert "1 negative" in msg and msg.startswith("clamp is off")


def test_clamp_repairs_invalid_pixels(caplog):
    src = bad_pixels()
    with caplog.at_level("WARNING", logger="prt"):
        env = envmap.from_array(src, "latlong", clamp=True)
    assert "clamped 5 pixels" in caplog.text and env.repaired == 5
    p = env.pixels
    assert p[0, 0, 0] == 0 and np.all(p[1, 1] == 0) and p[3, 3, 2] == 0 and p[4, 4, 0] == 0
    assert p[2, 2, 1] == 7.0  # +Inf becomes the largest finite value
    assert np.all(np.isfinite(p)) and np.all(p >= 0)
    assert np.isnan(src[0, 0, 0])  # the caller's array is untouched


def test_angular_corners_are_masked():
    """Outside the disc (Debevec's caption) is zeroed, even if it holds NaN."""
    p = np.ones((16, 16, 3), np.float32)
    p[0, 0] = np.nan
    p[15, 0] = 50.0
    env = envmap.from_array(p, "angular")
    assert env.pixels[0, 0, 0] == 0 and env.pixels[15, 0, 0] == 0
    assert env.pixels[8, 8, 0] == 1


# ---------------------------------------------------------------- lookup


def test_lookup_hits_pixel_centres_and_wraps(rng):
    pix = rng.random((8, 16, 3)).astype(np.float32)
    env = envmap.from_array(pix, "latlong")
    for filt in ("nearest", "bilinear"):
        np.testing.assert_allclose(envmap.lookup(env, env.directions, filt), pix, atol=2e-6)
    # exactly on the -Z seam (u = 0): bilinear averages the first and last columns
    seam = maplayout.latlong_to_direction(0.0, 4.5 / 8)
    np.testing.assert_allclose(envmap.lookup(env, seam), 0.5 * (pix[4, 0] + pix[4, 15]), atol=1e-6)
    with pytest.raises(PrtError, match="filter"):
        envmap.lookup(env, seam, "cubic")


def test_lookup_of_a_rotated_map_matches_rotated_coefficients():
    """lookup(..., rotation=q) shows L(R^-1 w): a sun toward +Z rotated +90 deg about Y
    is seen toward +X, where rotation.rotate puts the SH lighting's peak too."""
    from prt.geometry.rotation import axis_angle_to_quat

    D = maplayout.latlong_directions(32, 64)
    env = envmap.from_array(np.where((D[..., 2] > math.cos(0.3))[..., None], 10.0, 0.0),
                            "latlong")
    q = axis_angle_to_quat([0, 1, 0], math.pi / 2)
    assert envmap.lookup(env, [1.0, 0, 0], rotation=q).min() == 10.0
    assert envmap.lookup(env, [0, 0, 1.0], rotation=q).max() == 0.0
    c = shrot.rotate(envmap.project(env, 6), q)
    peak = projection.reconstruct(c, np.array([[1.0, 0, 0], [0, 0, 1.0], [-1.0, 0, 0]]))
    assert peak[0, 0] > 5 * abs(peak[1, 0]) and peak[0, 0] > 5 * abs(peak[2, 0])  # ringing


def test_lookup_angular_ignores_pixels_off_the_disc():
    p = np.full((16, 16, 3), 2.0, np.float32)
    env = envmap.from_array(p, "angular")
    # toward -Z (the rim) all neighbours are either inside (2.0) or masked: never 0-blended
    d = maplayout.angular_to_direction(np.array([0.99, 0.0, -0.7]), np.array([0.0, 0.99, 0.7]))
    np.testing.assert_allclose(envmap.lookup(env, d), 2.0, atol=1e-6)


# ---------------------------------------------------------------- OpenEXR orientation pin

# At the four horizon views of ILM's OrientationLatLong map a black axis line starts at
# the view direction and runs toward the labelled positive axis: at +X toward +Z, at +Z
# toward +X, at -X toward +Z, at -Z toward +X (the label's side), and at +Z a vertical
# line runs up toward +Y. The horizontal lines are 2 pixels thick and straddle the
# horizon, so the half-pixel difference between prt's cell-centred and OpenEXR's
# edge-to-edge sample placement (CONVENTIONS.md) does not matter; the 1-pixel vertical
# lines of the other views would be split by it, so they are not used. The ICT
# convention (180 deg about Y) would put every line on the wrong side of its view.
VIEWS = [((1, 0, 0), (0, 0, 1)), ((0, 0, 1), (1, 0, 0)), ((-1, 0, 0), (0, 0, 1)),
         ((0, 0, -1), (1, 0, 0)), ((0, 0, 1), (0, 1, 0))]


def orientation_maps():
    maps = [SMALL_ORIENT]
    if SHARED_ORIENT.exists():
        maps.append(SHARED_ORIENT)
    return maps


@pytest.mark.parametrize("path", orientation_maps(), ids=lambda p: p.name)
@pytest.mark.parametrize("view,axis", VIEWS)
def test_orientation_matches_openexr_latlong(path, view, axis):
    env = envmap.load(path)
    assert env.layout == "latlong"
    v, a = np.array(view, float), np.array(axis, float)
    for deg in (3.0, 6.0, 9.0):
        t = math.tan(math.radians(deg))
        toward = (v + t * a) / np.linalg.norm(v + t * a)
        away = (v - t * a) / np.linalg.norm(v - t * a)
        assert envmap.lookup(env, toward).max() < 0.2  # on the black line
        assert envmap.lookup(env, away).max() > 0.5  # white paper on the other side
