"""The writer's stage is the reference writer's, value for value.

The reference (tests/reference_writer.py) is the per-attribute authoring the
bulk authoring replaced, frozen. Both write the same reconstruction; the two
layers are compared spec by spec (every prim, type, property, field and
metadata, variant set, relationship and time sample) and the residuals'
pixels bit for bit: on the bundled samples, on a six-layer synthetic room at
the default light budget, and as .usda text. Inside the ``representation``
variant set, the composed ``lights`` variant is compared value for value
with the stage written without the ``emissive`` representation (format 1's
layout, prim by prim and attribute by attribute). The non-finite check the writer
makes from its arrays is compared with a walk of the whole written layer.
"""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest

import envydepth_usd.usd  # noqa: F401  (registers the schema before any stage)
from envydepth_usd.annotations import load_annotations, parse_annotations
from envydepth_usd.errors import EnvyDepthWarning
from envydepth_usd.imagefile import read_image
from envydepth_usd.lights import DEFAULT_BUDGET
from envydepth_usd.pipeline import extract
from envydepth_usd.probe import probe_from_array
from envydepth_usd.resources import sample_annotations
from envydepth_usd.synthetic import box_room, room_annotation
from envydepth_usd.usd import author
from envydepth_usd.usd.author import write_stage_files

from pxr import Sdf, Usd

import reference_writer as ref
from handmade_emissive import handmade_emissive


def _extract(ann, probe=None):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", EnvyDepthWarning)
        return extract(ann, probe=probe)


