"""OpenEXR reading and writing (prt.io.exr). Fixtures are written with the OpenEXR package
itself, so each file layout (half/float/uint, RGB/RGBA/Y, scanline/tiled, multi-part) is
a real file produced by the reference library."""

import os
from pathlib import Path

import numpy as np
import OpenEXR
import pytest
from support import DATA

from prt.errors import PrtError
from prt.io import exr

SHARED = Path("/work/shared/data/envmaps")


def write_fixture(path, channels, tiled=False, extra=None):
    header = {"compression": OpenEXR.ZIP_COMPRESSION,
              "type": OpenEXR.tiledimage if tiled else OpenEXR.scanlineimage}
    if tiled:
        tiles = OpenEXR.TileDescription()
        tiles.xSize, tiles.ySize, tiles.mode = 16, 16, OpenEXR.ONE_LEVEL
        header["tiles"] = tiles
    header.update(extra or {})
    OpenEXR.File(header, {k: np.ascontiguousarray(v) for k, v in channels.items()}).write(str(path))
    return path


def test_round_trip_float32_and_attributes(tmp_path, rng):
    img = rng.random((5, 7, 3)).astype(np.float32) * 1000
    exr.write(tmp_path / "a.exr", img, {"envmap": "latlong", "comment": "prt", "n": 3})
    back = exr.read(tmp_path / "a.exr")
    assert back.channels == ("R", "G", "B") and back.n_parts == 1
    assert np.array_equal(back.pixels, img)  # float32 is stored losslessly
    assert back.header["envmap"] == "ENVMAP_LATLONG"
    assert back.header["comment"] == "prt" and back.header["n"] == 3
    assert back.header["type"] == "scanlineimage"


def test_write_is_atomic_and_validates(tmp_path):
    with pytest.raises(PrtError, match=r"\(H, W, 3\)"):
        exr.write(tmp_path / "x.exr", np.zeros((4, 4)))
    with pytest.raises(PrtError, match="empty"):
        exr.write(tmp_path / "x.exr", np.zeros((0, 4, 3)))
    with pytest.raises(PrtError, match="envmap"):
        exr.write(tmp_path / "x.exr", np.zeros((2, 4, 3)), {"envmap": "sphere"})
    with pytest.raises(PrtError, match="attribute"):
        exr.write(tmp_path / "x.exr", np.zeros((2, 4, 3)), {"bad": [1, 2]})
    assert os.listdir(tmp_path) == []  # no output and no temporary file left behind
    exr.write(tmp_path / "sub" / "ok.exr", np.ones((2, 4, 3)))
    assert os.listdir(tmp_path / "sub") == ["ok.exr"]


def test_half_pixels(tmp_path, rng):
    h = (rng.random((4, 6, 3)) * 100).astype(np.float16)
    p = write_fixture(tmp_path / "h.exr", {c: h[..., i] for i, c in enumerate("RGB")})
    img = exr.read(p)
    assert img.pixels.dtype == np.float32
    assert np.array_equal(img.pixels, h.astype(np.float32))  # half -> float32 is exact


def test_luminance_only_and_uint(tmp_path, rng):
    y = rng.random((3, 6)).astype(np.float32)
    img = exr.read(write_fixture(tmp_path / "y.exr", {"Y": y}))
    assert img.channels == ("Y",) and img.pixels.shape == (3, 6, 1)
    assert np.array_equal(img.pixels[..., 0], y)
    u = np.arange(18, dtype=np.uint32).reshape(3, 6)
    img = exr.read(write_fixture(tmp_path / "u.exr", {"ID": u}))
    assert img.channels == ("ID",) and np.array_equal(img.pixels[..., 0], u.astype(np.float32))


def test_tiled_rgba(tmp_path, rng):
    a = rng.random((37, 41, 4)).astype(np.float32)  # not a multiple of the 16x16 tiles
    p = write_fixture(tmp_path / "t.exr", {c: a[..., i] for i, c in enumerate("RGBA")},
                      tiled=True)
    img = exr.read(p)
    assert img.header["type"] == "tiledimage"
    assert img.channels == ("R", "G", "B", "A")
    assert np.array_equal(img.pixels, a)


def test_multipart(tmp_path):
    p0 = OpenEXR.Part({"compression": OpenEXR.ZIP_COMPRESSION},
                      {"R": np.zeros((2, 4), np.float32), "G": np.zeros((2, 4), np.float32),
                       "B": np.zeros((2, 4), np.float32)}, "first")
    # parts of one file share the display window, so both are 2x4
    p1 = OpenEXR.Part({"compression": OpenEXR.ZIP_COMPRESSION},
                      {"Y": np.full((2, 4), 7.0, np.float32)}, "second")
    path = tmp_path / "m.exr"
    OpenEXR.File([p0, p1]).write(str(path))
    first = exr.read(path)
    assert first.n_parts == 2 and first.pixels.shape == (2, 4, 3)
    second = exr.read(path, part=1)
    assert second.channels == ("Y",) and np.all(second.pixels == 7.0)
    with pytest.raises(PrtError, match="part index 2"):
        exr.read(path, part=2)


@pytest.mark.skipif(not (SHARED / "OrientationLatLong.exr").exists(),
                    reason="shared OpenEXR sample images not present")
def test_mipmapped_tiled_half_file_reads_level_0():
    """ILM's OrientationLatLong.exr: tiled 64x64, MIPMAP levels, RGBA half; level 0 must
    equal the derived scanline float32 copy exactly (SOURCES.md)."""
    a = exr.read(SHARED / "OrientationLatLong.exr")
    b = exr.read(SHARED / "OrientationLatLong_level0_rgb.exr")
    assert a.pixels.shape == (512, 1024, 4) and a.header["envmap"] == "ENVMAP_LATLONG"
    assert np.array_equal(a.pixels[..., :3], b.pixels)


def test_bad_files(tmp_path, capfd):
    with pytest.raises(PrtError, match="not found"):
        exr.read(tmp_path / "missing.exr")
    png = tmp_path / "fake.exr"
    png.write_bytes(b"\x89PNG\r\n\x1a\n" + b"\0" * 100)
    with pytest.raises(PrtError, match="not an OpenEXR file"):
        exr.read(png)
    data = (DATA / "grace_latlong_256x128.exr").read_bytes()
    for n, cut in (("half", len(data) // 2), ("header", 200), ("magic", 4)):
        bad = tmp_path / f"{n}.exr"
        bad.write_bytes(data[:cut])
        with pytest.raises(PrtError, match="truncated or corrupt") as exc:
            exr.read(bad)
        assert "\n" not in str(exc.value)
    # the OpenEXR core's own diagnostics were captured, not printed
    out, err = capfd.readouterr()
    assert out == "" and err == ""


def test_read_header_only():
    h = exr.read_header(DATA / "grace_latlong_256x128.exr")
    assert h["type"] == "scanlineimage" and "envmap" not in h
