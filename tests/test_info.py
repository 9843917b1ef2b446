"""``envydepth info`` reads only what it prints: the VPLs' count and total
power from the points and intensities alone (usd/read.py), the other
representation from a second stage on the same layer (usd/read_emissive.py),
the textures' resolution from their OpenEXR headers (exrheader.py). Each
against the full reading it replaces."""

from __future__ import annotations

import math
import shutil

import numpy as np
import pytest

import envydepth_usd.usd  # noqa: F401  (registers the schema before any stage)
from envydepth_usd.errors import InputError
from envydepth_usd.exrheader import exr_size
from envydepth_usd.imagefile import image_size, write_exr, write_png
from envydepth_usd.resources import sample_annotations
from envydepth_usd.usd import describe_stage, read_stage, write_stage
from envydepth_usd.usd import read
from envydepth_usd.usd.read_emissive import composed_with, selected_representation

from pxr import Sdf, Usd  # noqa: E402

import test_usd_stage as base

SAMPLE = sample_annotations("room").parent / "room_256.usdc"


@pytest.fixture
def sample(tmp_path):
    """The bundled stage (both representations, five layers) and its textures, copied."""
    for f in SAMPLE.parent.glob("room_256*"):
        shutil.copy(f, tmp_path / f.name)
    return tmp_path / SAMPLE.name


@pytest.fixture
def text_stage(tmp_path):
    return write_stage(base.make_recon(tmp_path), tmp_path / "s.usda")


def _layer_prims(path):
    """The stage (held: its prims expire with it), its path and its layer prims."""
    stage, path = read._open(path)
    return stage, path, list(stage.GetPrimAtPath("/EnvyDepth/Layers").GetChildren())


@pytest.mark.parametrize("numpy_from", [1, read._NUMPY_FROM], ids=["numpy", "python"])
def test_totals_are_the_vpl_sets_count_and_power(sample, text_stage, monkeypatch, numpy_from):
    monkeypatch.setattr(read, "_NUMPY_FROM", numpy_from)
    rel = 1e-13 if numpy_from == 1 else 0.0       # Python's loop: numpy's axis-0 sums, bit for bit
    for stage in (sample, text_stage):
        contents = read_stage(stage)
        _held, path, prims = _layer_prims(stage)
        assert len(prims) == len(contents.layers) >= 2
        for prim, vpls in zip(prims, contents.layers.values()):
            totals = read._vpl_totals(prim, path)
            assert totals.count == len(vpls) > 0
            assert totals.power == pytest.approx(tuple(vpls.total_power().tolist()), rel=rel,
                                                 abs=0.0)
        text = describe_stage(stage)
        for name, vpls in contents.layers.items():
            assert f"    {name} [" in text and f"VPLs {len(vpls)}, " in text
            assert read._triple(vpls.total_power()) in text


def _edit(path, old, new):
    text = path.read_text(encoding="utf-8")
    assert old in text
    path.write_text(text.replace(old, new, 1), encoding="utf-8")


def test_a_non_finite_intensity_is_an_input_error(text_stage):
    text = text_stage.read_text(encoding="utf-8")
    start = text.index("primvars:envydepth:radiantIntensity = [(") + len(
        "primvars:envydepth:radiantIntensity = [(")
    first = text[start:text.index(",", start)]
    _edit(text_stage, f"primvars:envydepth:radiantIntensity = [({first},",
          "primvars:envydepth:radiantIntensity = [(nan,")
    with pytest.raises(InputError, match="radiantIntensity holds NaN or infinite") as e:
        describe_stage(text_stage)
    assert str(text_stage) in str(e.value)


def test_an_intensity_per_point_is_required(text_stage):
    _edit(text_stage, "primvars:envydepth:radiantIntensity = [(",
          "primvars:envydepth:radiantIntensity = [(1, 1, 1), (")
    with pytest.raises(InputError, match=r"radiantIntensity has (\d+) values for (\d+) points"):
        describe_stage(text_stage)


