"""prt.render.relight: slerped orientations, coefficient cross-fades, the frame loop and
its files."""

import math

import numpy as np
import pytest
from PIL import Image
from support import quat_angle, unit_sphere, unshadowed

from prt import sh
from prt.errors import PrtError
from prt.geometry.camera import Camera
from prt.geometry.rotation import axis_angle_to_quat, euler_to_quat, quat_equal, quat_mul, slerp
from prt.render import image, relight
from prt.render.background import Background
from prt.render.renderer import Renderer
from prt.sh import zonal


@pytest.mark.parametrize("turns", [1.0, 0.3, 2.5, -1.0])
def test_spin_is_constant_rate_about_the_axis(turns):
    axis = np.array([1.0, 2.0, 2.0]) / 3.0
    T = 24
    q = relight.spin_orientations(axis, T, turns)
    assert q.shape == (T, 4)
    for k in range(T):
        assert quat_equal(q[k], axis_angle_to_quat(axis, 2 * math.pi * turns * k / T), 1e-12)


def test_spin_composes_after_start():
    start = euler_to_quat([10.0, 20.0, 30.0])
    q = relight.spin_orientations([0, 1, 0], 8, start=start)
    assert quat_equal(q[0], start)
    assert quat_equal(q[2], quat_mul(axis_angle_to_quat([0, 1, 0], math.pi / 2), start), 1e-12)


def test_keys_pass_through_keys_and_slerp_between():
    keys = [euler_to_quat([0, 0, 0]), euler_to_quat([0, 90, 0]), euler_to_quat([40, 90, 10])]
    q = relight.key_orientations(keys, 9)  # key times: frames 0, 4, 8
    for f, k in ((0, 0), (4, 1), (8, 2)):
        assert quat_equal(q[f], keys[k], 1e-12)
    assert quat_equal(q[2], slerp(keys[0], keys[1], 0.5), 1e-12)
    assert quat_equal(q[7], slerp(keys[1], keys[2], 0.75), 1e-12)
    # constant angular velocity within a segment
    steps = [quat_angle(q[i], q[i + 1]) for i in range(4)]
    np.testing.assert_allclose(steps, steps[0], rtol=1e-9)
    np.testing.assert_allclose(steps[0], math.radians(90) / 4, rtol=1e-9)
    assert np.allclose(relight.key_orientations(keys[:1], 3), keys[0])


def test_crossfade_weights():
    w = relight.crossfade_weights(3, 9)
    np.testing.assert_allclose(w.sum(axis=1), 1.0)
    np.testing.assert_allclose(w[0], [1, 0, 0])
    np.testing.assert_allclose(w[4], [0, 1, 0])
    np.testing.assert_allclose(w[8], [0, 0, 1])
    np.testing.assert_allclose(w[1], [0.75, 0.25, 0])
    np.testing.assert_allclose(w[6], [0, 0.5, 0.5])
    assert np.all(relight.crossfade_weights(1, 4) == 1.0)
    np.testing.assert_allclose(relight.crossfade_weights(2, 1), [[1.0, 0.0]])


def test_blend_is_linear(rng):
    Ls = rng.standard_normal((3, 9, 3))
    np.testing.assert_allclose(relight.blend(Ls, [0.2, 0.0, 0.8]), 0.2 * Ls[0] + 0.8 * Ls[2])
    with pytest.raises(PrtError):
        relight.blend(Ls, [1.0, 0.0])


@pytest.mark.parametrize("text, axis", [("y", (0, 1, 0)), ("-x", (-1, 0, 0)),
                                        ("1,0,1", (1, 0, 1))])
def test_parse_axis(text, axis):
    np.testing.assert_array_equal(relight.parse_axis(text), axis)


@pytest.mark.parametrize("text", ["w", "0,0,0", "1,2", "nan,0,1"])
def test_parse_axis_errors(text):
    with pytest.raises(PrtError, match="axis must be x, y, z"):
        relight.parse_axis(text)


@pytest.mark.parametrize("bad", [0, -3, 2.5, "x"])
def test_frame_count_errors(bad):
    with pytest.raises(PrtError, match="frames must be a positive integer"):
        relight.crossfade_weights(2, bad)


