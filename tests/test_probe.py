"""Probe loading and validation (envydepth_usd.probe) on real image files
written into tmp_path, every bad input, and a real CC0 probe."""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest

from envydepth_usd import colour, imagefile, probe
from envydepth_usd.errors import EnvyDepthWarning, InputError, ProbeError


def _image(h=8, w=16, c=3, seed=0, lo=0.0, hi=4.0):
    return np.random.default_rng(seed).uniform(lo, hi, (h, w, c)).astype(np.float32)


def _oiio_write(path, pixels, names=None, attrs=None):
    """Write with OpenImageIO directly (an independent writer, any channels)."""
    import OpenImageIO as oiio

    h, w, c = pixels.shape
    spec = oiio.ImageSpec(w, h, c, oiio.FLOAT)
    if names:
        spec.channelnames = tuple(names)
    for k, v in (attrs or {}).items():
        spec.attribute(k, v)
    out = oiio.ImageOutput.create(str(path))
    assert out is not None and out.open(str(path), spec), oiio.geterror()
    assert out.write_image(np.ascontiguousarray(pixels)), out.geterror()
    out.close()


# --- good files ------------------------------------------------------------

def test_exr_round_trip_is_exact(tmp_path):
    rgb = _image()
    path = tmp_path / "probe.exr"
    imagefile.write_exr(path, rgb)
    p = probe.read_probe(path)
    np.testing.assert_array_equal(p.radiance, rgb)
    assert p.radiance.dtype == np.float32
    assert p.path == path
    assert p.source_colorspace == colour.WORKING_SPACE
    assert p.clamped_negative == 0
    assert (p.height, p.width) == (8, 16)


def test_write_probe_exr_round_trip(tmp_path):
    rgb = _image(seed=1)
    path = tmp_path / "out.exr"
    probe.write_probe_exr(path, rgb)
    p = probe.read_probe(str(path))
    np.testing.assert_array_equal(p.radiance, rgb)
    assert p.source_colorspace == colour.WORKING_SPACE


def test_hdr_file(tmp_path):
    # RGBE stores an 8-bit mantissa per channel and a shared exponent: dyadic
    # values with a common scale are exact.
    rgb = np.tile(np.array([[[1.0, 0.5, 0.25], [0.75, 0.125, 2.0]]], np.float32), (8, 8, 1))
    path = tmp_path / "probe.hdr"
    _oiio_write(path, rgb)
    p = probe.read_probe(path)
    np.testing.assert_array_equal(p.radiance, rgb)
    assert p.source_colorspace == colour.WORKING_SPACE  # OIIO tags .hdr lin_rec709_scene


def test_float_tiff_file(tmp_path):
    rgb = _image(seed=2)
    path = tmp_path / "probe.tif"
    _oiio_write(path, rgb)
    p = probe.read_probe(path)
    np.testing.assert_array_equal(p.radiance, rgb)
    assert p.source_colorspace == colour.DEFAULT_SOURCE_SPACE  # untagged


def test_one_channel_is_replicated_to_grey(tmp_path):
    grey = _image(c=1, seed=3)
    path = tmp_path / "grey.exr"
    _oiio_write(path, grey, names=["Y"])
    p = probe.read_probe(path)
    assert p.radiance.shape == (8, 16, 3)
    for k in range(3):
        np.testing.assert_array_equal(p.radiance[..., k], grey[..., 0])


def test_four_channels_drop_alpha(tmp_path):
    rgba = _image(c=4, seed=4)
    path = tmp_path / "rgba.exr"
    _oiio_write(path, rgba, names=["R", "G", "B", "A"])
    p = probe.read_probe(path)
    np.testing.assert_array_equal(p.radiance, rgba[..., :3])


def test_extra_channels_are_picked_by_name(tmp_path):
    data = _image(c=5, seed=5)  # stored as Z, R, G, B, A
    path = tmp_path / "zrgba.exr"
    _oiio_write(path, data, names=["Z", "R", "G", "B", "A"])
    p = probe.read_probe(path)
    np.testing.assert_array_equal(p.radiance, data[..., 1:4])