def six_layer_room(width=256):
    """The synthetic box room (window, lamp, floor, ceiling, walls) and a
    distant catch-all: six layers."""
    room = box_room()
    doc = room_annotation(room, window_distance=3.0, distant_rest=True)
    ann = parse_annotations(doc)
    return _extract(ann, probe_from_array(room.render(width // 2, width)[0]))


@pytest.fixture(scope="module")
def samples():
    return {name: _extract(load_annotations(sample_annotations(name)))
            for name in ("room", "courtyard")}


def assert_same_as_reference(recon, tmp_path, name="s.usdc", lights=DEFAULT_BUDGET):
    (tmp_path / "new").mkdir()
    (tmp_path / "old").mkdir()
    emissive = handmade_emissive(recon)
    new = write_stage_files(recon, tmp_path / "new" / name, lights=lights, emissive=emissive)
    old_stage, old_residual = ref.write_reference(recon, tmp_path / "old" / name, lights=lights,
                                                  emissive=emissive)
    assert new.residual.name == old_residual.name
    a = Sdf.Layer.OpenAsAnonymous(str(new.stage))
    b = Sdf.Layer.OpenAsAnonymous(str(old_stage))
    assert ref.layer_differences(a, b) == []
    new_pixels, old_pixels = read_image(new.residual)[0], read_image(old_residual)[0]
    assert new_pixels.tobytes() == old_pixels.tobytes()
    np.testing.assert_array_equal(new_pixels, recon.residual)
    # the lights variant composes to the stage without the emissive representation
    written = Usd.Stage.Open(str(new.stage))
    assert written.GetPrimAtPath("/EnvyDepth").GetVariantSet("representation") \
        .GetVariantSelection() == "lights"
    lights_only = ref.reference_stage(recon, new.stage, lights=lights, lights_only=True)
    assert composed_differences(written, lights_only) == []
    return a


def composed_differences(a: Usd.Stage, b: Usd.Stage) -> list[str]:
    """What differs between two composed stages: prims (path, type, active,
    purpose...), every attribute's value (asset paths as authored) and every
    relationship's targets; the first ten differences."""
    def walk(stage):
        out = {}
        for prim in Usd.PrimRange.Stage(stage, Usd.PrimAllPrimsPredicate):
            if prim.GetPath().HasPrefix("/EnvyDepth"):
                out[str(prim.GetPath())] = prim
        return out

    diffs = []
    pa, pb = walk(a), walk(b)
    if list(pa) != list(pb):
        diffs.append(f"prims: {sorted(set(pa) ^ set(pb))[:5]}")
    for path in pa.keys() & pb.keys():
        x, y = pa[path], pb[path]
        if (x.GetTypeName(), x.IsActive(), x.GetAppliedSchemas()) != \
                (y.GetTypeName(), y.IsActive(), y.GetAppliedSchemas()):
            diffs.append(f"{path}: type, active or schemas")
        ax = {p.GetName(): p for p in x.GetAttributes()}
        ay = {p.GetName(): p for p in y.GetAttributes()}
        if list(ax) != list(ay):
            diffs.append(f"{path}: attributes {sorted(set(ax) ^ set(ay))}")
        for name in ax.keys() & ay.keys():
            u, v = ax[name].Get(), ay[name].Get()
            if isinstance(u, Sdf.AssetPath) and isinstance(v, Sdf.AssetPath):
                u, v = u.path, v.path
            if not ref._same_value(u, v) or ax[name].GetMetadata("interpolation") != \
                    ay[name].GetMetadata("interpolation"):
                diffs.append(f"{path}.{name}")
        rx = {r.GetName(): list(r.GetTargets()) for r in x.GetRelationships()}
        ry = {r.GetName(): list(r.GetTargets()) for r in y.GetRelationships()}
        if rx != ry:
            diffs.append(f"{path}: relationships")
        if len(diffs) >= 10:
            break
    return diffs[:10]


@pytest.mark.parametrize("sample", ["room", "courtyard"])
def test_bundled_samples_are_written_as_the_reference_writes_them(samples, sample, tmp_path):
    recon = samples[sample]
    layer = assert_same_as_reference(recon, tmp_path)
    # the comparison covered the bulk: thousands of lights in each variant
    lights = layer.GetPrimAtPath(f"/EnvyDepth/Layers/{recon.local_layers[0].name}/Lights")
    disks = lights.variantSets["lightRepresentation"].variants["disks"].primSpec
    assert len(disks.nameChildren) > 100


def test_six_layer_room_at_the_default_budget(tmp_path):
    recon = six_layer_room()
    assert len(recon.layers) == 6
    layer = assert_same_as_reference(recon, tmp_path)
    count = [0]
    layer.Traverse(Sdf.Path.absoluteRootPath, lambda p: count.__setitem__(0, count[0] + 1))
    assert count[0] > 40_000                     # tens of thousands of specs compared


def test_text_stage_and_a_small_budget(tmp_path):
    assert_same_as_reference(six_layer_room(128), tmp_path, name="s.usda", lights=7)


def test_the_comparison_sees_a_changed_value_a_field_and_an_order(tmp_path):
    recon = six_layer_room(64)
    path = tmp_path / "s.usda"
    stage = ref.reference_stage(recon, path, lights=16, emissive=handmade_emissive(recon))
    layer = stage.GetRootLayer()
    light = "/EnvyDepth/Layers/floor/Lights{lightRepresentation=spheres}Light_00000"
    for change, expected in [
            (lambda l: setattr(l.GetAttributeAtPath(light + ".inputs:radius"), "default",
                               0.0123), "Light_00000"),
            (lambda l: l.GetAttributeAtPath("/EnvyDepth/Layers/floor/VPLs.points")
             .SetInfo("interpolation", "vertex"), "interpolation"),
            (lambda l: l.GetPrimAtPath("/EnvyDepth/Layers/floor/Lights{lightRepresentation=disks}")
             .SetInfo("typeName", "Xform"), "typeName"),
            (lambda l: l.GetAttributeAtPath("/EnvyDepth/Layers/floor/Proxy.points").__setattr__(
                "default", _nudged(l.GetAttributeAtPath("/EnvyDepth/Layers/floor/Proxy.points")
                                   .default)), "Proxy.points"),
            (lambda l: Sdf.PrimSpec(l.GetPrimAtPath("/EnvyDepth"), "Extra", Sdf.SpecifierDef),
             "only in the first")]:
        other = Sdf.Layer.CreateAnonymous(".usda")
        other.TransferContent(layer)
        change(other)
        diff = ref.layer_differences(other, layer)
        assert diff and expected in diff[0], diff


def _nudged(points):
    a = np.array(points)
    a[len(a) // 2, 1] = np.nextafter(a[len(a) // 2, 1], np.float32(np.inf))
    from pxr import Vt
    return Vt.Vec3fArray.FromNumpy(a)


# --------------------------------------------------------------------------
# the non-finite check made from the arrays equals a walk of the layer

def _inject(recon, name, field, index, value):
    lr = next(l for l in recon.layers if l.name == name)
    arr = np.array(getattr(lr.vpls, field), dtype=np.float64)
    arr.reshape(len(arr), -1)[index] = value
    vpls = dataclasses.replace(lr.vpls, **{field: arr})
    layers = [dataclasses.replace(l, vpls=vpls) if l is lr else l for l in recon.layers]
    return dataclasses.replace(recon, layers=layers)


@pytest.mark.parametrize("field, index, value", [
    ("intensity", (3, 1), 1e39),                 # beyond float32: VPLs and the lights
    ("radiance", (5, 0), np.inf),                # the proxy's colour
    ("solid_angle", 7, np.nan),                  # solid angle and width
    ("positions", (2, 2), 1e39),                 # points, extent, widths, lights
])
def test_the_arrays_check_finds_what_a_walk_of_the_layer_finds(tmp_path, field, index, value):
    recon = _inject(six_layer_room(64), "floor", field, index, value)
    path = (tmp_path / "s.usdc").absolute()
    checks = author._Build()
    _, emissive = author.plan_textures(recon, path, handmade_emissive(recon))
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        stage = author._build_stage(recon, path, tmp_path / "r.exr", lambda f, m: None, 64, checks,
                                    emissive)
    truth = author.non_finite_attributes(stage)
    assert truth                                   # the injection made something non-finite
    found = sorted({*checks.bad, *author.non_finite_attributes(stage, skip=checks.checked)})
    assert found == truth
    # the bulk was checked from the arrays, not walked
    assert any("lightRepresentation=disks" in str(p) for p in checks.checked)


def test_the_walk_checks_quaternions_and_skips_what_it_is_told():
    layer = Sdf.Layer.CreateAnonymous(".usda")
    layer.ImportFromString('#usda 1.0\ndef Xform "A"\n{\n    quatf q = (1, nan, 0, 0)\n'
                           '    def Xform "B"\n    {\n        float x = inf\n    }\n}\n')
    assert author.non_finite_attributes(layer) == ["/A.q", "/A/B.x"]
    assert author.non_finite_attributes(layer, skip=[Sdf.Path("/A/B")]) == ["/A.q"]


def test_author_lights_into_any_stage_is_the_reference_authoring():
    # usd.lights.author_lights (one Lights prim into an existing stage, by a
    # copy of the parsed prim) authors what the per-attribute code authors
    from pxr import Usd, UsdGeom

    from envydepth_usd.lights import reduce_vpls
    from envydepth_usd.usd.lights import author_lights

    recon = six_layer_room(64)
    lights = reduce_vpls(next(l for l in recon.layers if l.name == "floor").vpls, 40)
    stages = []
    for author_fn in (author_lights, ref.author_lights):
        stages.append(Usd.Stage.CreateInMemory("x.usda"))
        UsdGeom.Xform.Define(stages[-1], "/A")
        author_fn(stages[-1], Sdf.Path("/A/Lights"), lights)
    layers = [s.GetRootLayer() for s in stages]
    assert len(layers[0].GetPrimAtPath(Sdf.Path("/A/Lights")).variantSets["lightRepresentation"]
               .variants["disks"].primSpec.nameChildren) > 10
    assert ref.layer_differences(*layers) == []


def test_the_lights_parse_without_a_temporary_folder(tmp_path, monkeypatch):
    # no writable temporary folder: the text is parsed from memory instead
    import tempfile

    from envydepth_usd.usd.lights_text import parse_usda

    text = '#usda 1.0\ndef Xform "A"\n{\n    float x = 0.1\n}\n'
    expected = parse_usda(text).ExportToString()
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "missing"))
    with pytest.raises(OSError):
        tempfile.mkstemp()                       # the fallback is what runs below
    assert parse_usda(text).ExportToString() == expected
    assert abs(parse_usda(text).GetAttributeAtPath(Sdf.Path("/A.x")).default - 0.1) < 1e-7
