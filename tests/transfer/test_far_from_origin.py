"""A scene far from the world origin gets the same transfer as the same scene at it.

Transfer is translation invariant; Embree's float32 is not. Before the fix, a ball on a
ground plane translated by 1e6 (map coordinates, a scene in millimetres placed in a room)
had ray offsets of 64 float32 ulps of 1e6 = 7.6 units, more than the whole scene: every
occlusion ray started outside it and the shadowed transfer equalled the unshadowed one.
"""

import numpy as np
import pytest
import trimesh

from prt.geometry import rays
from prt.io import scene
from prt.settings import TransferSettings
from prt.transfer import compute as transfer

SCENE = """
[[object]]
mesh = "ball.ply"
scale = {s}
translate = [{t}, {ty}, {t}]

[ground]
center = [{t}, 0.0, {t}]
size = [{g}, {g}]
resolution = 4
"""


def _transfer(tmp_path, mode, s, t):
    p = tmp_path / f"s_{s}_{t}.toml"
    p.write_text(SCENE.format(s=s, t=t, ty=0.5 * s, g=4 * s))
    mesh = scene.load(p).build()
    return transfer.compute(mesh, TransferSettings(order=2, mode=mode, samples=16, bounces=1,
                                                   seed=0)).coeffs.astype(np.float64)


@pytest.mark.parametrize("mode", ["shadowed", "interreflected"])
@pytest.mark.parametrize("s, t", [(1.0, 1e4), (1.0, 1e6), (1e-3, 1e3)])
def test_translation_invariance(tmp_path, mode, s, t):
    trimesh.creation.icosphere(subdivisions=1, radius=0.5).export(tmp_path / "ball.ply")
    near = _transfer(tmp_path, mode, s, 0.0)
    far = _transfer(tmp_path, mode, s, t)
    # Traced about its centre, the far scene's float32 rays are those of the near one up
    # to the float64 rounding of the shift (~1e-16 relative), which can move a float32
    # origin by one ulp: bounce-hit barycentrics within a few float32 ulps, and the same
    # occlusion decisions except, rarely, a ray through an edge, which a one-ulp move
    # flips (seen at 1e3 on an AVX2 CPU: one vertex, and interreflected the few whose
    # bounce rays gather from it). So all but at most 5% of the vertices agree to 1e-4
    # (measured 1e-5), and the others by at most two rays' share, 2 pi / S max|y| = 0.19
    # for order 2 at S = 16 (before the fix every vertex's transfer differed by O(1)).
    off = np.abs(far - near).reshape(len(far), -1).max(axis=1)
    assert np.count_nonzero(off > 1e-4) <= max(1, len(off) // 20)
    assert off.max() <= 2 * np.pi / 16 * np.sqrt(3 / (4 * np.pi))
    # and the shadows are really there: the ground under the ball is darker than the
    # unshadowed transfer of an up-facing point (T_00 = pi y_00 = sqrt(pi)/2)
    assert far[:, 0].min() < 0.9 * np.sqrt(np.pi) / 2


def test_scenes_near_the_origin_are_not_moved():
    P = np.array([[0.0, 0.0, 0.0], [1.0, 2.0, 0.5], [0.3, 0.1, 0.9]])
    assert np.all(rays.trace_origin(P) == 0.0)
    np.testing.assert_allclose(rays.trace_origin(P + 1e5), 1e5 + 0.5 * (P.min(0) + P.max(0)),
                               rtol=1e-15)


def test_render_far_from_the_origin(tmp_path):
    # The visibility buffer had the same float32 problem: at 1e6 the primary rays' origins
    # are quantised to 1/16 unit and 20% of a 32x32 view of a unit ball changed. Traced
    # about the scene's centre, the image equals the one at the origin.
    from prt.cli import main
    from prt.io import exr

    trimesh.creation.icosphere(subdivisions=1, radius=0.5).export(tmp_path / "ball.ply")
    exr.write(tmp_path / "env.exr", np.ones((8, 16, 3), np.float32))
    images = []
    for t in (0.0, 1e6):
        (tmp_path / "s.toml").write_text(
            f'[camera]\norigin = [{t}, 0.0, 3.0]\ntarget = [{t}, 0.0, 0.0]\nvfov = 30.0\n'
            f'width = 32\nheight = 32\n[lighting]\nenvmap = "env.exr"\n'
            f'[transfer]\norder = 2\nmode = "unshadowed"\n'
            f'[[object]]\nmesh = "ball.ply"\ntranslate = [{t}, 0, 0]\n')
        assert main(["precompute", str(tmp_path / "s.toml"), "-o", str(tmp_path / "t.npz"),
                     "-q"]) == 0
        assert main(["render", str(tmp_path / "s.toml"), "-t", str(tmp_path / "t.npz"),
                     "-o", str(tmp_path / "i.exr"), "--background", "black", "-q"]) == 0
        images.append(exr.read(tmp_path / "i.exr").pixels)
    assert images[0].max() > 0.5  # the ball is in view
    # same float32 rays up to the float64 rounding of the shift: equal to float32 rounding
    np.testing.assert_allclose(images[1], images[0], rtol=0, atol=1e-5)


def test_small_object_in_a_large_scene(tmp_path):
    # A unit ball on a 4-unit ground, plus a speck 1e5 away that makes the scene's
    # diagonal 1e5: the offset was 1e-5 of it, 1 unit, twice the ball's radius, and the
    # ball and its shadow vanished (coefficients off by up to 0.9). Capped at 1/100 of the
    # vertex's longest edge, the offsets are the same whether the speck is 1e3 or 1e5
    # away, so are the rays and the transfer.
    trimesh.creation.icosphere(subdivisions=1, radius=0.5).export(tmp_path / "ball.ply")
    out = []
    for far in (1e3, 1e5):
        p = tmp_path / "s.toml"
        p.write_text('[[object]]\nmesh = "ball.ply"\ntranslate = [0, 0.5, 0]\n'
                     f'[[object]]\nname = "speck"\nmesh = "ball.ply"\nscale = 0.01\n'
                     f'translate = [{far}, 0.5, 0]\n'
                     '[ground]\nsize = [4, 4]\nresolution = 8\n')
        mesh = scene.load(p).build()
        T = transfer.compute(mesh, TransferSettings(order=2, mode="shadowed", samples=16, seed=0)).coeffs
        keep = mesh.object_id != mesh.names.index("speck")
        out.append(np.asarray(T, np.float64)[keep])
        ground = mesh.object_id[keep] == mesh.names.index("ground")
    np.testing.assert_allclose(out[1], out[0], rtol=0, atol=1e-6)
    # the ball's shadow is on the ground (T_00 of an open up-facing point: sqrt(pi)/2)
    assert out[1][ground, 0].min() < 0.6 * np.sqrt(np.pi) / 2
