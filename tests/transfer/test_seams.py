"""Vertices on a seam where two surfaces meet (a wall on a floor, a box on the ground).

Before the fix, the ray origin p + eps n of a floor vertex on the seam lay exactly in the
wall's plane, inside its triangles; Embree (tnear = 0) reported a hit at t = 0 for every
ray, so the vertex was fully shadowed: black lines along every floor-wall seam of the
Cornell box (all 41 bottom-row vertices of its back and green walls had T = 0).
"""

from types import SimpleNamespace

import numpy as np
import pytest

from prt.geometry import rays
from prt.settings import TransferSettings
from prt.transfer import compute as transfer

# A floor z = 0 (x in [0, 1], y in [-1, 1], normal +z) and a wall x = 0 (z in [0, 1],
# normal +x) sharing the edge x = z = 0, each with its own vertex at the origin (index 1
# on the floor, 6 on the wall): the hard 90-degree concave edge of a room.
_A, _B, _C, _D, _E, _G, _H = [(0, -1, 0), (0, 0, 0), (0, 1, 0), (1, -1, 0), (1, 1, 0),
                              (0, -1, 1), (0, 1, 1)]
_P = np.array([_A, _B, _C, _D, _E, _A, _B, _C, _G, _H], float)
_N = np.array([(0, 0, 1)] * 5 + [(1, 0, 0)] * 5, float)
_F = np.array([[0, 3, 1], [1, 3, 4], [1, 4, 2], [5, 6, 8], [6, 9, 8], [6, 7, 9]])


@pytest.mark.parametrize("seed", [0, 1])
def test_seam_vertex_sees_half_its_hemisphere(seed):
    mesh = SimpleNamespace(positions=_P, normals=_N, faces=_F, albedo=np.full((10, 3), 0.5),
                           double_sided=np.zeros(6, bool))
    S = 256
    T = transfer.compute(mesh, TransferSettings(order=1, mode="shadowed", samples=S, seed=seed)).coeffs
    vis = np.asarray(T, np.float64)[:, 0] / (np.sqrt(np.pi) / 2)  # cosine-weighted
    # At a point on the seam the other surface blocks exactly the half of the hemisphere
    # behind its plane (dx < 0 for the floor vertex, dz < 0 for the wall's), so the
    # cosine-weighted visibility is 1/2 by symmetry. The sample set splits by a plane
    # through the normal: QMC misplaces at most a few of S samples (2/S ~ 0.008);
    # 0.02 leaves margin. It was 0.
    np.testing.assert_allclose(vis[[1, 6]], 0.5, atol=0.02)


def test_inward_directions_point_into_the_vertex_faces():
    t = rays.inward_directions(_P, _F, _N)
    np.testing.assert_allclose(np.linalg.norm(t, axis=1), 1.0, atol=1e-12)  # all on a rim
    np.testing.assert_allclose(np.sum(t * _N, axis=1), 0.0, atol=1e-12)  # tangent
    assert t[1, 0] > 0.5 and t[6, 2] > 0.5  # off the seam, into the floor / up the wall


def test_no_nudge_inside_a_symmetric_fan():
    # the centre of a regular hexagon fan: the arms cancel, so there is no inward side
    ang = np.arange(6) * np.pi / 3
    P = np.vstack([[0.0, 0.0, 0.0], np.c_[np.cos(ang), np.sin(ang), np.zeros(6)]])
    F = np.array([[0, 1 + k, 1 + (k + 1) % 6] for k in range(6)])
    N = np.tile([0.0, 0.0, 1.0], (7, 1))
    t = rays.inward_directions(P, F, N)
    assert np.all(t[0] == 0.0)
    np.testing.assert_allclose(np.linalg.norm(t[1:], axis=1), 1.0, atol=1e-12)