def test_probe_properties():
    p = probe.probe_from_array(_image(h=16, w=32))
    assert p.path is None
    assert p.solid_angles.shape == (16, 32)
    assert p.solid_angles.sum() == pytest.approx(4 * np.pi, rel=1e-12)
    assert p.directions.shape == (16, 32, 3)
    np.testing.assert_allclose(np.linalg.norm(p.directions, axis=-1), 1.0)
    # Centre of the image looks along +Z, the top row is near +Y.
    assert p.directions[8, 16, 2] > 0.99 and p.directions[0, 0, 1] > 0.99


def test_probe_is_frozen_and_read_only():
    p = probe.probe_from_array(_image())
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.radiance = np.zeros((8, 16, 3), np.float32)
    with pytest.raises(ValueError):
        p.radiance[0, 0, 0] = 1.0


def test_probe_from_array_copies_and_converts():
    rgb = _image(seed=6, lo=0.6, hi=1.0)  # unsaturated: inside Rec.709
    before = rgb.copy()
    p = probe.probe_from_array(rgb, source_colorspace="ACEScg")
    np.testing.assert_array_equal(rgb, before)
    assert p.source_colorspace == "ACEScg"
    np.testing.assert_array_equal(p.radiance, np.maximum(colour.to_working(rgb, "ACEScg"), 0))
    grey = probe.probe_from_array(rgb[..., 0])
    np.testing.assert_array_equal(grey.radiance[..., 2], rgb[..., 0])


# --- colour spaces ---------------------------------------------------------

def _acescg_file(tmp_path):
    # Mild colours: inside Rec.709 after conversion, so nothing is clamped.
    rgb = _image(seed=7, lo=0.6, hi=1.0)
    path = tmp_path / "acescg.exr"
    imagefile.write_exr(path, rgb, colorspace="ACEScg")
    assert imagefile.read_image(path)[1]["oiio:ColorSpace"] in ("ACEScg", "lin_ap1_scene")
    return rgb, path


def test_colorspace_from_metadata_converts(tmp_path):
    rgb, path = _acescg_file(tmp_path)
    p = probe.read_probe(path)
    assert p.source_colorspace == "ACEScg"
    assert p.clamped_negative == 0
    np.testing.assert_array_equal(p.radiance, colour.to_working(rgb, "ACEScg"))
    assert not np.allclose(p.radiance, rgb, atol=1e-2)  # it really was converted


def test_explicit_colorspace_overrides_metadata(tmp_path):
    rgb, path = _acescg_file(tmp_path)
    p = probe.read_probe(path, colorspace="lin_srgb")
    assert p.source_colorspace == colour.WORKING_SPACE
    np.testing.assert_array_equal(p.radiance, rgb)


def test_unknown_colorspace_argument_raises_input_error(tmp_path):
    path = tmp_path / "p.exr"
    imagefile.write_exr(path, _image())
    with pytest.raises(InputError) as err:
        probe.read_probe(path, colorspace="not_a_space")
    assert "not_a_space" in str(err.value) and "probe_colorspace" in str(err.value)
    with pytest.raises(InputError, match="not_a_space"):
        probe.probe_from_array(_image(), source_colorspace="not_a_space")


def _fake_metadata(monkeypatch, **meta):
    """Make read_image report the given metadata (OIIO itself drops or
    rewrites unknown oiio:ColorSpace values when writing)."""
    real = imagefile.read_image

    def read_image(path):
        pixels, m = real(path)
        m = {k: v for k, v in m.items() if k not in ("oiio:ColorSpace", "colorInteropID")}
        m.update(meta)
        return pixels, m

    monkeypatch.setattr(probe.imagefile, "read_image", read_image)


