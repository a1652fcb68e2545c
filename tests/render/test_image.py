"""prt.render.image: sRGB, exposure, tone maps, dithering and atomic PNG/EXR output."""

import math

import numpy as np
import pytest

from prt.errors import PrtError
from prt.render import image


def _flat(value, h=2, w=3):
    return np.full((h, w, 3), value, np.float32)


def test_srgb_reference_values():
    # IEC 61966-2-1: the two pieces meet at linear 0.0031308 / encoded 0.04045; mid grey
    # 0.5 encodes to 1.055 * 0.5**(1/2.4) - 0.055 = 0.735357, 0.18 to 0.461356.
    np.testing.assert_allclose(image.encode_srgb([0.0, 0.0031308, 0.18, 0.5, 1.0]),
                               [0.0, 0.040449936, 0.461356, 0.735357, 1.0], atol=2e-6)
    x = np.linspace(0, 1, 1001)
    np.testing.assert_allclose(image.decode_srgb(image.encode_srgb(x)), x, atol=1e-12)


def test_to_display_codes():
    # Codes are round(255 * srgb(2**exposure * x)), clipped: 0.25 at +1 stop -> 0.5 ->
    # 187.52 -> 188; 0.18 -> 117.65 -> 118; negatives -> 0; above 1 -> 255.
    assert image.to_display(_flat(0.25), exposure=1.0)[0, 0, 0] == 188
    assert image.to_display(_flat(0.18))[0, 0, 0] == 118
    assert image.to_display(_flat(-1.0))[0, 0, 0] == 0
    assert image.to_display(_flat(7.0))[0, 0, 0] == 255
    assert image.to_display(_flat(1.0), exposure=-1.0)[1, 2, 2] == 188


def test_every_code_round_trips():
    # Decoding each 8-bit code to linear and encoding again returns the same code.
    codes = np.arange(256, dtype=np.float64)
    lin = image.decode_srgb(codes / 255.0).astype(np.float32).reshape(1, 256, 1)
    out = image.to_display(np.repeat(lin, 3, axis=2))
    np.testing.assert_array_equal(out[0, :, 0], codes.astype(np.uint8))


def test_reinhard_and_aces_closed_forms():
    x = np.array([0.0, 0.1, 1.0, 3.0])
    img = np.repeat(x[None, :, None], 3, axis=2).astype(np.float32)
    np.testing.assert_allclose(image.tonemap(img, tonemap="reinhard")[0, :, 0], x / (1 + x),
                               rtol=1e-6)
    # Both ACES matrices have unit row sums, so grey input stays grey and the result is
    # the rational curve itself (clipped to [0, 1]).
    a = x * (x + 0.0245786) - 0.000090537
    b = x * (0.983729 * x + 0.4329510) + 0.238081
    aces = image.tonemap(img, tonemap="aces")
    np.testing.assert_allclose(aces[0, :, 0], np.clip(a / b, 0, 1), atol=2e-5)
    np.testing.assert_allclose(aces[..., 0], aces[..., 2], atol=2e-5)
    big = image.tonemap(_flat(1e4), tonemap="aces")
    assert np.all(big == 1.0)
    # A saturated red stays red-dominant and in range.
    red = image.tonemap(np.array([[[4.0, 0.1, 0.1]]], np.float32), tonemap="aces")
    assert red[0, 0, 0] > red[0, 0, 1] and 0.0 <= red.min() and red.max() <= 1.0


def test_exposure_is_in_stops():
    img = _flat(0.2)
    np.testing.assert_allclose(image.tonemap(img, exposure=-2.0), 0.05, rtol=1e-6)


def test_dither_is_unbiased_seeded_and_within_one_code():
    # A flat value between two codes: the plain result is one code everywhere, the
    # dithered mean over 64x64x3 samples matches 255*srgb(x) (TPDF noise has sd 0.41
    # codes, so the mean's sd is 0.41/sqrt(12288) = 0.004; allow 0.02).
    x = float(image.decode_srgb(100.3 / 255.0))
    img = _flat(x, 64, 64)
    plain = image.to_display(img)
    assert np.all(plain == 100)
    d1 = image.to_display(img, dither=True, seed=3)
    d2 = image.to_display(img, dither=True, seed=3)
    np.testing.assert_array_equal(d1, d2)
    assert not np.array_equal(d1, image.to_display(img, dither=True, seed=4))
    assert abs(d1.mean() - 100.3) < 0.02
    assert d1.min() >= 99 and d1.max() <= 102


def test_display_kernel_matches_py_func(rng):
    img = (rng.random((3, 4, 3)) * 3).astype(np.float32)
    noise = (rng.random((3, 4, 3)) - 0.5).astype(np.float32)
    for mode in range(3):
        a = np.empty((3, 4, 3), np.uint8)
        b = np.empty((3, 4, 3), np.uint8)
        image._display_kernel(img, 0.7, mode, image._ACES_IN, image._ACES_OUT, noise, a)
        image._display_kernel.py_func(img, 0.7, mode, image._ACES_IN, image._ACES_OUT, noise, b)
        np.testing.assert_array_equal(a, b)
        c = np.empty((3, 4, 3))
        d = np.empty((3, 4, 3))
        image._tonemap_kernel(img, 0.7, mode, image._ACES_IN, image._ACES_OUT, c)
        image._tonemap_kernel.py_func(img, 0.7, mode, image._ACES_IN, image._ACES_OUT, d)
        # Under NEP 50 the interpreted float32 * float product stays float32 while the
        # compiled one is float64, so they agree to float32 rounding only.
        np.testing.assert_allclose(c, d, rtol=1e-6)


