"""The stage's ``representation`` variant set (usd/emissive.py,
usd/read_emissive.py): the ``emissive`` variant's meshes, materials and
textures as authored, read back, switched, validated and cleaned up; the
``lights`` variant untouched by it.

Most cases author a hand-built representation (tests/handmade_emissive.py)
so that every expected value is known independently of the algorithms of
envydepth_usd.emissive; one round trip uses those algorithms.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

import envydepth_usd.usd  # noqa: F401  (registers the schema before any stage)
from envydepth_usd.cli import main
from envydepth_usd.emissive import EmissiveRepresentation, emissive_representation
from envydepth_usd.errors import InputError
from envydepth_usd.imagefile import read_image
from envydepth_usd.usd import describe_stage, read_stage
from envydepth_usd.usd.author import write_stage_files
from envydepth_usd.usd.emissive import select_representation
from envydepth_usd.usd.read_emissive import covered_pixels
from envydepth_usd.usd.residual import referenced_assets

from pxr import Sdf, Sdr, Usd, UsdGeom, UsdLux, UsdShade, UsdValidation

import reference_writer as ref
import test_usd_stage as base
from handmade_emissive import handmade_emissive, surface_for_pixels
from test_stage_equality import composed_differences, six_layer_room
from test_usd_sun import SUNS


@pytest.fixture
def written(tmp_path):
    recon = base.make_recon(tmp_path)
    recon.suns = SUNS[:1]
    emissive = handmade_emissive(recon)
    (tmp_path / "out").mkdir()
    w = write_stage_files(recon, tmp_path / "out" / "s.usda", emissive=emissive)
    return w, recon, emissive


def _select(stage, name):
    with Usd.EditContext(stage, stage.GetSessionLayer()):
        stage.GetPrimAtPath("/EnvyDepth").GetVariantSet("representation").SetVariantSelection(name)


def test_the_variant_set_switches_the_dome_the_lights_and_the_meshes(written):
    w, recon, emissive = written
    stage = Usd.Stage.Open(str(w.stage))
    vset = stage.GetPrimAtPath("/EnvyDepth").GetVariantSet("representation")
    assert sorted(vset.GetVariantNames()) == ["emissive", "lights"]
    assert vset.GetVariantSelection() == "lights"
    dome = UsdLux.DomeLight(stage.GetPrimAtPath("/EnvyDepth/Distant"))
    layers = list(read_stage(w.stage).prim_paths.values())
    assert len(layers) == len(emissive.surfaces) == 2

    assert dome.GetTextureFileAttr().Get().path == f"./{w.residual.name}"
    for layer in layers:
        assert stage.GetPrimAtPath(f"{layer}/Lights").IsActive()
        assert not stage.GetPrimAtPath(f"{layer}/Emissive")
        assert not stage.GetPrimAtPath(f"{layer}/EmissiveMaterial")
    assert stage.GetPrimAtPath("/EnvyDepth/Sun").IsActive()

    _select(stage, "emissive")
    texture = dome.GetTextureFileAttr().Get()
    assert texture.path == f"./{w.textures[0].name}" and w.textures[0].name.startswith("s_filled.")
    np.testing.assert_array_equal(read_image(texture.resolvedPath)[0], emissive.dome)
    assert stage.GetPrimAtPath("/EnvyDepth/Sun").IsActive()          # the sun in both
    for layer, surface in zip(layers, emissive.surfaces):
        assert not stage.GetPrimAtPath(f"{layer}/Lights").IsActive()
        mesh = UsdGeom.Mesh(stage.GetPrimAtPath(f"{layer}/Emissive"))
        np.testing.assert_array_equal(np.array(mesh.GetPointsAttr().Get()),
                                      surface.points.astype(np.float32))
        np.testing.assert_array_equal(np.array(mesh.GetFaceVertexIndicesAttr().Get()),
                                      surface.face_vertex_indices)
        np.testing.assert_array_equal(np.array(mesh.GetFaceVertexCountsAttr().Get()),
                                      surface.face_vertex_counts)
        st = UsdGeom.PrimvarsAPI(mesh.GetPrim()).GetPrimvar("st")
        assert st.GetTypeName() == Sdf.ValueTypeNames.TexCoord2fArray
        assert st.GetInterpolation() == UsdGeom.Tokens.vertex
        np.testing.assert_array_equal(np.array(st.Get()), surface.st)
        assert mesh.GetDoubleSidedAttr().Get() is False
        assert mesh.GetPurposeAttr().Get() == UsdGeom.Tokens.default_   # render geometry
        lo, hi = np.array(mesh.GetExtentAttr().Get())
        np.testing.assert_allclose(lo, surface.points.min(axis=0), rtol=1e-6)
        np.testing.assert_allclose(hi, surface.points.max(axis=0), rtol=1e-6)
        # the bound material emits the layer's texture and reflects nothing
        material, _ = UsdShade.MaterialBindingAPI(mesh.GetPrim()).ComputeBoundMaterial()
        assert material.GetPath() == f"{layer}/EmissiveMaterial"
        surf = material.ComputeSurfaceSource()[0]
        assert surf.GetIdAttr().Get() == "UsdPreviewSurface"
        assert tuple(surf.GetInput("diffuseColor").Get()) == (0.0, 0.0, 0.0)
        assert surf.GetInput("ior").Get() == 1.0 and surf.GetInput("metallic").Get() == 0.0
        tex = UsdShade.Shader(surf.GetInput("emissiveColor").GetConnectedSources()[0][0]
                              .source.GetPrim())
        assert tex.GetIdAttr().Get() == "UsdUVTexture"
        assert tex.GetInput("sourceColorSpace").Get() == "raw"
        assert (tex.GetInput("wrapS").Get(), tex.GetInput("wrapT").Get()) == ("repeat", "clamp")
        np.testing.assert_array_equal(read_image(tex.GetInput("file").Get().resolvedPath)[0],
                                      surface.texture)
        reader = UsdShade.Shader(tex.GetInput("st").GetConnectedSources()[0][0].source.GetPrim())
        assert reader.GetIdAttr().Get() == "UsdPrimvarReader_float2"
        assert reader.GetInput("varname").Get() == "st"


def test_every_shader_input_has_the_type_its_sdr_definition_declares(written):
    w, _, _ = written
    stage = Usd.Stage.Open(str(w.stage))
    _select(stage, "emissive")
    shaders = [UsdShade.Shader(p) for p in stage.Traverse() if p.IsA(UsdShade.Shader)]
    assert len(shaders) == 6
    registry = Sdr.Registry()
    for shader in shaders:
        node = registry.GetShaderNodeByIdentifier(shader.GetIdAttr().Get())
        assert node is not None
        for i in shader.GetInputs():
            declared = node.GetShaderInput(i.GetBaseName())
            assert declared is not None, i.GetFullName()
            assert declared.GetTypeAsSdfType().GetSdfType() == i.GetTypeName(), i.GetFullName()


def test_usd_validators_pass_in_both_representations(written):
    w, _, _ = written
    stage = Usd.Stage.Open(str(w.stage))
    validators = UsdValidation.ValidationRegistry().GetOrLoadAllValidators()
    names = {v.GetMetadata().name for v in validators}
    assert {"usdShadeValidators:ShaderSdrCompliance",
            "usdShadeValidators:MaterialBindingApiAppliedValidator",
            "usdValidation:CompositionErrorTest"} <= names
    for representation in ("lights", "emissive"):
        _select(stage, representation)
        errors = UsdValidation.ValidationContext(validators).Validate(stage)
        report = [f"{e.GetValidator().GetMetadata().name}: {e.GetMessage()}"
                  for e in errors if not e.HasNoError()]
        assert report == [], representation


def test_the_emissive_variant_composes_differently(written, tmp_path):
    # the composed comparison the equality test makes can fail
    w, recon, _ = written
    stage = Usd.Stage.Open(str(w.stage))
    lights_only = ref.reference_stage(recon, w.stage, lights_only=True)
    assert composed_differences(stage, lights_only) == []
    _select(stage, "emissive")
    diffs = composed_differences(stage, lights_only)
    assert diffs and "prims" in diffs[0]


# --------------------------------------------------------------------------
# reading back

def test_read_back_is_what_was_written(written):
    w, recon, emissive = written
    c = read_stage(w.stage, emissive=True)
    assert c.representations == ("lights", "emissive") and c.representation == "lights"
    assert c.residual_path == w.residual and c.filled_path == w.textures[0]
    assert set(c.emissive_textures) == {"floor", "back wall #1"}
    got = c.emissive
    assert isinstance(got, EmissiveRepresentation)
    np.testing.assert_array_equal(got.dome, emissive.dome)
    np.testing.assert_array_equal(got.filled, emissive.filled)
    for a, b in zip(emissive.surfaces, got.surfaces):
        assert a.name == b.name and a.lattice == b.lattice
        np.testing.assert_array_equal(b.points, a.points.astype(np.float32))
        for f in ("st", "face_vertex_counts", "face_vertex_indices", "pixels", "texture"):
            np.testing.assert_array_equal(getattr(b, f), getattr(a, f), err_msg=f)
    assert read_stage(w.stage).emissive is None                   # only when asked


def test_the_algorithms_representation_round_trips(tmp_path):
    recon = six_layer_room(64)
    emissive = emissive_representation(recon)
    w = write_stage_files(recon, tmp_path / "s.usdc", lights=16, emissive=emissive,
                          representation="emissive")
    c = read_stage(w.stage, emissive=True)
    assert c.representation == "emissive"
    stage = Usd.Stage.Open(str(w.stage))
    meshes = [UsdGeom.Mesh(p) for p in stage.Traverse() if p.GetName() == "Emissive"]
    assert len(meshes) == len(emissive.surfaces) == 5
    for mesh in meshes:                    # USD's own topology check of the real meshes
        ok, why = UsdGeom.Mesh.ValidateTopology(mesh.GetFaceVertexIndicesAttr().Get(),
                                                mesh.GetFaceVertexCountsAttr().Get(),
                                                len(mesh.GetPointsAttr().Get()))
        assert ok, (mesh.GetPath(), why)
    assert [s.name for s in c.emissive.surfaces] == [s.name for s in emissive.surfaces]
    for a, b in zip(emissive.surfaces, c.emissive.surfaces):
        np.testing.assert_array_equal(b.pixels, a.pixels, err_msg=a.name)
        np.testing.assert_array_equal(b.texture, a.texture, err_msg=a.name)
        np.testing.assert_array_equal(b.face_vertex_indices, a.face_vertex_indices)
    np.testing.assert_array_equal(c.emissive.filled, emissive.filled)
    np.testing.assert_array_equal(c.emissive.dome, emissive.dome)


def test_covered_pixels_of_a_coarser_lattice_and_across_the_seam():
    # faces of 2 x 2 pixels (the last column pair ends at s = 1) and a
    # triangle at the pole: the cells between their corners' st
    h, w = 8, 16
    st = np.array([[14 / w, 1 - 2 / h], [16 / w, 1 - 2 / h], [16 / w, 1 - 4 / h],
                   [14 / w, 1 - 4 / h],                                # rows 2-3, cols 14-15
                   [0.0, 1.0], [2 / w, 1 - 2 / h], [0.0, 1 - 2 / h]], np.float32)  # pole
    counts = np.array([4, 3], np.int32)
    indices = np.array([0, 3, 2, 1, 4, 6, 5], np.int32)
    truth = np.zeros((h, w), bool)
    truth[2:4, 14:16] = True
    truth[0:2, 0:2] = True
    np.testing.assert_array_equal(covered_pixels(st, counts, indices, (h, w)), truth)


def test_a_format_1_stage_reads_as_lights_alone(written, tmp_path):
    w, _, _ = written
    layer = Sdf.Layer.FindOrOpen(str(w.stage))
    old = Sdf.Layer.CreateAnonymous(".usda")
    old.TransferContent(layer)
    root = old.GetPrimAtPath("/EnvyDepth")
    del root.variantSelections["representation"]
    root.variantSetNameList.ClearEdits()
    del root.variantSets["representation"]
    dome = old.GetPrimAtPath("/EnvyDepth/Distant")
    attr = Sdf.AttributeSpec(dome, "inputs:texture:file", Sdf.ValueTypeNames.Asset)
    attr.default = Sdf.AssetPath(f"./{w.residual.name}")
    data = dict(old.customLayerData)
    data["envydepth:format"] = 1
    old.customLayerData = data
    path = w.stage.with_name("old.usda")
    old.Export(str(path))
    c = read_stage(path, emissive=True)
    assert c.format == 1 and c.representations == ("lights",) and c.representation == "lights"
    assert c.residual_path == w.residual and c.filled_path is None and c.emissive is None
    assert "the only one (no representation variant set)" in describe_stage(path)
    with pytest.raises(InputError, match="no 'representation' variant set"):
        select_representation(path, "emissive")


# --------------------------------------------------------------------------
# switching, info, the CLI

def test_info_shows_and_switches_the_representation(written, capsys):
    w, _, _ = written
    textures = {p: p.read_bytes() for p in (w.residual, *w.textures)}
    text = describe_stage(w.stage)
    assert "representation: lights (selected); also emissive" in text
    assert f"emissive dome (distant pixels + invented background): {w.textures[0]}" in text
    assert "emissive: " in text and "lattice 1" in text
    assert main(["info", str(w.stage), "--representation", "emissive"]) == 0
    out = capsys.readouterr().out
    assert "selected the emissive representation (was lights)" in out
    assert "representation: emissive (selected); also lights" in out
    assert read_stage(w.stage).representation == "emissive"
    assert {p: p.read_bytes() for p in textures} == textures          # only the stage changed
    assert main(["info", str(w.stage), "--representation", "lights"]) == 0
    assert read_stage(w.stage).representation == "lights"


def test_switching_refuses_what_it_cannot_do(written, tmp_path, capsys):
    w, _, _ = written
    with pytest.raises(InputError, match="must be one of lights, emissive"):
        select_representation(w.stage, "meshes")
    with pytest.raises(InputError, match="not found"):
        select_representation(tmp_path / "none.usda", "emissive")
    assert main(["info", str(tmp_path / "none.usda"), "--representation", "emissive"]) == 2


def test_extract_selects_the_representation_asked_for(tmp_path, capsys):
    from envydepth_usd.imagefile import write_exr
    from envydepth_usd.synthetic import box_room, room_annotation

    room = box_room()
    write_exr(tmp_path / "probe.exr", room.render(32, 64)[0])
    doc = room_annotation(room, probe="probe.exr", window_distance=3.0)
    (tmp_path / "ann.json").write_text(json.dumps(doc))
    argv = ["-q", "extract", str(tmp_path / "ann.json"), "-o", str(tmp_path / "s.usdc"),
            "--lights", "8"]
    assert main([*argv, "--representation", "emissive"]) == 0
    c = read_stage(tmp_path / "s.usdc")
    assert c.representation == "emissive" and c.filled_path.is_file()
    assert main(argv) == 0
    assert read_stage(tmp_path / "s.usdc").representation == "lights"     # the default
    with pytest.raises(SystemExit) as exc:
        main([*argv, "--representation", "both"])
    assert exc.value.code == 2


# --------------------------------------------------------------------------
# the textures' files

def test_textures_no_stage_refers_to_are_removed_and_others_kept(written):
    w, recon, emissive = written
    folder = w.stage.parent
    # another stage of the same stem keeps its textures; a new write of this
    # one removes what only the old one used
    sibling = write_stage_files(recon, folder / "s.usdc", emissive=handmade_emissive(recon, (2, 2, 2)))
    other = write_stage_files(recon, folder / "t.usda", emissive=handmade_emissive(recon, (3, 3, 3)))
    changed = handmade_emissive(recon, (4, 4, 4))
    changed.surfaces[0].texture[0, 0] = 9.0
    again = write_stage_files(recon, w.stage, emissive=changed)
    names = sorted(p.name for p in folder.iterdir())
    expected = {"s.usda", "s.usdc", "t.usda"}
    for stage in (again.stage, sibling.stage, other.stage):
        expected |= referenced_assets(Sdf.Layer.OpenAsAnonymous(str(stage)))
    assert names == sorted(expected)
    assert w.textures[0].name not in names                 # the old filled dome went
    assert again.textures[1] != w.textures[1]             # a new floor texture
    assert w.textures[2].name in names                     # the wall's, unchanged, stayed
    assert len([n for n in names if n.startswith("s_emissive.")]) == 3


def test_a_texture_name_the_writer_owns_is_refused_as_input(tmp_path):
    from envydepth_usd.export import check_output_paths
    from envydepth_usd.annotations import parse_annotations

    doc = {"format": "envydepth-annotations", "version": 1,
           "probe": "s_emissive.0123abcd.exr", "layers": []}
    ann = parse_annotations(doc, source=tmp_path / "a.json")
    with pytest.raises(InputError, match="residual|filled|emissive"):
        check_output_paths(tmp_path / "s.usda", ann)


def test_a_surface_that_is_no_layer_is_refused(tmp_path):
    recon = base.make_recon(tmp_path)
    em = handmade_emissive(recon)
    stray = surface_for_pixels("nowhere", [[0, 0]], [1.0], [[1, 1, 1]], em.dome.shape[:2])
    em.surfaces.append(stray)
    with pytest.raises(ValueError, match="nowhere"):
        write_stage_files(recon, tmp_path / "s.usda", emissive=em)
    assert not list(tmp_path.glob("s.*")) and not list(tmp_path.glob("s_*"))  # nothing written


def test_the_stage_read_back_gives_the_probes_irradiance_at_the_centre(tmp_path):
    # end to end: the emissive variant as written (float32 points, EXR
    # textures, st from the file) traced from the probe centre with the
    # emissive tests' brute-force tracer gives the probe's irradiance
    import warnings

    from emissive_trace import centre_irradiance

    from envydepth_usd import synthetic
    from envydepth_usd.annotations import parse_annotations
    from envydepth_usd.errors import EnvyDepthWarning
    from envydepth_usd.pipeline import extract
    from envydepth_usd.probe import probe_from_array

    room = synthetic.box_room()
    radiance, _, _ = room.render(64, 128, supersample=2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", EnvyDepthWarning)
        recon = extract(parse_annotations(synthetic.room_annotation(room, window_distance=3.0)),
                        probe=probe_from_array(radiance))
    w = write_stage_files(recon, tmp_path / "s.usdc", lights=16)
    rep = read_stage(w.stage, emissive=True).emissive
    assert rep.filled.mean() > 0.95
    dome = rep.dome.copy()
    dome[rep.filled] = 0.0                 # no invented radiance: a crack would lose energy
    normals = np.random.default_rng(0).normal(size=(512, 3))
    normals /= np.linalg.norm(normals, axis=1)[:, None]
    E, E0 = centre_irradiance((EmissiveRepresentation(rep.surfaces, dome, rep.filled),
                               recon.radiance), normals, n=6)
    np.testing.assert_allclose(E, E0, rtol=1e-3)


def test_export_vpls_refuses_to_overwrite_an_emissive_texture(written, capsys):
    w, _, _ = written
    before = w.textures[1].read_bytes()
    assert main(["export-vpls", str(w.stage), "-o", str(w.textures[1])]) == 2
    assert "a texture of the stage" in capsys.readouterr().err
    assert w.textures[1].read_bytes() == before


def test_demo_passes_the_representation_to_the_export(tmp_path, monkeypatch, capsys):
    import envydepth_usd.cli as cli

    seen = []

    def run_extract(*args, representation=None, **kwargs):
        seen.append(representation)
        raise InputError("stopped here")

    monkeypatch.setattr(cli, "_run_extract", run_extract)
    assert main(["-q", "demo", "-o", str(tmp_path / "d"), "--no-preview",
                 "--representation", "emissive"]) == 2
    assert main(["-q", "demo", "-o", str(tmp_path / "d"), "--no-preview"]) == 2
    assert seen == ["emissive", None]          # None: export_stage's default, lights


@pytest.mark.parametrize("ext, header", [(".usdc", b"PXR-USDC"), (".usd", b"PXR-USDC"),
                                         (".usda", b"#usda")])
def test_switching_keeps_the_file_format(tmp_path, ext, header):
    recon = base.make_recon(tmp_path)
    w = write_stage_files(recon, tmp_path / f"s{ext}", emissive=handmade_emissive(recon))
    assert w.stage.read_bytes().startswith(header)
    assert select_representation(w.stage, "emissive") == "lights"
    assert w.stage.read_bytes().startswith(header)
    assert read_stage(w.stage).representation == "emissive"
    assert select_representation(w.stage, "emissive") == "emissive"     # nothing to do
    from envydepth_usd.atomic import TEMP_MARK
    assert not [p for p in tmp_path.iterdir() if TEMP_MARK in p.name]


def test_a_texture_of_another_size_is_refused_before_anything_is_written(tmp_path):
    recon = base.make_recon(tmp_path)
    em = handmade_emissive(recon)
    em.surfaces[0].texture = em.surfaces[0].texture[:, :-2]
    with pytest.raises(InputError, match=r"the emissive texture of 'floor' must be an RGB image "
                                         r"of 32x16 pixels like the residual"):
        write_stage_files(recon, tmp_path / "s.usda", emissive=em)
    assert not list(tmp_path.glob("s.*")) and not list(tmp_path.glob("s_*"))
