"""``prt light`` end to end: outputs, the three.js block, the preview, and bad input."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest
from support import GRACE

from prt.cli import main
from prt.io import exr, lightfile
from prt.lighting import envmap, projection
from prt.lighting import layout as maplayout
from prt.render import image
from prt.sh import rotation as shrot


def run(capsys, *argv):
    code = main(["light", *map(str, argv)])
    out, err = capsys.readouterr()
    return code, out, err


def test_light_writes_coefficients_with_metadata(tmp_path, capsys):
    out_json = tmp_path / "g.json"
    code, out, err = run(capsys, GRACE, "--order", 5, "-o", out_json)
    assert code == 0 and out == ""  # the three.js block is for order 3 only
    assert "layout latlong" in err and "2:1 aspect" in err
    light = lightfile.load(out_json)
    ref = envmap.project(envmap.load(GRACE), 5)
    np.testing.assert_allclose(light.coeffs, ref, rtol=0, atol=0)
    doc = json.loads(out_json.read_text())
    assert doc["order"] == 5 and doc["window"]["kind"] == "none"
    assert doc["source"]["sha256"] == lightfile.sha256(GRACE)
    assert doc["source"]["layout"] == "latlong" and doc["source"]["width"] == 256


def test_order_3_prints_a_threejs_block(tmp_path, capsys):
    code, out, _ = run(capsys, GRACE, "--order", 3, "-o", tmp_path / "g.json")
    assert code == 0
    assert "new THREE.SphericalHarmonics3().fromArray([" in out
    nums = [float(v) for line in out.splitlines() if "//" in line and "," in line
            for v in line.split("//")[0].split(",") if v.strip()]
    light = lightfile.load(tmp_path / "g.json")
    assert len(nums) == 27
    np.testing.assert_allclose(np.reshape(nums, (9, 3)), light.coeffs, rtol=1e-8)
    code, out, _ = run(capsys, GRACE, "--order", 3, "-q", "-o", tmp_path / "g.json")
    assert code == 0 and out == ""


def test_rotation_and_window_are_applied_in_sh_space(tmp_path, capsys):
    code, _, _ = run(capsys, GRACE, "--order", 4, "--rotate", "axis:0,1,0,90", "--window",
                     "hann", "-o", tmp_path / "r.json")
    assert code == 0
    light = lightfile.load(tmp_path / "r.json")
    from prt.geometry.rotation import axis_angle_to_quat
    from prt.sh import window

    q = axis_angle_to_quat([0, 1, 0], math.pi / 2)
    ref, _ = window.window(shrot.rotate(envmap.project(envmap.load(GRACE), 4), q), "hann")
    np.testing.assert_allclose(light.coeffs, ref, atol=1e-13)
    np.testing.assert_allclose(light.rotation, q, atol=1e-15)
    assert light.window["kind"] == "hann" and light.window["param"] == 4.0


def test_preview_and_reconstruction_outputs(tmp_path, capsys):
    from PIL import Image

    code, _, _ = run(capsys, GRACE, "--order", 4, "-o", tmp_path / "g.json", "--preview",
                     tmp_path / "p.png", "--preview-width", 64, "--reconstruction",
                     tmp_path / "r.exr")
    assert code == 0
    with Image.open(tmp_path / "p.png") as im:
        assert im.size == (64 + 2 + 64, 32) and im.mode == "RGB"
        a = np.asarray(im)
    # the PNG is exactly the composed array (PNG is lossless), whose halves are the
    # lat-long map and its reconstruction at the preview's pixel centres
    from prt.cli.light import preview_array, preview_images

    env, c = envmap.load(GRACE), lightfile.load(tmp_path / "g.json").coeffs
    assert np.array_equal(a, preview_array(env, c, None, 64))
    orig, recon = preview_images(env, c, None, 64)
    np.testing.assert_allclose(recon, projection.reconstruct(c, maplayout.latlong_directions(32, 64)))
    # a 256-wide map at 64 preview columns: each preview centre falls between map centres
    np.testing.assert_allclose(orig, envmap.lookup(env, maplayout.latlong_directions(32, 64)))
    assert a[:, 64:66].max() == a[:, 64:66].min() == 64  # the grey separator
    assert a[:, :64].tolist() != a[:, 66:].tolist()
    # each half is prt.render.image's display encoding (Reinhard) at the shared auto exposure
    lum = float(np.mean(orig @ np.array([0.2126, 0.7152, 0.0722])))
    assert np.array_equal(a[:, :64], image.to_display(orig.astype(np.float32),
                                                      math.log2(0.5 / lum), "reinhard"))
    rec = exr.read(tmp_path / "r.exr")
    assert rec.header["envmap"] == "ENVMAP_LATLONG" and rec.pixels.shape == (128, 256, 3)
    c = lightfile.load(tmp_path / "g.json").coeffs
    ref = projection.reconstruct(c, maplayout.latlong_directions(128, 256))
    np.testing.assert_allclose(rec.pixels, ref, rtol=1e-6, atol=1e-6)


def test_preview_follows_the_rotation():
    """A sun toward +Z rotated by +90 deg about Y moves to +X (R z = x), which a lat-long
    preview shows at u = 1/4, v = 1/2, in both the map half and the SH half."""
    from prt.cli.light import preview_images
    from prt.geometry.rotation import axis_angle_to_quat

    D = maplayout.latlong_directions(64, 128)
    env = envmap.from_array(np.where((D[..., 2] > math.cos(0.2))[..., None], 100.0, 1.0),
                            "latlong")
    q = axis_angle_to_quat([0, 1, 0], math.pi / 2)
    c = shrot.rotate(envmap.project(env, 8), q)
    for img in preview_images(env, c, q, 64):
        i, j = np.unravel_index(np.argmax(img[..., 0]), img.shape[:2])
        assert abs((j + 0.5) / 64 - 0.25) < 2 / 64 and abs((i + 0.5) / 32 - 0.5) < 2 / 32


def one_line_error(code, err):
    assert code == 1
    lines = err.strip().splitlines()
    assert lines and lines[-1].startswith("prt: error: ")
    assert "Traceback" not in err
    return lines[-1]


def test_bad_inputs_fail_cleanly(tmp_path, capsys):
    o = tmp_path / "o.json"
    (tmp_path / "notexr.exr").write_text("hello")
    (tmp_path / "trunc.exr").write_bytes(GRACE.read_bytes()[:20000])
    exr.write(tmp_path / "sq.exr", np.ones((16, 16, 3)))
    (tmp_path / "empty.hdr").write_bytes(b"#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n-Y 0 +X 0\n")
    nan = np.ones((16, 32, 3), np.float32)
    nan[0, :3] = np.nan
    nan[5, 5, 1] = -1
    exr.write(tmp_path / "nan.exr", nan)
    cases = [
        ([tmp_path / "missing.exr"], "not found"),
        ([tmp_path / "notexr.exr"], "neither OpenEXR nor Radiance HDR"),
        ([tmp_path / "trunc.exr"], "truncated or corrupt"),
        ([tmp_path / "sq.exr", "--layout", "latlong"], "--layout latlong does not fit"),
        ([tmp_path / "empty.hdr"], "empty"),
        ([GRACE, "--order", 0], "--order must be an integer in 1..64"),
        ([GRACE, "--order", 100000], "--order must be an integer in 1..64"),
        ([tmp_path / "nan.exr"], "4 of 512 pixels are not valid radiance (3 NaN, 1 negative)"),
        ([GRACE, "--rotate", "euler:1,2"], "bad rotation"),
        ([GRACE, "--window", "gauss"], "bad window"),
    ]
    for argv, match in cases:
        code, _, err = run(capsys, *argv, "-o", o)
        assert match in one_line_error(code, err), (argv, err)
    assert not o.exists()
    code, _, err = run(capsys, tmp_path / "nan.exr", "--clamp", "-o", o)
    assert code == 0 and "clamped 4 pixels" in err
    assert json.loads(o.read_text())["source"]["repaired_pixels"] == 4


def test_usage_error_exits_2(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["light", str(GRACE), "--order", "five", "-o", "x.json"])
    assert exc.value.code == 2
    capsys.readouterr()


def test_real_process_prints_no_traceback(tmp_path):
    """One subprocess: the installed entry point on a truncated file, including the
    OpenEXR core's own diagnostics, gives exactly one stderr line and exit 1."""
    bad = tmp_path / "t.exr"
    bad.write_bytes(GRACE.read_bytes()[: GRACE.stat().st_size // 2])
    r = subprocess.run([sys.executable, "-m", "prt", "light", str(bad), "-o",
                        str(tmp_path / "o.json")], capture_output=True, text=True, timeout=120)
    assert r.returncode == 1 and r.stdout == ""
    assert r.stderr.count("\n") == 1 and r.stderr.startswith("prt: error: ")


def test_part_of_a_multipart_file(tmp_path, capsys):
    import OpenEXR

    z = np.zeros((8, 16), np.float32)
    first = OpenEXR.Part({"compression": OpenEXR.ZIP_COMPRESSION}, {"R": z, "G": z, "B": z},
                         "first")
    second = OpenEXR.Part({"compression": OpenEXR.ZIP_COMPRESSION},
                          {"Y": np.full((8, 16), 3.0, np.float32)}, "second")
    path = tmp_path / "m.exr"
    OpenEXR.File([first, second]).write(str(path))
    assert main(["light", str(path), "--order", "2", "-o", str(tmp_path / "a.json"), "-q"]) == 0
    assert main(["light", str(path), "--order", "2", "--part", "1",
                 "-o", str(tmp_path / "b.json"), "-q"]) == 0
    a = lightfile.load(tmp_path / "a.json").coeffs
    b = lightfile.load(tmp_path / "b.json").coeffs
    assert np.all(a == 0)
    np.testing.assert_allclose(b[0], 3.0 * 2 * math.sqrt(math.pi), rtol=1e-12)  # grey 3
    assert main(["light", str(path), "--part", "5", "-o", str(tmp_path / "c.json")]) == 1
    assert "part" in capsys.readouterr().err