@pytest.mark.parametrize("generic", ["Linear", "linear", "scene_linear"])
def test_generic_linear_metadata_means_working_space(tmp_path, monkeypatch, generic):
    rgb = _image(seed=8)
    path = tmp_path / "p.exr"
    imagefile.write_exr(path, rgb)
    _fake_metadata(monkeypatch, **{"oiio:ColorSpace": generic})
    p = probe.read_probe(path)
    assert p.source_colorspace == colour.WORKING_SPACE  # not the ACEScg role
    np.testing.assert_array_equal(p.radiance, rgb)


def test_unknown_metadata_falls_back_with_warning(tmp_path, monkeypatch):
    rgb = _image(seed=9)
    path = tmp_path / "p.exr"
    imagefile.write_exr(path, rgb)
    _fake_metadata(monkeypatch, **{"oiio:ColorSpace": "WeirdCam Log"})
    with pytest.warns(EnvyDepthWarning, match="WeirdCam Log"):
        p = probe.read_probe(path)
    assert p.source_colorspace == colour.DEFAULT_SOURCE_SPACE
    np.testing.assert_array_equal(p.radiance, rgb)


def test_interop_id_metadata_is_used(tmp_path, monkeypatch):
    rgb = _image(seed=10, lo=0.6, hi=1.0)
    path = tmp_path / "p.exr"
    imagefile.write_exr(path, rgb)
    _fake_metadata(monkeypatch, colorInteropID="lin_ap1_scene")
    assert probe.read_probe(path).source_colorspace == "ACEScg"


# --- bad files -------------------------------------------------------------

def test_missing_file(tmp_path):
    path = tmp_path / "nowhere.exr"
    with pytest.raises(ProbeError) as err:
        probe.read_probe(path)
    assert str(path) in str(err.value) and "not found" in str(err.value)
    assert err.value.where == str(path)


def test_random_bytes_named_exr(tmp_path):
    path = tmp_path / "noise.exr"
    path.write_bytes(np.random.default_rng(11).bytes(4096))
    with pytest.raises(ProbeError) as err:
        probe.read_probe(path)
    assert str(path) in str(err.value)


def test_truncated_exr(tmp_path):
    full = tmp_path / "full.exr"
    imagefile.write_exr(full, _image(h=64, w=128, seed=12))
    data = full.read_bytes()
    path = tmp_path / "truncated.exr"
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(ProbeError) as err:
        probe.read_probe(path)
    assert str(path) in str(err.value) and "corrupt" in str(err.value)


def test_two_channels(tmp_path):
    path = tmp_path / "ya.exr"
    _oiio_write(path, _image(c=2), names=["Y", "A"])
    with pytest.raises(ProbeError, match="2 channels"):
        probe.read_probe(path)


def test_not_two_to_one_file(tmp_path):
    path = tmp_path / "wide.exr"
    imagefile.write_exr(path, _image(h=70, w=100))
    with pytest.raises(ProbeError) as err:
        probe.read_probe(path)
    msg = str(err.value)
    assert "100x70" in msg and "2:1" in msg and str(path) in msg


def test_not_two_to_one_array():
    with pytest.raises(ProbeError) as err:
        probe.probe_from_array(np.zeros((700, 1000, 3), np.float32))
    msg = str(err.value)
    assert msg.startswith("probe array: ") and "1000x700" in msg and "2:1" in msg
    with pytest.raises(ProbeError, match="16x16"):
        probe.probe_from_array(np.zeros((16, 16, 3), np.float32))


def test_too_small():
    with pytest.raises(ProbeError, match="4x2"):
        probe.probe_from_array(np.ones((2, 4, 3), np.float32))
    assert probe.probe_from_array(np.ones((4, 8, 3), np.float32)).width == 8


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_pixels(tmp_path, bad):
    rgb = _image(seed=13)
    rgb[3, 5, 1] = bad
    rgb[6, 2, 0] = bad
    rgb[6, 2, 2] = bad  # same pixel: counted once
    path = tmp_path / "bad.exr"
    imagefile.write_exr(path, rgb)
    with pytest.raises(ProbeError) as err:
        probe.read_probe(path)
    msg = str(err.value)
    assert "2 pixel(s)" in msg and "row 3, column 5" in msg
    assert "--fixnan" in msg and str(path) in msg


