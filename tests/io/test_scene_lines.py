"""Scene errors point at the line of the offending key inside its own table (prt.io.scene,
prt.io.tomlcheck), and engine errors are attributed by parameter, not by parsing text."""

import re

import pytest

from prt.errors import PrtError
from prt.io import scene
from prt.io.tomlcheck import Context

OBJ = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n"

SCENE = """\
[lighting]
envmap = "sky.exr"
rotate = {{ euler = [0, 90, 0] }}

[transfer]
order = 3
samples = 16

[[object]]
name = "first"
mesh = "t.obj"
albedo = [0.5, 0.5, 0.5]
rotate = {{ euler = [0, 0, 0] }}

[[object]]
name = "second"
mesh = "t.obj"
albedo = {albedo}
rotate = {rotate}
"""


def _write(tmp_path, **fmt):
    (tmp_path / "t.obj").write_text(OBJ)
    p = tmp_path / "s.toml"
    p.write_text(SCENE.format(**{"albedo": "[0.5, 0.5, 0.5]", "rotate": "{ euler = [0, 0, 0] }",
                                 **fmt}))
    return p


def _line_of(path, prefix, nth):
    hits = [n for n, line in enumerate(path.read_text().splitlines(), 1)
            if line.startswith(prefix)]
    return hits[nth]


def _error(path):
    with pytest.raises(PrtError) as exc:
        scene.load(path)
    m = re.match(r"(.*):(\d+): (.*)", str(exc.value))
    assert m, str(exc.value)
    return int(m[2]), m[3]


def test_bad_albedo_of_the_second_object_is_reported_at_its_own_line(tmp_path):
    p = _write(tmp_path, albedo="[1.5, 0.5, 0.5]")
    line, msg = _error(p)
    assert line == _line_of(p, "albedo", 1) == 18  # not the first object's line 12
    assert msg.startswith("[object 'second'] albedo must be in [0, 1]")


def test_a_key_of_the_same_name_in_another_table_is_not_blamed(tmp_path):
    p = _write(tmp_path, rotate="{ euler = [0, 0] }")
    line, msg = _error(p)
    assert line == _line_of(p, "rotate", 2) == 19 and "object 'second'" in msg


def test_transfer_errors_come_from_the_settings_by_parameter(tmp_path):
    p = _write(tmp_path)
    p.write_text(p.read_text().replace("samples = 16", "samples = 16\nbounces = 2\n"
                                       "tolerance = 0.1"))
    line, msg = _error(p)
    assert line == _line_of(p, "tolerance", 0) and msg.startswith("[transfer] tolerance and")
    p.write_text(SCENE.format(albedo="[0.5, 0.5, 0.5]", rotate="{ euler = [0, 0, 0] }")
                 .replace("samples = 16", "samples = 0"))
    line, msg = _error(p)
    assert line == _line_of(p, "samples", 0) == 7
    assert msg == "[transfer] samples must be a positive integer, got 0"


def test_missing_key_points_at_the_table_header(tmp_path):
    (tmp_path / "t.obj").write_text(OBJ)
    p = tmp_path / "s.toml"
    p.write_text('[[object]]\nmesh = "t.obj"\n\n[ground]\nresolution = 4\n')
    line, msg = _error(p)
    assert line == 4 and msg == "[ground] missing key 'size'"


def test_context_indexes_tables_and_array_elements():
    text = ("top = 1\n[camera]\nvfov = 30\n\n[[object]]\nname = 'a'\n"
            "matrix = [\n  [1, 0, 0, 0],\n]\n[[object]]  # the second\nname = 'b'\n[ground]\n")
    ctx = Context("x.toml", text)
    assert ctx.sections["camera"] == (1, 4)
    assert ctx.sections[("object", 0)] == (4, 9) and ctx.sections[("object", 1)] == (9, 11)
    ctx.name("object 'b'", ("object", 1))
    assert ctx.line_of("object 'b'", "name") == 11
    assert ctx.line_of("camera", "name") is None
    assert ctx.line_of("ground", None) == 12
