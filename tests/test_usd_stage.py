"""The output stage, format 2 (docs/formats/output-stage.md): layout, schema,
round trip through :func:`read_stage`, proxy mesh, renderer-facing lights,
atomic writes and USD validation.

Every reconstruction here is built by hand from the lat-long geometry, with
no pipeline: a 32 x 16 probe with a floor (horizontal_plane, height -1, the
bottom rows all the way round) and a wall (vertical_plane z = -2, behind the
probe, a block of pixels that straddles the u seam, with a hole).
"""

from __future__ import annotations

import json
import pickle
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import envydepth_usd.usd as eusd  # registers the schema before any stage
from envydepth_usd.annotations import parse_annotations
from envydepth_usd.errors import InputError
from envydepth_usd.latlong import pixel_directions, pixel_solid_angles
from envydepth_usd.reconstruction import LayerResult, Reconstruction, VPLSet
from envydepth_usd.usd import author, read_stage, describe_stage, write_stage

from pxr import Gf, Sdf, Usd, UsdGeom, UsdLux, UsdValidation  # noqa: E402

REPO_ROOT = Path(__file__).resolve().parent.parent
H, W = 16, 32


# --------------------------------------------------------------------------
# synthetic reconstructions

def _vpls_on_plane(radiance, pixels, normal, plane_point):
    """VPLs of ``pixels`` on the plane through ``plane_point`` with unit
    ``normal`` (facing the probe): ray/plane intersection and
    I = L dOmega d^2 / cos(theta)."""
    h, w = radiance.shape[:2]
    dirs = pixel_directions(h, w)[pixels[:, 0], pixels[:, 1]]
    omega = pixel_solid_angles(h, w)[pixels[:, 0], pixels[:, 1]]
    n = np.asarray(normal, dtype=np.float64)
    t = (np.asarray(plane_point) @ n) / (dirs @ n)
    assert np.all(t > 0)
    pos = dirs * t[:, None]
    cos = -(dirs @ n)                      # n . (-y/|y|)
    assert np.all(cos > 0)
    L = radiance[pixels[:, 0], pixels[:, 1]].astype(np.float64)
    intensity = L * (omega * t * t / cos)[:, None]
    return VPLSet(positions=pos, normals=np.broadcast_to(n, pos.shape).copy(),
                  intensity=intensity, radiance=L, solid_angle=omega, distance=t,
                  pixels=pixels.astype(np.int64))


def _mask_pixels(mask):
    r, c = np.nonzero(mask)
    return np.stack([r, c], axis=1)


