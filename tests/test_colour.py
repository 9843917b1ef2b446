"""Colour management and tone mapping (envydepth_usd.colour) against
independent truth: published matrices and coefficients, closed forms."""

from __future__ import annotations

import numpy as np
import pytest

from envydepth_usd import colour, latlong
from envydepth_usd.errors import InputError

#: ACEScg (AP1, D60) -> linear Rec.709 (D65) with Bradford adaptation, as
#: published (e.g. colour-science, the ACES "ACEScg to sRGB" matrix), 5 digits.
AP1_TO_REC709 = np.array([[1.70505, -0.62179, -0.08326],
                          [-0.13026, 1.14080, -0.01055],
                          [-0.02400, -0.12897, 1.15297]])


@pytest.fixture
def fresh_config(monkeypatch):
    """Clear the config cache around a test that changes $OCIO."""
    colour.get_config.cache_clear()
    yield monkeypatch
    monkeypatch.undo()
    colour.get_config.cache_clear()


# --- names -----------------------------------------------------------------

@pytest.mark.parametrize("name, canonical", [
    ("lin_srgb", colour.WORKING_SPACE),
    ("lin_rec709_scene", colour.WORKING_SPACE),
    ("Linear Rec.709 (sRGB)", colour.WORKING_SPACE),
    ("ACEScg", "ACEScg"),
    ("acescg", "ACEScg"),
    ("lin_ap1_scene", "ACEScg"),
    ("ACES - ACES2065-1", "ACES2065-1"),
])
def test_resolve_colorspace_names_and_aliases(name, canonical):
    assert colour.resolve_colorspace(name) == canonical


def test_resolve_unknown_colorspace_names_value_field_and_examples():
    with pytest.raises(InputError) as err:
        colour.resolve_colorspace("lin_sRGB_typo", where="probe_colorspace")
    msg = str(err.value)
    assert "lin_sRGB_typo" in msg
    assert msg.startswith("probe_colorspace: ")
    assert "ACEScg" in msg and colour.WORKING_SPACE in msg


def test_working_and_default_spaces_are_in_the_config():
    assert colour.resolve_colorspace(colour.WORKING_SPACE) == colour.WORKING_SPACE
    assert colour.resolve_colorspace(colour.DEFAULT_SOURCE_SPACE) == colour.DEFAULT_SOURCE_SPACE


# --- conversions -----------------------------------------------------------

def test_acescg_round_trip_through_working_space():
    rgb = np.random.default_rng(1).uniform(0.0, 4.0, (16, 32, 3)).astype(np.float32)
    working = colour.to_working(rgb, "ACEScg")
    back = colour.convert(working, colour.WORKING_SPACE, "ACEScg")
    np.testing.assert_allclose(back, rgb, atol=1e-5)


def test_acescg_to_working_matches_published_matrix():
    rgb = np.random.default_rng(2).uniform(0.0, 1.0, (4, 8, 3)).astype(np.float32)
    expected = rgb.astype(np.float64) @ AP1_TO_REC709.T
    np.testing.assert_allclose(colour.to_working(rgb, "ACEScg"), expected, atol=5e-5)


def test_to_working_never_mutates_and_returns_a_copy():
    rgb = np.random.default_rng(3).uniform(0.0, 1.0, (4, 8, 3)).astype(np.float32)
    before = rgb.copy()
    out = colour.to_working(rgb, "ACEScg")
    np.testing.assert_array_equal(rgb, before)
    same = colour.to_working(rgb, "lin_srgb")  # already the working space
    np.testing.assert_array_equal(same, rgb)
    assert same is not rgb and not np.shares_memory(same, rgb)
    assert out.dtype == np.float32 and out.shape == rgb.shape


def test_to_working_accepts_non_contiguous_float64():
    rgb = np.random.default_rng(4).uniform(0.0, 1.0, (8, 8, 3))[:, ::2]
    out = colour.to_working(rgb, "ACEScg")
    np.testing.assert_allclose(out, rgb @ AP1_TO_REC709.T, atol=5e-5)