def test_png_round_trip_is_atomic(tmp_path, rng):
    px = rng.integers(0, 256, (5, 7, 3)).astype(np.uint8)
    path = tmp_path / "sub" / "a.png"
    image.write_png(path, px)
    np.testing.assert_array_equal(image.read_png(path), px)
    assert sorted(p.name for p in path.parent.iterdir()) == ["a.png"]  # no temp left
    rgba = np.concatenate([px, np.full((5, 7, 1), 128, np.uint8)], axis=2)
    image.write_png(tmp_path / "b.png", rgba)
    np.testing.assert_array_equal(image.read_png(tmp_path / "b.png"), px)


def test_exr_is_linear_and_unscaled(tmp_path, rng):
    from prt.io import exr

    img = (rng.random((4, 6, 3)) * 10).astype(np.float32)
    image.save(tmp_path / "x.exr", img, exposure=3.0, tonemap="aces")  # ignored for EXR
    np.testing.assert_array_equal(exr.read(tmp_path / "x.exr").pixels, img)


def test_save_png_applies_display_encoding(tmp_path):
    image.save(tmp_path / "x.PNG", _flat(0.25), exposure=1.0)
    assert image.read_png(tmp_path / "x.PNG")[0, 0, 0] == 188


@pytest.mark.parametrize("call, match", [
    (lambda: image.to_display(np.zeros((2, 2)), 0.0), "shape"),
    (lambda: image.to_display(np.zeros((2, 2, 3), np.uint8)), "floating"),
    (lambda: image.to_display(_flat(math.nan)), "NaN"),
    (lambda: image.to_display(_flat(1.0), tonemap="filmic"), "tone map"),
    (lambda: image.to_display(_flat(1.0), exposure="bright"), "exposure"),
    (lambda: image.to_display(_flat(1.0), exposure=math.inf), "exposure"),
    (lambda: image.write_png("/tmp/never.png", np.zeros((2, 2, 3))), "uint8"),
    (lambda: image.save("/tmp/never.jpg", _flat(1.0)), "must end in"),
    (lambda: image.read_png("/nonexistent/x.png"), "cannot read"),
])
def test_bad_input(call, match):
    with pytest.raises(PrtError, match=match):
        call()


def test_unwritable_png(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(PrtError, match="cannot write .*a.png.*is a file"):
        image.write_png(blocker / "a.png", np.zeros((2, 2, 3), np.uint8))


@pytest.mark.parametrize("tm", image.TONEMAPS)
def test_negative_radiance_is_clamped_before_tone_mapping(tm):
    # SH ringing can give negative radiance; it displays as 0 in that channel and does not
    # leak into the others (ACES mixes channels and its curve is positive for v < 0).
    img = np.array([[[0.5, 0.0, -0.3], [-2.0, -1.0, -0.1]]], np.float32)
    clamped = np.maximum(img, 0.0)
    np.testing.assert_array_equal(image.to_display(img, tonemap=tm),
                                  image.to_display(clamped, tonemap=tm))
    assert np.all(image.to_display(img, tonemap=tm)[0, 1] == 0)


def test_scalar_helpers_match_py_func():
    for x in (0.0, 0.002, 0.0031308, 0.01, 0.5, 1.0):
        assert image._srgb(x) == pytest.approx(image._srgb.py_func(x), rel=1e-15)
    for v in (0.0, 0.05, 1.0, 10.0):
        assert image._aces_curve(v) == pytest.approx(image._aces_curve.py_func(v), rel=1e-15)
    for x in (-1.0, 0.3, 2.0):
        assert image._clip01(x) == image._clip01.py_func(x)
    for mode in range(3):
        a, b = np.empty(3), np.empty(3)
        image._tonemap_pixel(0.7, -0.1, 3.0, mode, image._ACES_IN, image._ACES_OUT, a)
        image._tonemap_pixel.py_func(0.7, -0.1, 3.0, mode, image._ACES_IN, image._ACES_OUT, b)
        np.testing.assert_allclose(a, b, rtol=1e-15)


def test_alpha_unpremultiplies_and_adds_a_channel():
    # premultiplied 0.5 * 0.5 at coverage 0.5 -> colour 0.5 -> code 188, alpha 128
    img = np.zeros((1, 3, 3), np.float32)
    img[0, 0] = 0.25
    img[0, 1] = 0.5
    alpha = np.array([[0.5, 1.0, 0.0]])
    out = image.to_display(img, alpha=alpha)
    assert out.shape == (1, 3, 4)
    np.testing.assert_array_equal(out[0, :, 3], [128, 255, 0])
    np.testing.assert_array_equal(out[0, :2, :3], 188)
    assert np.all(out[0, 2] == 0)
    with pytest.raises(PrtError, match="alpha"):
        image.to_display(img, alpha=np.ones((2, 2)))
    with pytest.raises(PrtError, match="RGB only"):
        image.save("/tmp/never.exr", img, alpha=alpha)