def test_the_other_representation_is_composed_apart(sample):
    before = sample.read_bytes()
    stage = Usd.Stage.Open(str(sample))
    assert selected_representation(stage) == "lights"
    assert composed_with(stage, "lights") is stage
    emissive = composed_with(stage, "emissive")
    assert emissive is not stage and emissive.GetRootLayer() == stage.GetRootLayer()
    assert selected_representation(emissive) == "emissive"
    # the emissive variant: a mesh per layer, the lights inactive
    layer = "/EnvyDepth/Layers/floor"
    assert emissive.GetPrimAtPath(f"{layer}/Emissive") and not stage.GetPrimAtPath(
        f"{layer}/Emissive")
    assert not emissive.GetPrimAtPath(f"{layer}/Lights").IsActive()
    assert stage.GetPrimAtPath(f"{layer}/Lights").IsActive()
    # neither the stage read nor its session layer nor the file changed
    assert selected_representation(stage) == "lights"
    assert not stage.GetSessionLayer().GetPrimAtPath("/EnvyDepth")
    assert not stage.GetRootLayer().dirty and sample.read_bytes() == before
    assert composed_with(emissive, "emissive") is emissive


def test_info_reads_the_emissive_representation_when_it_is_selected(sample):
    lights = describe_stage(sample)
    layer = Sdf.Layer.FindOrOpen(str(sample))
    layer.GetPrimAtPath("/EnvyDepth").variantSelections["representation"] = "emissive"
    layer.Save()
    emissive = describe_stage(sample)
    assert "representation: emissive (selected); also lights" in emissive
    assert "representation: lights (selected); also emissive" in lights
    pick = [line for line in lights.splitlines() if "emissive: " in line or "dome" in line]
    assert pick and all(line in emissive.splitlines() for line in pick)


# --------------------------------------------------------------------------
# the OpenEXR header

@pytest.mark.parametrize("h, w", [(1, 1), (16, 32), (128, 256), (3, 1000)])
def test_exr_size_is_openimageios(tmp_path, h, w):
    path = tmp_path / "t.exr"
    write_exr(path, np.random.default_rng(h * w).random((h, w, 3), dtype=np.float32))
    assert exr_size(path) == image_size(path) == (h, w)


def test_exr_size_of_a_data_window_off_the_origin(tmp_path):
    import OpenImageIO as oiio
    path = tmp_path / "window.exr"
    spec = oiio.ImageSpec(7, 5, 3, oiio.HALF)
    spec.x, spec.y = 3, -2                          # the data window [3, 9] x [-2, 2]
    out = oiio.ImageOutput.create(str(path))
    assert out.open(str(path), spec)
    assert out.write_image(np.zeros((5, 7, 3), dtype=np.float16))
    out.close()
    assert exr_size(path) == image_size(path) == (5, 7)


def test_exr_size_leaves_what_it_cannot_read_to_openimageio(tmp_path):
    png = tmp_path / "p.png"
    write_png(png, np.zeros((4, 6, 3), dtype=np.uint8))
    exr = tmp_path / "t.exr"
    write_exr(exr, np.zeros((4, 6, 3), dtype=np.float32))
    data = exr.read_bytes()
    cut = data.index(b"dataWindow")
    (tmp_path / "cut.exr").write_bytes(data[:cut + 12])      # ends inside the header
    (tmp_path / "none.exr").write_bytes(data[:8] + b"\0")   # a header without dataWindow
    (tmp_path / "empty.exr").write_bytes(b"")
    for name in ("p.png", "cut.exr", "none.exr", "empty.exr", "missing.exr"):
        assert exr_size(tmp_path / name) is None, name
    assert exr_size(tmp_path) is None                        # a folder
    assert read._texture_line(png).endswith(f"(6x4, {read._format_bytes(png.stat().st_size)})")
    assert "unreadable" in read._texture_line(tmp_path / "cut.exr")


@pytest.mark.parametrize("numpy_from", [1, read._NUMPY_FROM], ids=["numpy", "python"])
def test_no_magnitude_overflows_the_sums(monkeypatch, numpy_from):
    # The finite check is on the sums: float32 terms cannot overflow them.
    monkeypatch.setattr(read, "_NUMPY_FROM", numpy_from)
    big = np.full((1000, 3), np.finfo(np.float32).max, dtype=np.float32)
    sums = read._channel_sums(big)
    assert sums == pytest.approx([1000 * float(np.finfo(np.float32).max)] * 3, rel=1e-12)
    assert all(math.isfinite(x) for x in sums)
    assert read._channel_sums(np.arange(12.0).reshape(4, 3)) == [18.0, 22.0, 26.0]
    assert read._channel_sums(np.zeros((4, 2), dtype=np.float32)) is None     # not 3-vectors
    assert read._channel_sums(np.zeros((4, 3), dtype=np.int32)) is None
    assert read._channel_sums(3.0) is None