# --- luminance -------------------------------------------------------------

def test_luminance_weights_are_rec709():
    w = colour.luminance_weights()
    assert w.shape == (3,)
    assert w.sum() == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(w, [0.2126, 0.7152, 0.0722], atol=1e-3)


def test_luminance_weights_of_acescg_are_ap1_y_row():
    # Y row of the published AP1 -> XYZ (D60) matrix: 0.2722, 0.6741, 0.0537;
    # adaptation to D65 moves it by under 0.01.
    w = colour.luminance_weights("ACEScg")
    assert w.sum() == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(w, [0.2722, 0.6741, 0.0537], atol=1e-2)


def test_luminance_of_primaries_and_white():
    rgb = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1], [2, 2, 2]], np.float32)
    np.testing.assert_allclose(colour.luminance(rgb), [0.2126, 0.7152, 0.0722, 1.0, 2.0],
                               atol=1e-3)
    assert colour.luminance(np.zeros((2, 3, 3))).shape == (2, 3)


# --- tone mapping ----------------------------------------------------------

@pytest.mark.parametrize("y", [0.01, 1.0, 250.0])
@pytest.mark.parametrize("key", [0.18, 0.5])
def test_reinhard_constant_image_maps_to_key_over_one_plus_key(y, key):
    img = np.full((8, 16, 3), y, np.float32)  # grey: luminance y
    out = colour.reinhard_tonemap(img, key=key)
    # Lw_bar = delta + y, so Lm = key y / (y + 1e-6): key to ~1e-4 relative.
    np.testing.assert_allclose(out, key / (1.0 + key), rtol=2e-4)


def test_reinhard_white_point_formula_and_burn_out():
    img = np.full((4, 8, 3), 3.0, np.float32)
    key, white = 0.18, 0.5
    lm = key  # constant image: Lm = key
    expected = lm * (1.0 + lm / white ** 2) / (1.0 + lm)
    np.testing.assert_allclose(colour.reinhard_tonemap(img, key=key, white=white), expected,
                               rtol=1e-5)
    # Lm == white maps to exactly 1.
    np.testing.assert_allclose(colour.reinhard_tonemap(img, key=0.5, white=0.5), 1.0, rtol=1e-5)


def test_reinhard_keeps_chromaticity_and_zero_stays_zero():
    img = np.zeros((4, 8, 3), np.float32)
    img[0, 0] = [2.0, 1.0, 0.5]
    img[1, 1] = [0.1, 0.2, 0.3]
    out = colour.reinhard_tonemap(img)
    np.testing.assert_allclose(out[0, 0] / out[0, 0, 0], [1.0, 0.5, 0.25], rtol=1e-5)
    np.testing.assert_allclose(out[1, 1] / out[1, 1, 2], [1 / 3, 2 / 3, 1.0], rtol=1e-5)
    assert np.all(out[2:] == 0.0)
    assert np.all(np.isfinite(out))


def test_log_average_weighted_by_solid_angle():
    h, w = 16, 32
    y = np.full((h, w), 0.1)
    y[0] = 100.0  # bright top row: large in pixels, tiny in solid angle
    sa = latlong.pixel_solid_angles(h, w)
    by_hand = np.exp(np.sum(sa * np.log(1e-6 + y)) / np.sum(sa))
    assert colour.log_average_luminance(y, sa) == pytest.approx(by_hand, rel=1e-12)
    plain = np.exp(np.mean(np.log(1e-6 + y)))
    assert colour.log_average_luminance(y) == pytest.approx(plain, rel=1e-12)
    assert colour.log_average_luminance(y, sa) < plain  # the pole counts less


