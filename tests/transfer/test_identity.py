"""The shipped scenes' transfer of the vertex points is bit for bit what prt 0.1 computed
(before the package restructure), in every mode (the default), and the face-limit
transfer what it was when it was introduced: sha256 digests of the coefficients at 64
rays per vertex, stored in tests/data/transfer_digests.json (tools/transfer_digests.py),
with the interreflected ones per Embree native SIMD width (its closest hits differ in
their last bits between AVX2 and AVX-512: the tool's docstring)."""

import importlib.util
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _tool():
    spec = importlib.util.spec_from_file_location("transfer_digests",
                                                  ROOT / "tools" / "transfer_digests.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def computed():
    tool = _tool()
    stored = json.loads(tool.DIGESTS.read_text())
    return tool.expected(stored), tool.digests(stored["samples"])


@pytest.mark.parametrize("scene", ["armadillo", "bunny", "cornell", "teapot"])
@pytest.mark.parametrize("mode", ["unshadowed", "shadowed", "interreflected",
                                  "shadowed/face_limit", "interreflected/face_limit"])
def test_transfer_is_unchanged(computed, scene, mode):
    stored, now = computed
    key = f"{scene}/{mode}"
    assert now[key] == stored[key], f"{key} changed: see tools/transfer_digests.py"


def test_only_closest_hit_transfer_depends_on_the_simd_width():
    """The per-width digests differ from the reference only where closest hits enter
    (interreflected transfer): occlusion answers are the same at every width."""
    stored = json.loads(_tool().DIGESTS.read_text())
    assert stored["reference_native_width"] == 16
    for width, own in stored["by_native_width"].items():
        assert width in ("4", "8") and own
        assert all(k.split("/")[1] == "interreflected" for k in own)
