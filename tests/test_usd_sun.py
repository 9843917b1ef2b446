"""The output stage's distant sources (format 2, usd/sun.py): the
DistantLights, reading them back, ``envydepth info``, ``export-vpls``, and
format-1 stages (the bundled room) unchanged apart from the format number."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

import envydepth_usd.usd as eusd  # registers the schema before any stage
from envydepth_usd import resources, sun
from envydepth_usd.annotations import load_annotations
from envydepth_usd.cli import main
from envydepth_usd.imagefile import read_image
from envydepth_usd.pipeline import extract
from envydepth_usd.reconstruction import DistantSource
from envydepth_usd.usd import describe_stage, read_stage, write_stage
from envydepth_usd.usd.read import read_stage_lights

from pxr import Gf, Usd, UsdGeom, UsdLux  # noqa: E402

import test_usd_stage as base

SUNS = [DistantSource(direction=sun.direction_from_angles(-36.0, 47.8), angle=0.9,
                      irradiance=np.array([3.2, 2.9, 2.0]), power_share=0.241),
        DistantSource(direction=np.array([0.0, 0.0, -1.0]), angle=2.5,
                      irradiance=np.array([0.1, 0.2, 0.4]), power_share=0.02,
                      origin="sun.sources[0]")]


@pytest.fixture(params=[".usda", ".usdc"])
def sunny(request, tmp_path):
    recon = base.make_recon(tmp_path)
    recon.suns = SUNS
    path = tmp_path / "out" / f"room{request.param}"
    path.parent.mkdir()
    write_stage(recon, path)
    return path, recon


def test_each_source_is_a_normalized_distant_light_pointing_at_it(sunny):
    path, _ = sunny
    stage = Usd.Stage.Open(str(path))
    for name, s in zip(("Sun", "Sun1"), SUNS):
        prim = stage.GetPrimAtPath(f"/EnvyDepth/{name}")
        assert prim.IsA(UsdLux.DistantLight)
        light = UsdLux.DistantLight(prim)
        assert light.GetNormalizeAttr().Get() is True
        assert light.GetAngleAttr().Get() == pytest.approx(s.angle)
        e = light.GetIntensityAttr().Get() * np.array(light.GetColorAttr().Get())
        np.testing.assert_allclose(e, s.irradiance, rtol=1e-6)
        assert max(light.GetColorAttr().Get()) == pytest.approx(1.0)
        m = UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(Usd.TimeCode.Default())
        # the light travels along -Z: its +Z axis points at the source
        z = m.TransformDir(Gf.Vec3d(0, 0, 1))
        np.testing.assert_allclose(np.array(z), s.direction, atol=1e-6)
        assert prim.GetAttribute("envydepth:powerShare").Get() == pytest.approx(s.power_share)
        assert prim.GetAttribute("envydepth:origin").Get() == s.origin
    assert not stage.GetPrimAtPath("/EnvyDepth/Sun2")
    base._validate(stage)


def test_the_sources_read_back(sunny):
    path, _ = sunny
    c = read_stage(path)
    assert c.format == 2
    assert len(c.suns) == 2
    for got, s in zip(c.suns, SUNS):
        np.testing.assert_allclose(got.direction, s.direction, atol=1e-6)
        np.testing.assert_allclose(got.irradiance, s.irradiance, rtol=1e-6)
        assert got.angle == pytest.approx(s.angle)
        assert got.power_share == pytest.approx(s.power_share)
        assert got.origin == s.origin and got.pixels is None


def test_info_lists_the_sources(sunny):
    path, _ = sunny
    text = describe_stage(path)
    assert "distant sources (DistantLight): 2" in text
    assert ("Sun [detected]: azimuth -36.00 deg, elevation 47.80 deg, angle 0.9 deg, "
            "irradiance (R, G, B) (3.2, 2.9, 2)") in text
    assert "24.1 % of the probe's power" in text
    assert "Sun1 [sun.sources[0]]: azimuth 180.00 deg, elevation 0.00 deg, angle 2.5 deg" in text


def test_export_vpls_says_where_the_sun_went(sunny, capsys, tmp_path):
    path, _ = sunny
    assert main(["export-vpls", str(path), "-o", str(tmp_path / "v.txt")]) == 0
    err = capsys.readouterr().err
    assert err.count("note: the stage's distant source") == 2
    assert "the VPL format has no distant light" in err and "/EnvyDepth/Sun" in err
    assert "azimuth -36.00 deg, elevation 47.80 deg" in err


def test_a_stage_without_sources_has_no_sun_and_no_note(tmp_path, capsys):
    recon = base.make_recon(tmp_path)
    path = tmp_path / "plain.usda"
    write_stage(recon, path)
    assert read_stage(path).suns == []
    assert not Usd.Stage.Open(str(path)).GetPrimAtPath("/EnvyDepth/Sun")
    assert main(["export-vpls", str(path), "-o", str(tmp_path / "v.txt")]) == 0
    assert "note:" not in capsys.readouterr().err


def _compare(old, new):
    assert old.format == 1 and new.format == 2
    assert new.suns == [] == old.suns
    assert list(old.layers) == list(new.layers)
    for name in old.layers:
        a, b = old.layers[name], new.layers[name]
        for field in ("positions", "normals", "intensity", "radiance", "solid_angle", "pixels"):
            np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
        assert old.layer_attributes[name] == new.layer_attributes[name]
    assert old.annotations.to_dict() == new.annotations.to_dict()
    # the residual is named by a hash of its pixels
    assert old.residual_path.name.split(".")[-2] == new.residual_path.name.split(".")[-2]
    np.testing.assert_array_equal(read_image(old.residual_path)[0], read_image(new.residual_path)[0])


def test_the_bundled_room_is_unchanged_apart_from_the_format(tmp_path):
    src = resources.sample_dir("room")
    for f in src.iterdir():
        if f.name.startswith("room_256"):
            shutil.copy(f, tmp_path / f.name)
    old_path = tmp_path / "room_256.usdc"
    old = read_stage(old_path)
    recon = extract(load_annotations(tmp_path / "room_256.json"))
    assert recon.suns == []
    new_path = tmp_path / "room_256_now.usdc"
    write_stage(recon, new_path)
    new = read_stage(new_path)
    _compare(old, new)
    for variant in ("disks", "spheres", "instanced"):
        la, lb = read_stage_lights(old_path, variant), read_stage_lights(new_path, variant)
        assert list(la) == list(lb)
        for name in la:
            for field in ("positions", "axes", "intensity"):
                np.testing.assert_allclose(getattr(la[name], field), getattr(lb[name], field),
                                           rtol=1e-6, atol=1e-9)
    stage_old = Usd.Stage.Open(str(old_path))
    stage_new = Usd.Stage.Open(str(new_path))
    lights_old = [p.GetPath() for p in stage_old.Traverse() if p.HasAPI(UsdLux.LightAPI)]
    lights_new = [p.GetPath() for p in stage_new.Traverse() if p.HasAPI(UsdLux.LightAPI)]
    assert lights_old == lights_new
    assert eusd.author.FORMAT_VERSION == 2