def test_reinhard_uses_solid_angle_weighting():
    h, w = 16, 32
    img = np.full((h, w, 3), 0.1, np.float32)
    img[0] = 100.0
    sa = latlong.pixel_solid_angles(h, w)
    lw_bar = colour.log_average_luminance(colour.luminance(img), sa)
    lm = 0.18 / lw_bar * 0.1
    out = colour.reinhard_tonemap(img, solid_angle=sa)
    np.testing.assert_allclose(out[h // 2, 0], lm / (1 + lm), rtol=1e-4)


# --- display ---------------------------------------------------------------

def test_display_encode_is_the_srgb_curve():
    lin = np.array([[[0.0, 1.0, 0.5], [0.0031308, 0.18, 0.01],
                     [-0.5, 7.0, 0.2]]], np.float32)

    def srgb(x):  # IEC 61966-2-1
        x = np.clip(x, 0, 1)
        return np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1 / 2.4) - 0.055)

    out = colour.display_encode(lin)
    assert out.dtype == np.uint8 and out.shape == lin.shape
    np.testing.assert_array_equal(out, np.rint(srgb(lin.astype(np.float64)) * 255))
    assert out[0, 1].tolist() == [10, 118, 25]  # 0.04045, 0.4614, 0.0998 of 255
    assert out[0, 0].tolist() == [0, 255, 188]


def test_tonemapped_preview_shape_dtype_and_exposure():
    rng = np.random.default_rng(5)
    img = rng.lognormal(0.0, 2.0, (32, 64, 3)).astype(np.float32)
    sa = latlong.pixel_solid_angles(32, 64)
    out = colour.tonemapped_preview(img, solid_angle=sa)
    assert out.dtype == np.uint8 and out.shape == (32, 64, 3)
    brighter = colour.tonemapped_preview(img, exposure=1.0, solid_angle=sa)
    darker = colour.tonemapped_preview(img, exposure=-1.0, solid_angle=sa)
    assert darker.mean() < out.mean() < brighter.mean()
    # A constant grey image shows the key's display value: sRGB(0.18 / 1.18).
    grey = colour.tonemapped_preview(np.full((4, 8, 3), 9.0, np.float32))
    assert np.all(grey == round((1.055 * (0.18 / 1.18) ** (1 / 2.4) - 0.055) * 255))


def test_tonemap_does_not_mutate_input():
    img = np.random.default_rng(6).uniform(0, 5, (8, 16, 3)).astype(np.float32)
    before = img.copy()
    colour.tonemapped_preview(img, exposure=2.0)
    colour.reinhard_tonemap(img, white=2.0)
    np.testing.assert_array_equal(img, before)


# --- $OCIO -----------------------------------------------------------------

def test_default_config_is_the_builtin_studio_config(fresh_config):
    fresh_config.delenv("OCIO", raising=False)
    assert "studio-config" in colour.get_config().getName()
    assert colour.get_config() is colour.get_config()  # cached


def test_bad_ocio_file_raises_input_error_naming_it(fresh_config, tmp_path):
    bad = tmp_path / "broken.ocio"
    bad.write_text("this is: [not an OCIO config\n")
    fresh_config.setenv("OCIO", str(bad))
    with pytest.raises(InputError) as err:
        colour.get_config()
    assert "$OCIO" in str(err.value) and str(bad) in str(err.value)


def test_missing_ocio_file_raises_input_error(fresh_config, tmp_path):
    missing = tmp_path / "nope.ocio"
    fresh_config.setenv("OCIO", str(missing))
    with pytest.raises(InputError, match="nope.ocio"):
        colour.resolve_colorspace("ACEScg")


def test_ocio_file_is_used(fresh_config, tmp_path):
    import PyOpenColorIO as ocio

    cfg = ocio.Config.CreateFromBuiltinConfig("studio-config-latest")
    cfg.setName("envydepth test config")
    path = tmp_path / "config.ocio"
    path.write_text(cfg.serialize())
    fresh_config.setenv("OCIO", str(path))
    assert colour.get_config().getName() == "envydepth test config"
    rgb = np.full((2, 4, 3), 0.5, np.float32)
    np.testing.assert_allclose(colour.to_working(rgb, "ACEScg"),
                               rgb @ AP1_TO_REC709.T, atol=5e-5)