def test_negative_pixels_are_clamped_with_warning(tmp_path):
    rgb = _image(seed=14, lo=0.5, hi=1.0)
    rgb[1, 2] = [-0.25, 0.5, 0.5]
    rgb[4, 7, 2] = -1.5
    path = tmp_path / "neg.exr"
    imagefile.write_exr(path, rgb)
    with pytest.warns(EnvyDepthWarning) as record:
        p = probe.read_probe(path)
    msg = str(record[0].message)
    assert "2 pixel(s)" in msg and "-1.5" in msg and str(path) in msg
    assert record[0].filename == __file__  # points at the caller
    assert p.clamped_negative == 2
    assert p.radiance.min() == 0.0
    expected = np.maximum(rgb, 0.0)
    np.testing.assert_array_equal(p.radiance, expected)


def test_out_of_gamut_after_conversion_is_clamped_with_warning():
    rgb = np.full((4, 8, 3), 0.5, np.float32)
    rgb[2, 3] = [0.0, 1.0, 0.0]  # ACEScg green: R, B < 0 in Rec.709
    with pytest.warns(EnvyDepthWarning, match="1 pixel"):
        p = probe.probe_from_array(rgb, source_colorspace="ACEScg")
    assert p.clamped_negative == 1
    expected = colour.to_working(rgb[2:3, 3:4], "ACEScg")[0, 0]
    np.testing.assert_array_equal(p.radiance[2, 3], np.maximum(expected, 0.0))
    assert p.radiance[2, 3, 0] == 0.0 and p.radiance[2, 3, 1] > 1.0


def test_compression_noise_negatives_are_clamped_silently():
    rgb = _image(seed=15, lo=0.5, hi=1.0)
    rgb[0, 0, 0] = -1e-3  # far below 5 % of the mean luminance (~0.75)
    with warnings.catch_warnings():
        warnings.simplefilter("error", EnvyDepthWarning)
        p = probe.probe_from_array(rgb)
    assert p.clamped_negative == 1 and p.radiance[0, 0, 0] == 0.0


def test_nearly_black_with_negative_warns():
    rgb = np.zeros((4, 8, 3), np.float32)
    rgb[0, 0, 0] = -1e-3
    rgb[1, 1, 1] = 1e-6            # mean luminance ~1e-8: -1e-3 is more than noise
    with pytest.warns(EnvyDepthWarning, match="1 pixel"):
        probe.probe_from_array(rgb)


@pytest.mark.parametrize("value", [0.0, -1e-3])
def test_black_probe_is_refused(value):
    rgb = np.full((4, 8, 3), value, np.float32)
    with pytest.raises(ProbeError, match="black"):
        probe.probe_from_array(rgb)


def test_too_bright_pixel_is_refused():
    rgb = np.full((4, 8, 3), 0.5, np.float32)
    rgb[2, 5, 1] = 3e38
    with pytest.raises(ProbeError, match=r"3e\+38 \(first at row 2, column 5\)"):
        probe.probe_from_array(rgb)
    rgb[2, 5, 1] = probe.MAX_RADIANCE       # the limit itself is accepted
    assert probe.probe_from_array(rgb).radiance.max() > 0


# --- a real probe ----------------------------------------------------------

def test_real_courtyard_probe(courtyard_exr):
    p = probe.read_probe(courtyard_exr)
    assert p.radiance.shape == (512, 1024, 3)
    assert np.all(np.isfinite(p.radiance)) and p.radiance.min() >= 0.0
    assert p.source_colorspace == colour.WORKING_SPACE
    # DWAB ringing leaves ~1e3 tiny negatives (>= -0.0032): clamped silently.
    assert 0 < p.clamped_negative < 5000
    mean_y = float(colour.luminance(p.radiance).mean())
    assert 0.3 < mean_y < 0.8  # measured 0.539
    preview = colour.tonemapped_preview(p.radiance, solid_angle=p.solid_angles)
    assert preview.shape == (512, 1024, 3) and preview.dtype == np.uint8
    assert 20 < preview.mean() < 235