def _small_renderer():
    v, f = unit_sphere(2)
    cam = Camera(origin=(0, 0, 3.0), target=(0, 0, 0), vfov=45.0, width=24, height=16)
    return Renderer(cam, v, f, unshadowed(v), (0.9, 0.6, 0.3), spp=4)


def _lobe(d, scale):
    """SH of a smooth lobe (the clamped cosine about d) times scale: (9, 3)."""
    c = zonal.directional(zonal.clamped_cosine(3), np.asarray(d, float) / np.linalg.norm(d))
    return np.outer(c, scale) + np.outer(np.eye(9)[0], [0.5, 0.5, 0.5])


def test_animate_frames_are_the_rotated_crossfaded_lighting(tmp_path):
    r = _small_renderer()
    lights = np.stack([_lobe([1, 1, 0], [1.0, 0.5, 0.2]), _lobe([0, 0, 1], [0.1, 0.4, 1.0])])
    T = 5
    q = relight.spin_orientations([0, 1, 0], T)
    w = relight.crossfade_weights(2, T)
    base = axis_angle_to_quat([1, 0, 0], 0.3)
    bg = Background("color", (0.2, 0.2, 0.2))
    anim = relight.animate(r, lights, q, w, tmp_path / "out", background=bg, exposure=0.5,
                           fps=20, base_rotation=base)
    assert [p.name for p in anim.frames] == [f"frame_{k:04d}.png" for k in range(T)]
    assert len(anim.shade_ms) == len(anim.image_ms) == len(anim.write_ms) == T
    assert anim.render_fps > 0 and anim.fps > 0
    for k in (0, 3):
        # Shading is linear in L, so the cross-faded frame equals the cross-fade of the
        # single-map frames, each rendered under R_k * base with D(R) L.
        R = quat_mul(q[k], base)
        a = r.frame(lights[0], rotation=R, background=bg).copy()
        b = r.frame(lights[1], rotation=R, background=bg).copy()
        expect = w[k, 0] * a + w[k, 1] * b
        # and the rotation went through the SH rotation matrix, not a re-projection
        D = sh.rotation_matrix(R, 3)
        direct = r.frame(D @ (w[k, 0] * lights[0] + w[k, 1] * lights[1]), background=bg)
        np.testing.assert_allclose(direct, expect, rtol=1e-5, atol=1e-6)
        frame = r.frame(relight.blend(lights, w[k]), rotation=R, background=bg)
        np.testing.assert_allclose(frame, expect, rtol=1e-5, atol=1e-6)
        # the PNG on disk is that frame, display-encoded (same computation, same bytes)
        np.testing.assert_array_equal(image.read_png(anim.frames[k]), image.to_display(frame, 0.5))
    with Image.open(anim.gif) as gif:
        assert gif.n_frames == T
        assert gif.info["duration"] == 50 and gif.info["loop"] == 0
    # frames differ: the lighting really moves
    assert not np.array_equal(image.read_png(anim.frames[0]), image.read_png(anim.frames[2]))


def test_animate_rejects_bad_arguments(tmp_path):
    r = _small_renderer()
    L = np.zeros((1, 9, 3))
    q = relight.spin_orientations([0, 1, 0], 2)
    with pytest.raises(PrtError, match="weights"):
        relight.animate(r, L, q, np.ones((3, 1)), tmp_path)
    with pytest.raises(PrtError, match="fps"):
        relight.animate(r, L, q, np.ones((2, 1)), tmp_path, fps=0)
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(PrtError, match="not a folder"):
        relight.animate(r, L, q, np.ones((2, 1)), f)


def test_a_rerun_without_gif_removes_the_old_one(tmp_path):
    r = _small_renderer()
    L = _lobe([0, 1, 0], [1.0, 1.0, 1.0])[None]
    q = relight.spin_orientations([0, 1, 0], 2)
    anim = relight.animate(r, L, q, np.ones((2, 1)), tmp_path, fps=10)
    assert anim.gif.is_file()
    relight.animate(r, L, q, np.ones((2, 1)), tmp_path, fps=10, gif=False)
    assert not (tmp_path / "animation.gif").exists()
    assert sorted(p.name for p in tmp_path.glob("frame_*.png")) == ["frame_0000.png",
                                                                  "frame_0001.png"]
