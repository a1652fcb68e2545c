"""prt.shipped: one resolver for the shipped scenes (a checkout or editable install here;
tests/test_wheel.py covers the wheel), and ``prt demo --scene NAME``."""

from pathlib import Path

import pytest
from support import ROOT

from prt import shipped
from prt.cli import main
from prt.cli.demo import scene_file
from prt.errors import PrtError


def test_in_a_checkout_the_scenes_are_the_repositorys():
    assert shipped.scenes_dir() == (ROOT / "scenes").resolve()
    assert shipped.names() == sorted(p.stem for p in (ROOT / "scenes").glob("*.toml"))
    assert "bunny" in shipped.names() and "cornell" in shipped.names()
    assert shipped.scene("cornell") == shipped.scene("cornell.toml") == \
        (ROOT / "scenes" / "cornell.toml").resolve()


def test_unknown_and_missing_scenes_are_one_line_errors(monkeypatch, tmp_path):
    with pytest.raises(PrtError, match=r"no shipped scene 'nope': the shipped scenes are "
                                       r"armadillo, armadillo_glossy, bunny"):
        shipped.scene("nope")
    with pytest.raises(PrtError, match="no shipped scene"):
        shipped.scene("../scenes/bunny")
    monkeypatch.setattr(shipped, "_candidates", lambda: [tmp_path / "a", tmp_path / "b"])
    with pytest.raises(PrtError, match="shipped scenes are missing from this prt install"):
        shipped.scenes_dir()


def test_demo_scene_is_a_file_or_a_shipped_name(tmp_path, monkeypatch, capsys):
    assert scene_file(None) == shipped.scene("bunny")
    assert scene_file("teapot") == shipped.scene("teapot")
    monkeypatch.chdir(tmp_path)
    (tmp_path / "teapot.toml").write_text("")  # a file of that name wins
    assert scene_file("teapot.toml") == Path("teapot.toml")
    assert scene_file("sub/missing.toml") == Path("sub/missing.toml")  # the loader says
    with pytest.raises(PrtError, match=r"no scene file 'cornel' and no shipped scene"):
        scene_file("cornel")
    assert main(["demo", "--scene", "cornel", "-o", str(tmp_path / "out")]) == 1
    err = capsys.readouterr().err.strip()
    assert "cornel" in err and "bunny" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "out").exists()
