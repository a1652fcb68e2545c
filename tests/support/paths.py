"""Where the tests find the repository's files, wherever the test module sits."""

from pathlib import Path

#: The repository root (the folder holding prt/, tests/ and scenes/).
ROOT = Path(__file__).resolve().parents[2]
TESTS = ROOT / "tests"
#: Small input files of the tests (tests/data/ENVMAPS.md says where they come from).
DATA = TESTS / "data"
#: Grace Cathedral, 256x128 lat-long, float32 EXR (a copy as .hdr sits beside it).
GRACE = DATA / "grace_latlong_256x128.exr"
#: The shipped scenes and their assets.
SCENES = ROOT / "scenes"
ENVMAPS = SCENES / "envmaps"
