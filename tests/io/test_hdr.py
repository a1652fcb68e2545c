"""Radiance RGBE reading (prt.io.hdr) and loading .hdr environment maps through
prt.lighting.envmap."""

import numpy as np
import pytest
from support import DATA

from prt.errors import PrtError
from prt.io import exr, hdr
from prt.lighting import envmap


def rgbe_file(path, rows, header=b"FORMAT=32-bit_rle_rgbe\n", res=None):
    """A flat (uncompressed) RGBE file from rows of 4-byte pixels."""
    h, w = len(rows), len(rows[0]) if rows else 0
    res = res or f"-Y {h} +X {w}".encode()
    body = b"".join(bytes(px) for row in rows for px in row)
    path.write_bytes(b"#?RADIANCE\n" + header + b"\n" + res + b"\n" + body)
    return path


def test_new_rle_matches_the_exr_conversion_bit_for_bit():
    """SOURCES.md: the .exr copies were decoded with mantissa * 2^(E-136) (no +0.5) and
    are bit-identical to OpenCV; our decoder must reproduce them exactly."""
    pixels, header = hdr.read(DATA / "grace_latlong_256x128.hdr")
    ref = exr.read(DATA / "grace_latlong_256x128.exr").pixels
    assert pixels.shape == (128, 256, 3) and header["exposure"] == 1.0
    assert np.array_equal(pixels, ref)


def test_flat_pixels_and_mantissa_rule(tmp_path):
    # (128, 64, 32, E=129) -> (1, 0.5, 0.25); E = 0 is black whatever the mantissa
    p = rgbe_file(tmp_path / "f.hdr", [[(128, 64, 32, 129), (255, 0, 1, 136), (9, 9, 9, 0)]])
    pixels, _ = hdr.read(p)
    np.testing.assert_array_equal(pixels[0], [[1.0, 0.5, 0.25], [255.0, 0.0, 1.0], [0, 0, 0]])


def test_old_style_runs(tmp_path):
    """(1, 1, 1, n) repeats the previous pixel n times."""
    p = rgbe_file(tmp_path / "o.hdr", [[(128, 128, 128, 129), (1, 1, 1, 2)]], res=b"-Y 1 +X 3")
    pixels, _ = hdr.read(p)
    assert np.all(pixels == 1.0) and pixels.shape == (1, 3, 3)


def test_bottom_up_orientation_and_exposure(tmp_path):
    rows = [[(128, 128, 128, 129)], [(128, 128, 128, 130)]]
    p = rgbe_file(tmp_path / "b.hdr", rows, header=b"EXPOSURE=2\nEXPOSURE=0.5\nEXPOSURE=4\n",
                  res=b"+Y 2 +X 1")
    pixels, header = hdr.read(p)
    assert header["exposure"] == 4.0
    # +Y: the first stored row is the bottom one; values are divided by the exposure
    np.testing.assert_array_equal(pixels[:, 0, 0], [2.0 / 4.0, 1.0 / 4.0])


def test_bad_hdr_files(tmp_path):
    with pytest.raises(PrtError, match="not found"):
        hdr.read(tmp_path / "none.hdr")
    (tmp_path / "x.hdr").write_bytes(b"P6\n")
    with pytest.raises(PrtError, match="not a Radiance HDR"):
        hdr.read(tmp_path / "x.hdr")
    with pytest.raises(PrtError, match="FORMAT=32-bit_rle_xyze"):
        hdr.read(rgbe_file(tmp_path / "xyz.hdr", [[(1, 1, 1, 1)]],
                           header=b"FORMAT=32-bit_rle_xyze\n"))
    with pytest.raises(PrtError, match="resolution"):
        hdr.read(rgbe_file(tmp_path / "r.hdr", [[(1, 1, 1, 1)]], res=b"-Y 1 -X 1"))
    with pytest.raises(PrtError, match="empty"):
        hdr.read(rgbe_file(tmp_path / "z.hdr", [], res=b"-Y 0 +X 0"))
    data = (DATA / "grace_latlong_256x128.hdr").read_bytes()
    (tmp_path / "t.hdr").write_bytes(data[: len(data) // 2])
    with pytest.raises(PrtError, match="truncated"):
        hdr.read(tmp_path / "t.hdr")
    (tmp_path / "h.hdr").write_bytes(b"#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n")
    with pytest.raises(PrtError, match="header never ends"):
        hdr.read(tmp_path / "h.hdr")
    corrupt = bytearray(data)
    start = data.index(b"+X 256\n") + 7
    corrupt[start + 4] = 0  # a zero-length literal run inside the first RLE scanline
    (tmp_path / "c.hdr").write_bytes(bytes(corrupt))
    with pytest.raises(PrtError, match="corrupt run-length"):
        hdr.read(tmp_path / "c.hdr")


def test_envmap_load_reads_hdr_by_magic_not_suffix(tmp_path):
    renamed = tmp_path / "grace.exr"  # wrong suffix on purpose
    renamed.write_bytes((DATA / "grace_latlong_256x128.hdr").read_bytes())
    env = envmap.load(renamed)
    assert env.layout == "latlong"
    ref = envmap.load(DATA / "grace_latlong_256x128.exr")
    assert np.array_equal(env.pixels, ref.pixels)


def test_decoder_kernel_matches_python(tmp_path):
    """The numba kernel against its own py_func on a small flat file (STYLE: one test per
    kernel comparing the compiled and the interpreted result)."""
    p = rgbe_file(tmp_path / "k.hdr", [[(10, 20, 30, 130), (1, 1, 1, 1), (5, 6, 7, 128)]])
    data = np.frombuffer(p.read_bytes(), dtype=np.uint8)
    pos = p.read_bytes().index(b"+X 3\n") + 5
    a = np.zeros((1, 3, 4), np.uint8)
    b = np.zeros((1, 3, 4), np.uint8)
    assert hdr._decode_kernel(data, pos, 1, 3, a) == hdr._decode_kernel.py_func(data, pos, 1, 3, b)
    assert np.array_equal(a, b) and a[0, 1, 0] == 10
