"""The lighting JSON (prt.io.lightfile): exact round trip and validation on load, and
prt.lighting.light.from_envmap that makes its coefficients."""

import json

import numpy as np
import pytest

from prt import CONVENTION
from prt.errors import PrtError
from prt.io import lightfile
from prt.lighting import light as lighting
from prt.sh import rotation as shrot


def saved(tmp_path, rng, order=4):
    c = rng.normal(size=(order * order, 3)) * 1e3
    path = tmp_path / "light.json"
    lightfile.save(path, c, window={"kind": "hann", "param": 4.0, "weights": [1, 0.8, 0.5, 0.1]},
                   rotation=[0.5, 0.5, 0.5, 0.5],
                   source={"path": "x.exr", "sha256": "ab" * 32, "layout": "latlong"})
    return path, c


def test_round_trip_is_bit_exact(tmp_path, rng):
    path, c = saved(tmp_path, rng)
    light = lightfile.load(path)
    assert light.order == 4 and light.coeffs.shape == (16, 3)
    assert np.array_equal(light.coeffs, c)  # repr floats round-trip exactly
    assert light.window["kind"] == "hann" and light.source["layout"] == "latlong"
    np.testing.assert_array_equal(light.rotation, [0.5, 0.5, 0.5, 0.5])
    doc = json.loads(path.read_text())
    assert doc["convention"] == CONVENTION and doc["quantity"] == "radiance"
    assert doc["ordering"] == "i = l*(l+1) + m" and "radiance" in doc["units"]
    # one [r, g, b] row per line: easy to paste
    assert sum(line.strip().startswith("[") for line in path.read_text().splitlines()) == 16


def test_sha256_helper(tmp_path):
    p = tmp_path / "f.bin"
    p.write_bytes(b"abc")
    assert lightfile.sha256(p) == ("ba7816bf8f01cfea414140de5dae2223"
                                   "b00361a396177a9cb410ff61f20015ad")


def tamper(path, **changes):
    doc = json.loads(path.read_text())
    doc.update(changes)
    path.write_text(json.dumps(doc))


@pytest.mark.parametrize("changes,match", [
    ({"format": "something"}, "not a prt light file"),
    ({"format_version": 99}, "format_version 99"),
    ({"convention": "other-v0"}, "SH convention 'other-v0'"),
    ({"order": 3}, "order 3 does not match its 16 coefficient rows"),
    ({"coefficients": [[1, 2, 3]] * 15}, "15 coefficient rows is not a square"),
    ({"coefficients": [[1, 2]] * 16}, r"shape \(C, 3\)"),
    ({"coefficients": [["a", 2, 3]] * 16}, "must be a list"),
    ({"coefficients": [[float("nan"), 2, 3]] * 16}, "16 NaN/Inf"),
    ({"rotation": [1, 0, 0]}, "rotation must be a quaternion"),
    ({"window": [1]}, "window and source must be JSON objects"),
])
def test_invalid_files_are_rejected(tmp_path, rng, changes, match):
    path, _ = saved(tmp_path, rng)
    tamper(path, **changes)
    with pytest.raises(PrtError, match=match):
        lightfile.load(path)


def test_missing_and_unparsable(tmp_path):
    with pytest.raises(PrtError, match="not found"):
        lightfile.load(tmp_path / "none.json")
    (tmp_path / "b.json").write_text("{not json")
    with pytest.raises(PrtError, match="not valid JSON"):
        lightfile.load(tmp_path / "b.json")
    (tmp_path / "l.json").write_text("[1, 2]")
    with pytest.raises(PrtError, match="not a prt light file"):
        lightfile.load(tmp_path / "l.json")


def test_save_validates(tmp_path):
    with pytest.raises(PrtError, match="shape"):
        lightfile.save(tmp_path / "x.json", np.zeros((9,)))
    with pytest.raises(PrtError, match="NaN"):
        lightfile.save(tmp_path / "x.json", np.full((4, 3), np.nan))
    with pytest.raises(PrtError, match="quaternion"):
        lightfile.save(tmp_path / "x.json", np.zeros((4, 3)), rotation=[1, 0])
    assert not (tmp_path / "x.json").exists()


def test_from_envmap_is_project_rotate_window():
    """The shared pipeline equals its parts; a map built from an array has no path/hash."""
    from prt.geometry.rotation import euler_to_quat
    from prt.lighting import envmap
    from prt.sh import window

    rng = np.random.default_rng(3)
    env = envmap.from_array(rng.random((8, 16, 3)), "latlong")
    q = euler_to_quat([10, 20, 30])
    light = lighting.from_envmap(env, 4, rotation=q, window="lanczos:3")
    ref, _ = window.window(shrot.rotate(envmap.project(env, 4), q), "lanczos", 3.0)
    np.testing.assert_allclose(light.coeffs, ref, atol=1e-14)
    assert light.window["kind"] == "lanczos" and light.window["param"] == 3.0
    assert "sha256" not in light.source and light.source["layout"] == "latlong"
    plain = lighting.from_envmap(env, 2)
    np.testing.assert_array_equal(plain.rotation, [1, 0, 0, 0])
    np.testing.assert_allclose(plain.coeffs, envmap.project(env, 2), atol=0)