def make_recon(tmp_path: Path, *, h=H, w=W, wall=True, seed=1234) -> Reconstruction:
    """A floor (rows >= 5/8 of the height, every column) and, optionally, a
    wall z = -2 on rows h/4..h/2-1, columns w-3..w-1 and 0..2 (across the
    seam) minus one hole pixel; plus a distant sky layer."""
    rng = np.random.default_rng(seed)      # fixed seed: radiance values only
    radiance = rng.uniform(0.2, 3.0, size=(h, w, 3)).astype(np.float32)
    (tmp_path / "probes").mkdir(exist_ok=True)
    doc = {"format": "envydepth-annotations", "version": 1,
           "probe": "probes/room.exr", "probe_colorspace": None,
           "selection": {"sigma_r": 0.05},
           "layers": [
               {"name": "floor", "primitive": {"type": "horizontal_plane", "height": -1.0},
                "strokes": [{"mode": "include", "radius_deg": 2.0,
                             "points": [[0.1, 0.9], [0.3, 0.92]]}]},
               {"name": "back wall #1", "primitive": {"type": "vertical_plane", "distance": 2.0,
                                                      "max_distance": 9.5},
                "strokes": []},
               {"name": "sky", "primitive": {"type": "distant"}, "strokes": []}]}
    ann = parse_annotations(doc, source=tmp_path / "session.json")

    owner = np.full((h, w), -1, dtype=np.int64)
    floor_mask = np.zeros((h, w), bool)
    floor_mask[(5 * h) // 8:, :] = True
    owner[floor_mask] = 0
    floor = _vpls_on_plane(radiance, _mask_pixels(floor_mask), (0.0, 1.0, 0.0), (0.0, -1.0, 0.0))
    layers = [LayerResult(layer=ann.layers[0], selection=floor_mask, local=floor_mask,
                          vpls=floor, missed=0, geometry={})]
    wall_mask = np.zeros((h, w), bool)
    if wall:
        rows = slice(h // 4, h // 2)
        wall_mask[rows, :3] = True
        wall_mask[rows, w - 3:] = True
        wall_mask[h // 4 + 1, 1] = False   # a hole: removes 4 blocks
        owner[wall_mask] = 1
        wall_vpls = _vpls_on_plane(radiance, _mask_pixels(wall_mask), (0.0, 0.0, 1.0),
                                   (0.0, 0.0, -2.0))
        sel = wall_mask.copy()
        sel[h // 4, w // 2] = True         # one owned pixel that "missed"
        layers.append(LayerResult(layer=ann.layers[1], selection=sel, local=wall_mask,
                                  vpls=wall_vpls, missed=1,
                                  geometry={"normal": [0.0, 0.0, 1.0], "distance": 2.0,
                                            "plane_axis": [0.0, 0.0, -1.0]}))
    layers.append(LayerResult(layer=ann.layers[2], selection=np.zeros((h, w), bool),
                              local=np.zeros((h, w), bool), vpls=VPLSet.empty()))
    residual = radiance.copy()
    residual[owner >= 0] = 0.0
    return Reconstruction(annotations=ann, radiance=radiance, residual=residual,
                          owner=owner, layers=layers)


def _residual_name(recon, stem="room"):
    return f"{stem}_residual.{author.residual_digest(recon.residual, recon.colorspace or None)}.exr"


def brute_force_blocks(mask):
    """Fully selected 2x2 blocks, columns wrapping, by plain loops."""
    h, w = mask.shape
    return sum(1 for r in range(h - 1) for c in range(w)
               if mask[r, c] and mask[r, (c + 1) % w] and mask[r + 1, c]
               and mask[r + 1, (c + 1) % w])


def vpl_irradiance_at_origin(vpls):
    """sum_i I_i max(0, cos theta_i) / d_i^2, one VPL at a time."""
    total = np.zeros(3)
    for y, n, i in zip(vpls.positions, vpls.normals, vpls.intensity):
        d = np.linalg.norm(y)
        cos = max(0.0, float(np.dot(n, -y / d)))
        total += i * cos / d ** 2
    return total


@pytest.fixture
def recon(tmp_path):
    return make_recon(tmp_path)


@pytest.fixture(params=[".usda", ".usdc"])
def written(request, tmp_path, recon):
    out = tmp_path / "out"
    out.mkdir()
    path = write_stage(recon, out / f"room{request.param}")
    return path, recon


# --------------------------------------------------------------------------
# schema

def test_schema_registered_before_any_stage():
    # A fresh interpreter: importing envydepth_usd.usd must be enough.
    code = (
        "import envydepth_usd.usd\n"
        "from pxr import Usd\n"
        "s = Usd.Stage.CreateInMemory()\n"
        "p = s.DefinePrim('/X', 'Xform')\n"
        "assert p.ApplyAPI('EnvyDepthLayerAPI')\n"
        "assert p.HasAPI('EnvyDepthLayerAPI')\n"
        "print(p.GetAttribute('envydepth:primitive').Get(),"
        " p.GetAttribute('envydepth:maxDistance').Get())\n")
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO_ROOT, capture_output=True,
                         text=True, check=True)
    assert out.stdout.split() == ["horizontal_plane", "0.0"]


def test_schema_in_process():
    assert eusd.register_schema() is True
    assert eusd.register_schema() is True            # idempotent
    stage = Usd.Stage.CreateInMemory()
    prim = stage.DefinePrim("/L", "Xform")
    assert prim.ApplyAPI("EnvyDepthLayerAPI")
    assert "EnvyDepthLayerAPI" in prim.GetAppliedSchemas()
    expected = {
        "envydepth:primitive": ("token", "horizontal_plane", Sdf.VariabilityUniform),
        "envydepth:layerName": ("string", "", Sdf.VariabilityVarying),
        "envydepth:height": ("float", 0.0, Sdf.VariabilityVarying),
        "envydepth:distance": ("float", 0.0, Sdf.VariabilityVarying),
        "envydepth:reference": ("string", "", Sdf.VariabilityVarying),
        "envydepth:maxDistance": ("float", 0.0, Sdf.VariabilityVarying),
        "envydepth:normal": ("vector3f", (0, 0, 0), Sdf.VariabilityVarying),
        "envydepth:footAzimuths": ("float[]", [], Sdf.VariabilityVarying),
        "envydepth:footDistances": ("float[]", [], Sdf.VariabilityVarying),
        "envydepth:pixelCount": ("int", 0, Sdf.VariabilityVarying),
        "envydepth:vplCount": ("int", 0, Sdf.VariabilityVarying),
        "envydepth:missedCount": ("int", 0, Sdf.VariabilityVarying),
    }
    assert set(author.SCHEMA_ATTRIBUTES) == set(expected)
    for name, (type_name, fallback, variability) in expected.items():
        attr = prim.GetAttribute(name)
        assert attr, name
        assert str(attr.GetTypeName()) == type_name, name
        value = attr.Get()
        assert (list(value) if type_name in ("float[]", "vector3f") else value) == \
            (list(fallback) if isinstance(fallback, (tuple, list)) else fallback), name
        assert attr.GetVariability() == variability, name
        assert attr.GetDisplayGroup() and attr.GetDisplayName(), name
        assert attr.GetDocumentation(), name
        assert author.SCHEMA_ATTRIBUTES[name][0] == attr.GetTypeName(), name
    assert list(prim.GetAttribute("envydepth:primitive").GetMetadata("allowedTokens")) == \
        ["horizontal_plane", "vertical_plane", "extrusion"]


def _layer_props(layer_path: Path):
    layer = Sdf.Layer.OpenAsAnonymous(str(layer_path))
    spec = layer.GetPrimAtPath("/EnvyDepthLayerAPI")
    out = {}
    for a in spec.attributes:
        out[a.name] = (str(a.typeName), a.default if not hasattr(a.default, "__len__")
                       or isinstance(a.default, str) else list(a.default),
                       a.variability, a.GetInfo("displayGroup"), a.GetInfo("displayName"),
                       " ".join(a.documentation.split()),
                       list(a.allowedTokens) if a.HasInfo("allowedTokens") else None)
    return out


def test_generated_schema_matches_source():
    # generatedSchema.usda is hand-written; it must say what schema.usda says.
    src = _layer_props(REPO_ROOT / "schemas" / "schema.usda")
    gen = _layer_props(REPO_ROOT / "schemas" / "generatedSchema.usda")
    assert src == gen
    src_layer = Sdf.Layer.OpenAsAnonymous(str(REPO_ROOT / "schemas" / "schema.usda"))
    glob = src_layer.GetPrimAtPath("/GLOBAL").customData
    assert glob["libraryName"] == "envyDepthUsd"
    assert glob["libraryPrefix"] == "EnvyDepthUsd"
    assert glob["skipCodeGeneration"] is True
    info = json.loads("\n".join(line for line in
                                (REPO_ROOT / "schemas" / "plugInfo.json").read_text().splitlines()
                                if not line.lstrip().startswith("#")))
    types = info["Plugins"][0]["Info"]["Types"]
    assert list(types) == ["EnvyDepthUsdEnvyDepthLayerAPI"]
    t = types["EnvyDepthUsdEnvyDepthLayerAPI"]
    assert t["alias"] == {"UsdSchemaBase": "EnvyDepthLayerAPI"}
    assert t["schemaIdentifier"] == "EnvyDepthLayerAPI"
    assert t["schemaKind"] == "singleApplyAPI"
    assert t["bases"] == ["UsdAPISchemaBase"]


# --------------------------------------------------------------------------
# layout

def test_layout(written):
    path, recon = written
    stage = Usd.Stage.Open(str(path))
    layer = stage.GetRootLayer()
    assert layer.defaultPrim == "EnvyDepth"
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.y
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    assert stage.GetPrimAtPath("/EnvyDepth").GetTypeName() == "Xform"

    # the file format follows the extension
    head = path.read_bytes()[:9]
    assert head == (b"#usda 1.0" if path.suffix == ".usda" else b"PXR-USDC\x00")

    dome = stage.GetPrimAtPath("/EnvyDepth/Distant")
    assert dome.GetTypeName() == "DomeLight"
    light = UsdLux.DomeLight(dome)
    tex = light.GetTextureFileAttr().Get()
    # the residual's name carries the hash of its pixels (author.residual_digest)
    digest = author.residual_digest(recon.residual, recon.colorspace or None)
    assert tex.path == f"./room_residual.{digest}.exr"
    assert light.GetTextureFormatAttr().Get() == "latlong"
    assert light.GetIntensityAttr().Get() == 1.0
    residual = path.parent / f"room_residual.{digest}.exr"
    assert residual.is_file()
    assert Path(tex.resolvedPath).resolve() == residual.resolve()
    from envydepth_usd.imagefile import read_image
    img, _ = read_image(residual)
    np.testing.assert_array_equal(img, recon.residual)

    layers = stage.GetPrimAtPath("/EnvyDepth/Layers")
    assert [c.GetName() for c in layers.GetChildren()] == ["floor", "back_wall__1"]
    for lr, child in zip(recon.local_layers, layers.GetChildren()):
        assert child.GetTypeName() == "Xform"
        assert child.HasAPI("EnvyDepthLayerAPI")
        assert "EnvyDepthLayerAPI" in child.GetAppliedSchemas()
        assert child.GetChild("Proxy").GetTypeName() == "Mesh"
        assert child.GetChild("VPLs").GetTypeName() == "Points"
        assert child.GetChild("Lights").IsValid()
        pts = UsdGeom.Points(child.GetChild("VPLs"))
        n = len(lr.vpls)
        assert len(pts.GetPointsAttr().Get()) == n
        assert len(pts.GetNormalsAttr().Get()) == n
        assert len(pts.GetWidthsAttr().Get()) == n
        assert pts.GetWidthsInterpolation() == "vertex"
        pv = UsdGeom.PrimvarsAPI(pts).GetPrimvar("envydepth:radiantIntensity")
        assert pv.GetTypeName() == Sdf.ValueTypeNames.Color3fArray
        assert pv.GetInterpolation() == "vertex"
        assert pts.GetExtentAttr().Get() is not None
        mesh = UsdGeom.Mesh(child.GetChild("Proxy"))
        color = mesh.GetDisplayColorPrimvar()
        assert color.GetInterpolation() == "vertex"
        np.testing.assert_allclose(np.asarray(color.Get()), lr.vpls.radiance, rtol=1e-6)
        assert mesh.GetExtentAttr().Get() is not None

    data = layer.customLayerData
    assert data["envydepth:format"] == author.FORMAT_VERSION == 2
    assert data["envydepth:workingColorspace"] == recon.colorspace
    doc = json.loads(data["envydepth:annotations"])
    assert doc["probe"] == "../probes/room.exr"
    expected = recon.annotations.to_dict()
    expected["probe"] = "../probes/room.exr"
    assert doc == expected


@pytest.mark.parametrize("variant", ["disks", "spheres", "instanced", "none"])
def test_only_lights_render_proxies_and_vpls_are_guides(written, variant):
    # A renderer that draws the default and render purposes (Hydra's final
    # render, Blender's importer with its defaults) must find no geometry in
    # the stage that could shut out the dome or cover a light: the Proxy and
    # VPLs prims are guides, every light keeps the default purpose.
    path, recon = written
    stage = Usd.Stage.Open(str(path))
    for child in stage.GetPrimAtPath("/EnvyDepth/Layers").GetChildren():
        lights = child.GetChild("Lights")
        lights.GetVariantSets().GetVariantSet("lightRepresentation").SetVariantSelection(variant)
        for name in ("Proxy", "VPLs"):
            prim = child.GetChild(name)
            assert UsdGeom.Imageable(prim).GetPurposeAttr().Get() == UsdGeom.Tokens.guide
            assert UsdGeom.Imageable(prim).ComputePurpose() == UsdGeom.Tokens.guide
    rendered = (UsdGeom.Tokens.default_, UsdGeom.Tokens.render)
    prims = list(Usd.PrimRange.Stage(stage, Usd.TraverseInstanceProxies()))
    drawn_geometry = [p.GetPath() for p in prims if p.IsA(UsdGeom.Gprim)
                      and UsdGeom.Imageable(p).ComputePurpose() in rendered]
    assert drawn_geometry == []
    lights = [p for p in prims if p.HasAPI(UsdLux.LightAPI)]
    assert any(p.IsA(UsdLux.DomeLight) for p in lights)
    if variant != "none":
        assert len(lights) > 1
    for p in lights:
        assert UsdGeom.Imageable(p).ComputePurpose() == UsdGeom.Tokens.default_, p.GetPath()
        assert UsdGeom.Imageable(p).ComputeVisibility() == UsdGeom.Tokens.inherited, p.GetPath()


def test_schema_attribute_values(written):
    path, recon = written
    stage = Usd.Stage.Open(str(path))
    floor = stage.GetPrimAtPath("/EnvyDepth/Layers/floor")
    wall = stage.GetPrimAtPath("/EnvyDepth/Layers/back_wall__1")
    g = lambda p, n: p.GetAttribute(n).Get()  # noqa: E731
    assert g(floor, "envydepth:primitive") == "horizontal_plane"
    assert g(floor, "envydepth:height") == -1.0
    assert g(floor, "envydepth:layerName") == "floor"
    assert tuple(g(floor, "envydepth:normal")) == (0.0, 1.0, 0.0)
    assert g(floor, "envydepth:pixelCount") == 6 * W
    assert g(floor, "envydepth:vplCount") == 6 * W
    assert g(floor, "envydepth:missedCount") == 0
    assert not floor.GetAttribute("envydepth:distance").HasAuthoredValue()
    assert g(floor, "envydepth:distance") == 0.0       # fallback from the schema
    assert g(wall, "envydepth:primitive") == "vertical_plane"
    assert g(wall, "envydepth:layerName") == "back wall #1"
    assert g(wall, "envydepth:distance") == 2.0
    assert g(wall, "envydepth:maxDistance") == 9.5
    assert tuple(g(wall, "envydepth:normal")) == (0.0, 0.0, 1.0)
    assert g(wall, "envydepth:vplCount") == len(recon.local_layers[1].vpls)
    assert g(wall, "envydepth:pixelCount") == len(recon.local_layers[1].vpls) + 1
    assert g(wall, "envydepth:missedCount") == 1


def test_extrusion_attributes(tmp_path):
    recon = make_recon(tmp_path, wall=False)
    doc = recon.annotations.to_dict()
    doc["layers"].insert(1, {"name": "walls", "primitive": {"type": "extrusion",
                                                            "reference": "floor"},
                             "strokes": []})
    ann = parse_annotations(doc, source=recon.annotations.source)
    az = np.pi - 2 * np.pi * (np.arange(W) + 0.5) / W
    walls = LayerResult(layer=ann.layers[1], selection=np.zeros((H, W), bool),
                        local=np.zeros((H, W), bool), vpls=VPLSet.empty(), missed=0,
                        geometry={"foot_azimuths": az.astype(np.float32),
                                  "foot_distances": np.full(W, 2.5, np.float32)})
    recon.annotations = ann
    recon.layers.insert(1, walls)
    path = write_stage(recon, tmp_path / "ext.usda")
    stage = Usd.Stage.Open(str(path))
    prim = stage.GetPrimAtPath("/EnvyDepth/Layers/walls")
    assert prim.GetAttribute("envydepth:primitive").Get() == "extrusion"
    assert prim.GetAttribute("envydepth:reference").Get() == "floor"
    np.testing.assert_allclose(np.asarray(prim.GetAttribute("envydepth:footAzimuths").Get()),
                               az, rtol=1e-6)
    np.testing.assert_allclose(np.asarray(prim.GetAttribute("envydepth:footDistances").Get()), 2.5)
    # an empty layer still has the whole layout, and no lights
    assert prim.GetChild("Proxy").GetTypeName() == "Mesh"
    assert prim.GetChild("VPLs").GetTypeName() == "Points"
    assert not prim.GetChild("Lights").GetChildren()
    contents = read_stage(path)
    assert len(contents.layers["walls"]) == 0
    assert contents.layer_attributes["walls"]["envydepth:reference"] == "floor"


# --------------------------------------------------------------------------
# round trip

def test_read_stage_round_trip(written):
    path, recon = written
    contents = read_stage(path)
    assert contents.stage_path == path.resolve()
    assert contents.residual_path == (path.parent / _residual_name(recon)).resolve()
    assert contents.format == author.FORMAT_VERSION == 2
    assert contents.working_colorspace == recon.colorspace
    # the document comes back with its probe rebased on the stage's folder ...
    expected = recon.annotations.to_dict()
    expected["probe"] = "../probes/room.exr"
    assert contents.annotations.to_dict() == expected
    # ... so it still points at the same file
    assert contents.annotations.probe_path().resolve() == \
        recon.annotations.probe_path().resolve()
    assert list(contents.layers) == ["floor", "back wall #1"]
    for lr in recon.local_layers:
        got, want = contents.layers[lr.name], lr.vpls
        for field in ("positions", "normals", "intensity", "radiance", "solid_angle",
                      "distance"):
            np.testing.assert_allclose(getattr(got, field), getattr(want, field),
                                       rtol=1e-5, atol=1e-7, err_msg=field)
        np.testing.assert_array_equal(got.pixels, want.pixels)
        assert got.pixels.dtype == np.int64
        attrs = contents.layer_attributes[lr.name]
        assert attrs["envydepth:layerName"] == lr.name
        assert attrs["envydepth:primitive"] == lr.layer.primitive.type
        assert attrs["envydepth:vplCount"] == len(lr.vpls)
    assert contents.layer_attributes["back wall #1"]["envydepth:normal"] == (0.0, 0.0, 1.0)
    assert contents.prim_paths["back wall #1"] == "/EnvyDepth/Layers/back_wall__1"


def test_describe_stage(written):
    path, recon = written
    text = describe_stage(path)
    assert str(path.resolve()) in text
    assert "floor [horizontal_plane, height -1 m" in text
    assert "back wall #1 [vertical_plane, distance 2 m" in text
    assert f"pixels {6 * W}, VPLs {6 * W}, missed 0" in text
    assert f"{_residual_name(recon)} ({W}x{H}," in text
    assert (f"lightRepresentation = disks ({6 * W} DiskLights); "
            "variants: disks, spheres, instanced, none") in text
    assert "distant layers (in the residual): sky" in text
    power = recon.local_layers[0].vpls.total_power()
    assert f"{power[0]:.4g}" in text


# --------------------------------------------------------------------------
# proxy mesh

def test_proxy_mesh(written):
    path, recon = written
    stage = Usd.Stage.Open(str(path))
    for lr, name in zip(recon.local_layers, ("floor", "back_wall__1")):
        mesh = UsdGeom.Mesh(stage.GetPrimAtPath(f"/EnvyDepth/Layers/{name}/Proxy"))
        counts = np.asarray(mesh.GetFaceVertexCountsAttr().Get())
        idx = np.asarray(mesh.GetFaceVertexIndicesAttr().Get()).reshape(-1, 4)
        pts = np.asarray(mesh.GetPointsAttr().Get(), dtype=np.float64)
        assert np.all(counts == 4)
        assert len(counts) == brute_force_blocks(lr.local) > 0
        assert mesh.GetOrientationAttr().Get() == UsdGeom.Tokens.rightHanded
        p = pts[idx]
        normal = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
        centre = p.mean(axis=1)
        assert np.all(np.einsum("ij,ij->i", normal, -centre) > 0)
        # the quads' pixels are 2x2 neighbours, seam included
        pix = lr.vpls.pixels[idx]
        rows, cols = pix[..., 0], pix[..., 1]
        assert np.all(rows.max(1) - rows.min(1) == 1)
        dc = (cols.max(1) - cols.min(1))
        assert np.all((dc == 1) | (dc == W - 1))
    # the wall straddles the seam: 4 rows x 6 columns, 5 column gaps of
    # which one is across the seam, minus the 4 blocks of the hole
    wall = recon.local_layers[1].local
    assert brute_force_blocks(wall) == 3 * 5 - 4


def test_proxy_faces_wraps_seam():
    mask = np.zeros((4, 8), bool)
    mask[1:3, 7] = True
    mask[1:3, 0] = True
    pixels = _mask_pixels(mask)
    dirs = pixel_directions(4, 8)[pixels[:, 0], pixels[:, 1]]
    quads = author.proxy_faces(pixels, dirs * 2.0, (4, 8))
    assert quads.shape == (1, 4)
    assert {tuple(pixels[i]) for i in quads[0]} == {(1, 7), (1, 0), (2, 7), (2, 0)}


# --------------------------------------------------------------------------
# renderer-facing lights

def _facing_irradiance(lights):
    """sum_k I_k max(0, cos theta_k) / d_k^2 of cosine-lobe lights: what a
    receiver at the origin facing each light gets from it."""
    d = np.linalg.norm(lights.positions, axis=1)
    cos = np.maximum(-np.einsum("ij,ij->i", lights.axes, lights.positions) / d, 0.0)
    return (lights.intensity * (cos / d ** 2)[:, None]).sum(axis=0)


@pytest.mark.parametrize("budget", [3, 4096])
def test_lights_variants(tmp_path, recon, budget):
    from envydepth_usd.usd.lights import read_lights
    from envydepth_usd.vpl import vpl_irradiance
    path = write_stage(recon, tmp_path / "room.usdc", lights=budget)
    stage = Usd.Stage.Open(str(path))
    total = 0
    for lr, name in zip(recon.local_layers, ("floor", "back_wall__1")):
        lights = f"/EnvyDepth/Layers/{name}/Lights"
        vset = stage.GetPrimAtPath(lights).GetVariantSets().GetVariantSet("lightRepresentation")
        assert vset.GetVariantSelection() == "disks"
        assert list(vset.GetVariantNames()) == sorted(["disks", "spheres", "instanced", "none"])
        want = vpl_irradiance_at_origin(lr.vpls)
        counts = {}
        for variant in ("disks", "spheres", "instanced"):
            got = read_lights(stage, lights, variant)
            counts[variant] = len(got)
            luminance = np.array([0.2126, 0.7152, 0.0722])
            # each cluster light gives its cluster's irradiance to a receiver at
            # the origin facing it (exact but for float32 storage; the
            # PointInstancer's orientations are half floats, ~1e-3 rad)
            np.testing.assert_allclose(_facing_irradiance(got) @ luminance, want @ luminance,
                                       rtol=2e-3 if variant == "instanced" else 1e-4)
            if variant != "instanced":           # the palette approximates colour
                np.testing.assert_allclose(_facing_irradiance(got), want, rtol=1e-4)
            if budget >= len(lr.vpls):           # one light per VPL: the VPLs themselves
                normals = np.array([[0, 1, 0], [0, 0, 1], [0.6, 0.8, 0], [0, -0.6, 0.8]])
                from envydepth_usd.lights import light_irradiance
                x = np.array([[0.3, 0.2, -0.4]])
                E = light_irradiance(got, x, normals)
                np.testing.assert_allclose(E @ luminance,
                                           vpl_irradiance(lr.vpls, x, normals) @ luminance,
                                           rtol=2e-3 if variant == "instanced" else 1e-4)
        assert counts["disks"] == counts["spheres"] == counts["instanced"]
        total += counts["disks"]
        assert len(read_lights(stage, lights, "none")) == 0
        assert vset.GetVariantSelection() == "disks"      # reading left the file's choice
    assert total == min(budget, sum(len(lr.vpls) for lr in recon.local_layers))


def test_light_prims(tmp_path, recon):
    path = write_stage(recon, tmp_path / "room.usda", lights=5)
    stage = Usd.Stage.Open(str(path))
    lights = stage.GetPrimAtPath("/EnvyDepth/Layers/floor/Lights")
    vset = lights.GetVariantSets().GetVariantSet("lightRepresentation")
    vset.SetVariantSelection("spheres")
    spheres = [p for p in lights.GetChildren()]
    assert spheres and all(p.GetTypeName() == "SphereLight" for p in spheres)
    for p in spheres:
        assert "ShapingAPI" in p.GetAppliedSchemas()
        shaping = UsdLux.ShapingAPI(p)
        assert shaping.GetShapingConeAngleAttr().Get() == 90.0
        assert shaping.GetShapingFocusAttr().Get() == 1.0
        light = UsdLux.SphereLight(p)
        assert light.GetNormalizeAttr().Get() is False
        assert not light.GetTreatAsPointAttr().Get()     # Blender would drop the radius
        assert np.isclose(max(light.GetColorAttr().Get()), 1.0)
        # local -Z (the emission axis) points up, away from the floor
        m = UsdGeom.Xformable(p).ComputeLocalToWorldTransform(Usd.TimeCode.Default())
        axis = m.TransformDir(Gf.Vec3d(0, 0, -1))
        np.testing.assert_allclose(np.asarray(axis), [0, 1, 0], atol=1e-6)
    vset.SetVariantSelection("instanced")
    inst = UsdGeom.PointInstancer(lights.GetChild("Instancer"))
    protos = inst.GetPrototypesRel().GetTargets()
    assert 1 <= len(protos) <= len(spheres)
    assert all(stage.GetPrimAtPath(t).GetTypeName() == "SphereLight" for t in protos)
    colours = {tuple(np.round(stage.GetPrimAtPath(t).GetAttribute("inputs:color").Get(), 5))
               for t in protos}
    assert len(colours) <= 16
    assert len(inst.GetProtoIndicesAttr().Get()) == len(spheres)
    vset.SetVariantSelection("disks")
    assert all(p.GetTypeName() == "DiskLight" for p in lights.GetChildren())
    # neighbouring lights never overlap: radius min(5 cm, d / 4, half the
    # equal-area radius of the cluster's surface), in cluster order
    from envydepth_usd.lights import allocate_budget, reduce_vpls
    share = allocate_budget([lr.vpls for lr in recon.local_layers], 5)[0]
    floor = reduce_vpls(recon.local_layers[0].vpls, share)
    want = np.minimum(np.minimum(0.05, 0.25 * np.linalg.norm(floor.positions, axis=1)),
                      0.5 * floor.radii)
    got = [UsdLux.DiskLight(p).GetRadiusAttr().Get() for p in lights.GetChildren()]
    np.testing.assert_allclose(got, want, rtol=1e-6)


def test_bad_light_budget(tmp_path, recon):
    for bad in (0, -3, 2.5, True):
        with pytest.raises(InputError, match="light budget"):
            write_stage(recon, tmp_path / "room.usda", lights=bad)
    assert not (tmp_path / "room.usda").exists()


# --------------------------------------------------------------------------
# errors and atomicity

@pytest.mark.parametrize("name", ["room.usdz", "room.exr", "room", "room.USDA.txt"])
def test_bad_extension(tmp_path, recon, name):
    with pytest.raises(InputError) as e:
        write_stage(recon, tmp_path / name)
    ext = Path(name).suffix
    assert (repr(ext) if ext else "no extension") in str(e.value)
    assert not list(tmp_path.glob("room*"))


def test_usd_extension_writes_crate(tmp_path, recon):
    path = write_stage(recon, tmp_path / "room.usd")
    assert path.read_bytes()[:8] == b"PXR-USDC"
    assert (tmp_path / _residual_name(recon)).is_file()


def test_missing_folder(tmp_path, recon):
    with pytest.raises(InputError) as e:
        write_stage(recon, tmp_path / "nope" / "room.usda")
    assert "does not exist" in str(e.value)


def test_failed_write_leaves_previous_files(tmp_path, recon, monkeypatch):
    path = write_stage(recon, tmp_path / "room.usdc")
    files = sorted(p.name for p in tmp_path.iterdir() if p.is_file())
    assert _residual_name(recon) in files and len(files) > 3     # + the emissive textures
    before = {name: (tmp_path / name).read_bytes() for name in files}
    seen = []

    def broken_export(layer, tmp, fmt, final):
        # the new textures are complete under their own names by now; write
        # half a stage, then fail
        seen.extend(sorted(p.name for p in tmp_path.iterdir() if p.is_file()))
        tmp.write_bytes(b"PXR-USDC half a stage")
        raise RuntimeError("disk full")

    monkeypatch.setattr(author, "_export_layer", broken_export)
    other = make_recon(tmp_path, seed=99)
    with pytest.raises(RuntimeError, match="disk full"):
        write_stage(other, path)
    assert _residual_name(other) in seen and set(files) < set(seen)
    assert {n: (tmp_path / n).read_bytes() for n in files} == before
    # neither the half stage nor the new textures, which no stage refers to, stay
    assert sorted(p.name for p in tmp_path.iterdir() if p.is_file()) == files


def test_rewrites_keep_one_residual_per_stage(tmp_path):
    # The same content keeps its residual file (same name, same bytes); new
    # content gets a new one and the old, now unreferenced, is removed; a
    # stage of the same stem but another extension keeps its own.
    a, b = make_recon(tmp_path, seed=1), make_recon(tmp_path, seed=2)
    write_stage(a, tmp_path / "room.usdc")
    first = (tmp_path / _residual_name(a)).read_bytes()
    write_stage(a, tmp_path / "room.usdc")
    assert (tmp_path / _residual_name(a)).read_bytes() == first
    write_stage(a, tmp_path / "room.usda")          # shares a's residual
    write_stage(b, tmp_path / "room.usdc")
    names = sorted(p.name for p in tmp_path.glob("room_residual.*"))
    assert names == sorted([_residual_name(a), _residual_name(b)])
    write_stage(b, tmp_path / "room.usda")
    assert sorted(p.name for p in tmp_path.glob("room_residual.*")) == [_residual_name(b)]
    assert read_stage(tmp_path / "room.usda").residual_path.is_file()


def test_a_non_finite_value_is_refused_and_the_folder_left_as_it_was(tmp_path, recon):
    import dataclasses
    path = write_stage(recon, tmp_path / "room.usda")
    before = sorted((p.name, p.read_bytes()) for p in tmp_path.iterdir() if p.is_file())
    lr = recon.local_layers[0]
    intensity = np.array(lr.vpls.intensity, dtype=np.float64)
    intensity[3, 1] = 1e39                      # beyond float32
    bad_vpls = dataclasses.replace(lr.vpls, intensity=intensity)
    layers = [dataclasses.replace(l, vpls=bad_vpls) if l is lr else l for l in recon.layers]
    bad = dataclasses.replace(recon, layers=layers, residual=recon.residual * 0.5)
    with pytest.raises(InputError) as e:
        write_stage(bad, path)
    assert "non-finite" in str(e.value) and str(path) in str(e.value)
    assert "/EnvyDepth/Layers/floor" in str(e.value)
    after = sorted((p.name, p.read_bytes()) for p in tmp_path.iterdir() if p.is_file())
    assert after == before


@pytest.mark.parametrize("content, why", [
    (None, "not found"),
    (b"this is not usd", "not a USD file"),
    (b"#usda 1.0\ndef Xform \"Other\" {}\n", "not an EnvyDepth stage"),
    (b"#usda 1.0\n(\n customLayerData = {string \"envydepth:annotations\" = \"{}\"}\n)\n"
     b"def Xform \"Other\" {}\n", "not an EnvyDepth stage"),
    (b"#usda 1.0\ndef Xform \"EnvyDepth\" {}\n", "not an EnvyDepth stage"),
])
def test_read_errors(tmp_path, content, why):
    path = tmp_path / "x.usda"
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(InputError) as e:
        read_stage(path)
    assert why in str(e.value)
    assert str(path) in str(e.value)


def test_read_errors_other_files(tmp_path):
    p = tmp_path / "notes.json"
    p.write_text("{}")
    with pytest.raises(InputError, match="not a USD file"):
        read_stage(p)
    with pytest.raises(InputError, match="not a file"):
        read_stage(tmp_path)


# --------------------------------------------------------------------------
# validation

def test_usd_validation(written):
    # UsdUtils.ComplianceChecker is gone from usd-core 26.11; its rules moved
    # to the UsdValidation framework (stage metadata, encapsulation, schema
    # types, composition errors, missing references, usdz packaging, ...),
    # which is run here with every registered validator. None is excluded:
    # the usdz-package validators also pass on a plain .usda/.usdc, as they
    # only report problems inside packages.
    path, _ = written
    stage = Usd.Stage.Open(str(path))
    _validate(stage)
    # every light variant, selected in the session layer
    for variant in ("spheres", "instanced", "none"):
        with Usd.EditContext(stage, stage.GetSessionLayer()):
            for prim in stage.Traverse():
                if prim.GetName() == "Lights":
                    prim.GetVariantSets().GetVariantSet("lightRepresentation") \
                        .SetVariantSelection(variant)
        _validate(stage)


def _validate(stage):
    registry = UsdValidation.ValidationRegistry()
    validators = registry.GetOrLoadAllValidators()
    names = {v.GetMetadata().name for v in validators}
    assert {"usdValidation:StageMetadataChecker", "usdGeomValidators:StageMetadataChecker",
            "usdUtilsValidators:MissingReferenceValidator",
            "usdLuxValidators:EncapsulationRulesValidator",
            "usdGeomValidators:EncapsulationChecker"} <= names
    errors = UsdValidation.ValidationContext(validators).Validate(stage)
    report = [f"{e.GetValidator().GetMetadata().name}: {e.GetMessage()}"
              for e in errors if not e.HasNoError()]
    assert report == []


def test_reread_after_overwrite_with_stage_open(tmp_path):
    path = tmp_path / "room.usda"
    write_stage(make_recon(tmp_path, seed=1), path)
    held = Usd.Stage.Open(str(path))          # e.g. a viewer still has it open
    second = make_recon(tmp_path, seed=2)
    write_stage(second, path)
    got = read_stage(path).layers["floor"]
    np.testing.assert_allclose(got.intensity, second.local_layers[0].vpls.intensity, rtol=1e-5)
    assert held.GetPrimAtPath("/EnvyDepth/Layers/floor")


def test_writes_the_same_file_without_schema_registry(tmp_path, recon):
    # If a stage was made before envydepth_usd.usd was imported, the schema
    # registry lacks the plugin: writing warns but produces the same file.
    ref = write_stage(recon, tmp_path / "ref.usda")
    recon_path = tmp_path / "recon.pkl"
    recon_path.write_bytes(pickle.dumps(recon))
    code = (
        "import pickle, sys, warnings\n"
        "from pxr import Usd, UsdGeom\n"
        "UsdGeom.Xform.Define(Usd.Stage.CreateInMemory(), '/A')\n"  # builds the registry
        "assert Usd.SchemaRegistry().FindAppliedAPIPrimDefinition('CollectionAPI')\n"
        "import envydepth_usd.usd as u\n"
        "assert not u.register_schema()\n"
        "r = pickle.loads(open(sys.argv[1], 'rb').read())\n"
        "with warnings.catch_warnings(record=True) as w:\n"
        "    warnings.simplefilter('always')\n"
        "    u.write_stage(r, sys.argv[2])\n"
        "assert any('not registered' in str(x.message) for x in w), w\n"
        "c = u.read_stage(sys.argv[2])\n"
        "assert list(c.layers) == ['floor', 'back wall #1']\n")
    out = tmp_path / "ref2.usda"
    subprocess.run([sys.executable, "-c", code, str(recon_path), str(out)], cwd=REPO_ROOT,
                   check=True, capture_output=True, text=True)
    body = lambda p: re.sub(r"ref2_(residual|filled|emissive)\.", r"ref_\1.", p.read_text())  # noqa: E731
    assert body(out) == body(ref)


# --------------------------------------------------------------------------
# progress and speed

def test_progress_is_reported(tmp_path, recon):
    calls = []
    write_stage(recon, tmp_path / "p.usda", progress=lambda f, m: calls.append((f, m)))
    fractions = [f for f, _ in calls]
    assert fractions[0] == 0.0 and fractions[-1] == 1.0
    assert fractions == sorted(fractions)
    assert all(isinstance(m, str) and m for _, m in calls)


def test_fully_local_1024x512_round_trips(tmp_path):
    # ~500k VPLs on one floor-and-ceiling pair: every one is written and read
    # back. (How long the write takes is measured in benchmarks/bench_extract.py.)
    h, w = 512, 1024
    rng = np.random.default_rng(0)
    radiance = rng.uniform(0.1, 2.0, size=(h, w, 3)).astype(np.float32)
    doc = {"format": "envydepth-annotations", "version": 1, "probe": "p.exr",
           "layers": [{"name": "ceiling", "primitive": {"type": "horizontal_plane", "height": 2.0}},
                      {"name": "floor", "primitive": {"type": "horizontal_plane", "height": -1.5}}]}
    ann = parse_annotations(doc, source=tmp_path / "a.json")
    top = np.zeros((h, w), bool)
    top[: h // 2] = True
    layers = []
    for lay, mask, n, pt in ((ann.layers[0], top, (0, -1.0, 0), (0, 2.0, 0)),
                             (ann.layers[1], ~top, (0, 1.0, 0), (0, -1.5, 0))):
        layers.append(LayerResult(layer=lay, selection=mask, local=mask,
                                  vpls=_vpls_on_plane(radiance, _mask_pixels(mask), n, pt)))
    recon = Reconstruction(annotations=ann, radiance=radiance,
                           residual=np.zeros_like(radiance),
                           owner=np.where(top, 0, 1), layers=layers)
    assert recon.vpl_count() == h * w
    write_stage(recon, tmp_path / "big.usdc")
    contents = read_stage(tmp_path / "big.usdc")
    assert sum(len(v) for v in contents.layers.values()) == h * w
