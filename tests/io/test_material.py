"""Materials in scene files: the glossy table, its defaults and its one-line errors
(with the file and the line of the key)."""

import numpy as np
import pytest
import trimesh

from prt.errors import PrtError
from prt.geometry.material import Material
from prt.io import scene

BASE = """[transfer]
order = 3

[[object]]
name = "ball"
mesh = "ball.ply"
{material}

[ground]
size = [2.0, 2.0]
resolution = 2
"""


@pytest.fixture()
def folder(tmp_path):
    trimesh.creation.icosphere(1).export(tmp_path / "ball.ply")
    return tmp_path


def load(folder, material):
    (folder / "s.toml").write_text(BASE.format(material=material))
    return scene.load(folder / "s.toml")


def test_a_glossy_object_and_a_diffuse_ground(folder):
    sc = load(folder, 'material = { type = "glossy", diffuse = [0.1, 0.2, 0.3], '
                      'specular = [0.5, 0.5, 0.5], exponent = 20 }')
    assert sc.glossy
    mat = sc.objects[0].material
    assert mat.glossy and mat.exponent == 20.0
    np.testing.assert_array_equal(sc.objects[0].albedo, [0.1, 0.2, 0.3])
    mesh = sc.build()
    ball = mesh.object_id == 0
    assert mesh.glossy[ball].all() and not mesh.glossy[~ball].any()
    np.testing.assert_array_equal(mesh.specular[ball], np.full((ball.sum(), 3), 0.5))
    np.testing.assert_array_equal(mesh.albedo[ball], np.full((ball.sum(), 3), [0.1, 0.2, 0.3],
                                                             np.float32))
    assert np.all(mesh.exponent[~ball] == 0)


def test_no_material_is_diffuse_as_before(folder):
    sc = load(folder, "albedo = [0.3, 0.3, 0.3]")
    assert not sc.glossy and sc.objects[0].material.type == "diffuse"
    assert not sc.build().glossy.any()
    sc = load(folder, 'material = { type = "diffuse", diffuse = [0.2, 0.4, 0.6] }')
    np.testing.assert_array_equal(sc.objects[0].albedo, [0.2, 0.4, 0.6])


@pytest.mark.parametrize(("material", "message"), [
    ('material = { type = "velvet" }', "unknown material type 'velvet'"),
    ('material = { diffuse = [0.1, 0.1, 0.1] }', "material needs a type"),
    ('material = { type = "glossy", diffuse = [0.1, 0.1, 0.1], specular = [0.5, 0.5, 0.5], '
     'exponent = -2 }', "exponent must be a finite number"),
    ('material = { type = "glossy", diffuse = [0.6, 0.1, 0.1], specular = [0.5, 0.5, 0.5], '
     'exponent = 8 }', r"diffuse \+ specular must be <= 1 per channel"),
    ('material = { type = "glossy", diffuse = [0.1, 0.1, 0.1], exponent = 8 }',
     "a glossy material needs specular"),
    ('material = { type = "glossy", diffuse = [0.1, 0.1, 0.1], specular = [0.5, 0.5], '
     'exponent = 8 }', "specular must be 3 finite numbers"),
    ('material = { type = "glossy", diffuse = [0.1, 0.1, 0.1], specular = [0.5, 0.5, 0.5], '
     'exponent = 8, shine = 1 }', "unknown key 'shine'"),
    ('material = { type = "diffuse", specular = [0.5, 0.5, 0.5] }', "has no specular"),
    ('albedo = [0.5, 0.5, 0.5]\nmaterial = { type = "diffuse" }', "albedo or a material"),
    ('material = "shiny"', "material must be a table"),
])
def test_bad_materials_name_the_file_and_line(folder, material, message):
    with pytest.raises(PrtError, match=message) as err:
        load(folder, material)
    text = str(err.value)
    assert "\n" not in text
    assert "s.toml:7: [object 'ball']" in text  # the line of the offending key


def test_the_ground_takes_a_material(folder):
    (folder / "s.toml").write_text(BASE.format(material="").replace(
        "resolution = 2", 'resolution = 2\nmaterial = { type = "glossy", diffuse = '
        '[0.2, 0.2, 0.2], specular = [0.3, 0.3, 0.3], exponent = 5 }'))
    sc = scene.load(folder / "s.toml")
    assert sc.glossy and sc.ground.material.glossy
    mesh = sc.build()
    assert mesh.glossy[mesh.object_id == 1].all() and not mesh.glossy[mesh.object_id == 0].any()


def test_material_make_validates():
    assert Material.make().type == "diffuse"
    with pytest.raises(PrtError, match="exponent must be a number"):
        Material.make("glossy", [0.1] * 3, [0.1] * 3, "sharp")
    with pytest.raises(PrtError, match=r"diffuse must be in \[0, 1\]"):
        Material.make("glossy", [1.5, 0.1, 0.1], [0.0] * 3, 1.0)
