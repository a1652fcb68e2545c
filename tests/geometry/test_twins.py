"""prt.geometry.twins: the one twin-layer type, its one validation, and the back-hit rule
shared by the precompute and the visibility buffer."""

import numpy as np
import pytest

from prt.errors import PrtError
from prt.geometry.twins import BACK, TwinLayer, hit_side
from prt.geometry.world import SceneMesh, with_twins


def test_none_and_of():
    t = TwinLayer.none(5)
    assert t.n_faces == t.n_traced == 5 and not t.any and t.face_twin.dtype == np.int32
    assert TwinLayer.of(None, None, 4).n_traced == 4
    assert TwinLayer.of(np.array([-1, 2, 1]), 2, 3).any
    with pytest.raises(PrtError, match="face_twin has 3 entries for 4 faces"):
        TwinLayer.of(np.full(3, -1), 3, 4)
    assert not t.face_twin.flags.writeable


@pytest.mark.parametrize(("twin", "n", "match"), [
    ([-1, 2, 2], 2, "pair traced faces"),          # face 2 is its own twin
    ([-1, 2, 0], 2, "pair traced faces"),          # not symmetric
    ([-1, 2, 1], 3, "pair traced faces"),          # a traced face paired with a traced face
    ([-1, -1, 1], 2, "pair traced faces"),         # an untraced face without a twin
    ([-1, 2, 1], 0, "n_traced_faces must be in"),
    ([-1, 2, 1], 4, "n_traced_faces must be in"),
    ([-1, 3, 1], 2, "face_twin entries"),
    ([[0, 1]], 1, "face_twin must be an"),
])
def test_bad_layers(twin, n, match):
    with pytest.raises(PrtError, match=match):
        TwinLayer(np.array(twin), n)


@pytest.mark.parametrize("fn", [hit_side, hit_side.py_func])
def test_hit_side_rule(fn):
    twin = np.array([2, -1, 0], np.int32)
    assert fn(0, -1.0, 0.25, 0.5, twin) == (0, 0.25, 0.5)       # front: as it is
    assert fn(0, 0.5, 0.25, 0.5, twin) == (2, 0.5, 0.25)        # back with twin: u <-> v
    assert fn(0, 0.0, 0.25, 0.5, twin)[0] == 2                  # grazing counts as back
    assert fn(1, 0.5, 0.25, 0.5, twin) == (BACK, 0.25, 0.5)     # back, single-sided


def test_with_twins_builds_a_valid_layer():
    P = np.array([[0, 0, 0], [1, 0, 0], [0, 0, 1], [5, 0, 5]], float)
    F = np.array([[0, 2, 1], [1, 2, 3]])
    m = SceneMesh(P, np.tile([0.0, 1, 0], (4, 1)), F, np.full((4, 3), 0.5, np.float32),
                  np.zeros(4, np.int32), np.array([True, False]))
    t = with_twins(m)
    assert t.twins.n_traced == 2 and t.twins.face_twin.tolist() == [2, -1, 0]
    assert t.faces[2].tolist() == [4, 5, 6]  # (a, b, c) = (0, 2, 1) -> (a', c', b')
    np.testing.assert_array_equal(t.normals[4:], -m.normals[[0, 1, 2]])
    assert with_twins(t) is t
