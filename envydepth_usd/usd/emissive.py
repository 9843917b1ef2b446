"""The ``representation`` variant set: ``lights`` and ``emissive``.

:func:`author_representations` authors the variant set on ``/EnvyDepth``
(docs/formats/output-stage.md, "Representations"). Everything the two
representations share (the dome, the sun, each layer's schema attributes,
``Proxy``, ``VPLs`` and ``Lights``) is authored outside the variants; the
variants hold only what differs:

``lights``
    ``over Distant``: ``inputs:texture:file = @./<stem>_residual.<hash8>.exr@``,
    the residual (zero where local layers took pixels). Nothing else: the
    composed ``lights`` stage is format 1's layout.
``emissive``
    - ``over Distant``: ``inputs:texture:file = @./<stem>_filled.<hash8>.exr@``,
      the distant pixels plus the invented background behind the local layers;
    - ``over Layers/<name>/Lights (active = false)``: no renderer-facing light;
    - ``def Mesh Layers/<name>/Emissive``: the layer's surface on its primitive
      (welded to its neighbours' where layers meet) over the pixels it
      covers: ``points``, ``faceVertexCounts`` / ``faceVertexIndices``,
      vertex ``primvars:st`` (texCoord2f, lat-long),
      ``subdivisionScheme = "none"``, ``doubleSided = false``, ``extent``,
      ``uniform int envydepth:lattice`` (pixels per cell side), and
      ``material:binding`` to
    - ``def Material Layers/<name>/EmissiveMaterial``: ``Surface``
      (UsdPreviewSurface: ``emissiveColor`` <- ``Texture.outputs:rgb``,
      ``diffuseColor = (0, 0, 0)``, ``roughness = 1``, ``metallic = 0``,
      ``ior = 1``), ``Texture`` (UsdUVTexture of
      ``@./<stem>_emissive.<hash8>.exr@``, ``sourceColorSpace = "raw"``,
      ``wrapS = "repeat"``, ``wrapT = "clamp"``, ``st`` <- ``St.outputs:result``)
      and ``St`` (UsdPrimvarReader_float2, ``varname = "st"``).

Why the dome's texture lives in the variants: a variant's opinion is weaker
than the same layer's local opinion (LIVRPS), so a texture authored outside
the variants could not be switched by them.

The material emits the texture and reflects nothing: black ``diffuseColor``,
and ``ior = 1`` makes UsdPreviewSurface's Fresnel reflectance
``((ior - 1) / (ior + 1))^2`` zero, so a receiver sees the probe's radiance on
the surface and no highlight of the scene's own lights. ``doubleSided`` is
false: the surfaces face the probe centre (``rightHanded`` winding), and
from behind (outside the room) a rasterizer culls them, so a viewer outside
looks in. Path tracers generally let the back occlude too.

``st`` follows the DomeLight lat-long convention with USD's origin at the
image's lower-left corner (:mod:`envydepth_usd.emissive.representation`), so
a texture is the probe-sized image :class:`EmissiveSurface` holds; ``wrapS``
repeats across the u seam (the lat-long image is periodic there), ``wrapT``
clamps at the poles.

Every texture is named by a hash of its pixels like the residual
(:mod:`.residual`): ``<stem>_filled.<hash8>.exr`` for the dome and
``<stem>_emissive.<hash8>.exr`` per layer (two layers with the same texture
share the file), written atomically with the stage and removed when no
stage of the same stem refers to them any more.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pxr import Sdf, Tf, Usd, UsdGeom, UsdLux, UsdShade, Vt

from ..annotations import sanitize_prim_name
from ..errors import InputError
from .geometry import bounds, vec3f
from .names import LATTICE_ATTRIBUTE, MESH_NAME, REPRESENTATION_SET
from .residual import residual_digest, texture_path_for

__all__ = ["REPRESENTATION_SET", "REPRESENTATIONS", "DEFAULT_REPRESENTATION", "Texture",
           "EmissiveFiles", "plan_emissive", "check_representation", "author_representations",
           "select_representation", "MATERIAL_NAME", "MESH_NAME", "LATTICE_ATTRIBUTE"]

#: The variants of :data:`REPRESENTATION_SET` (on ``/EnvyDepth``), in authoring order.
REPRESENTATIONS = ("lights", "emissive")
#: The variant selected unless asked otherwise.
DEFAULT_REPRESENTATION = "lights"

MATERIAL_NAME = "EmissiveMaterial"

_T = Sdf.ValueTypeNames


@dataclass(frozen=True)
class Texture:
    """An EXR beside the stage: where it goes and the float32 pixels it holds
    (None where only its name is needed: the stage is built from names)."""

    path: Path
    pixels: np.ndarray | None


@dataclass(frozen=True)
class EmissiveFiles:
    """The emissive representation and the textures it is written with.

    Attributes
    ----------
    representation : EmissiveRepresentation
    dome : Texture
        The filled dome, ``<stem>_filled.<hash8>.exr``.
    layers : dict of str to Texture
        Each surface's radiance (keyed by the surface's name),
        ``<stem>_emissive.<hash8>.exr``.
    """

    representation: object
    dome: Texture
    layers: dict

    def textures(self) -> list[Texture]:
        """Every texture, each file once, the dome first."""
        out, seen = [], set()
        for t in (self.dome, *self.layers.values()):
            if t.path not in seen:
                seen.add(t.path)
                out.append(t)
        return out


def check_representation(name) -> str:
    """``name`` if it is one of :data:`REPRESENTATIONS`, else an InputError."""
    if name not in REPRESENTATIONS:
        raise InputError(f"the representation must be one of {', '.join(REPRESENTATIONS)}, "
                         f"found {name!r}", "--representation")
    return name


def _image(a, shape, what: str) -> np.ndarray:
    a = np.ascontiguousarray(a, dtype=np.float32)
    if a.shape != (*shape, 3):
        raise InputError(f"{what} must be an RGB image of {shape[1]}x{shape[0]} pixels like "
                         f"the residual, found shape {a.shape}")
    return a


def plan_emissive(stage_path: Path, emissive, shape, colorspace) -> EmissiveFiles:
    """The textures of ``emissive`` (an EmissiveRepresentation) beside
    ``stage_path``, named by their content; nothing is written.

    Raises
    ------
    InputError
        If the dome or a texture is not an ``shape`` RGB image, or two
        surfaces have the same name.
    """
    shape = tuple(int(s) for s in shape)
    dome = _image(emissive.dome, shape, "the emissive dome")
    layers = {}
    for s in emissive.surfaces:
        if s.name in layers:
            raise InputError(f"two emissive surfaces are named {s.name!r}")
        pixels = _image(s.texture, shape, f"the emissive texture of {s.name!r}")
        layers[s.name] = Texture(texture_path_for(stage_path, "emissive",
                                                  residual_digest(pixels, colorspace)), pixels)
    return EmissiveFiles(
        representation=emissive,
        dome=Texture(texture_path_for(stage_path, "filled", residual_digest(dome, colorspace)),
                     dome),
        layers=layers)


def _asset(path: Path) -> Sdf.AssetPath:
    return Sdf.AssetPath(f"./{path.name}")


def author_representations(stage: Usd.Stage, root: Sdf.Path, residual: Path,
                           emissive: EmissiveFiles | None, layer_names,
                           selected: str = DEFAULT_REPRESENTATION) -> None:
    """Author the ``representation`` variant set on ``root``.

    Parameters
    ----------
    stage : Usd.Stage
        The stage being built: ``root/Distant`` and ``root/Layers/<name>``
        (with ``Lights``) exist.
    root : Sdf.Path
        ``/EnvyDepth``.
    residual : Path
        The residual EXR (the ``lights`` dome).
    emissive : EmissiveFiles or None
        The ``emissive`` variant's content; None authors ``lights`` alone.
    layer_names : iterable of str
        The local layers' names (their ``Lights`` are deactivated in
        ``emissive``); every surface's name must be one of them.
    selected : str
        The variant selected.
    """
    selected = check_representation(selected)
    names = list(layer_names)
    if emissive is None and selected != "lights":
        raise InputError(f"the {selected!r} representation was asked for, but the stage is "
                         "written without it")
    vset = stage.GetPrimAtPath(root).GetVariantSets().AddVariantSet(REPRESENTATION_SET)
    distant = root.AppendChild("Distant")
    layers = root.AppendChild("Layers")
    for variant in REPRESENTATIONS if emissive is not None else ("lights",):
        vset.AddVariant(variant)
        vset.SetVariantSelection(variant)
        with vset.GetVariantEditContext():
            if variant == "lights":
                _dome_texture(stage, distant, residual)
                continue
            _dome_texture(stage, distant, emissive.dome.path)
            for name in names:
                stage.OverridePrim(layers.AppendChild(sanitize_prim_name(name))
                                   .AppendChild("Lights")).SetActive(False)
            known = set(names)
            for surface in emissive.representation.surfaces:
                if surface.name not in known:
                    raise ValueError(f"emissive surface {surface.name!r} is no local layer")
                layer = layers.AppendChild(sanitize_prim_name(surface.name))
                material = _author_material(stage, layer.AppendChild(MATERIAL_NAME),
                                            emissive.layers[surface.name].path)
                _author_mesh(stage, layer.AppendChild(MESH_NAME), surface, material)
    vset.SetVariantSelection(selected)


def _dome_texture(stage: Usd.Stage, distant: Sdf.Path, texture: Path) -> None:
    UsdLux.DomeLight(stage.GetPrimAtPath(distant)).CreateTextureFileAttr(_asset(texture))


def _author_mesh(stage: Usd.Stage, path: Sdf.Path, surface, material: UsdShade.Material):
    points = np.asarray(surface.points, dtype=np.float64).reshape(-1, 3)
    st = np.ascontiguousarray(np.asarray(surface.st, dtype=np.float32).reshape(-1, 2))
    counts = np.ascontiguousarray(np.asarray(surface.face_vertex_counts, dtype=np.int32).ravel())
    indices = np.ascontiguousarray(np.asarray(surface.face_vertex_indices,
                                              dtype=np.int32).ravel())
    if len(st) != len(points):
        raise ValueError(f"emissive surface {surface.name!r}: {len(st)} st for "
                         f"{len(points)} points")
    if counts.sum() != len(indices):
        raise ValueError(f"emissive surface {surface.name!r}: face vertex counts sum to "
                         f"{counts.sum()} for {len(indices)} indices")
    mesh = UsdGeom.Mesh.Define(stage, path)
    mesh.CreatePointsAttr(vec3f(points))
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(counts))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(indices))
    mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    mesh.CreateDoubleSidedAttr(False)
    if len(points):
        mesh.CreateExtentAttr(bounds(points))
    primvar = UsdGeom.PrimvarsAPI(mesh.GetPrim()).CreatePrimvar(
        "st", _T.TexCoord2fArray, UsdGeom.Tokens.vertex)
    primvar.Set(Vt.Vec2fArray.FromNumpy(st))
    mesh.GetPrim().CreateAttribute(LATTICE_ATTRIBUTE, _T.Int, True,
                                   Sdf.VariabilityUniform).Set(int(surface.lattice))
    UsdShade.MaterialBindingAPI.Apply(mesh.GetPrim()).Bind(material)
    return mesh


def _author_material(stage: Usd.Stage, path: Sdf.Path, texture: Path) -> UsdShade.Material:
    material = UsdShade.Material.Define(stage, path)
    reader = UsdShade.Shader.Define(stage, path.AppendChild("St"))
    reader.CreateIdAttr("UsdPrimvarReader_float2")
    reader.CreateInput("varname", _T.String).Set("st")
    st = reader.CreateOutput("result", _T.Float2)

    image = UsdShade.Shader.Define(stage, path.AppendChild("Texture"))
    image.CreateIdAttr("UsdUVTexture")
    image.CreateInput("file", _T.Asset).Set(_asset(texture))
    image.CreateInput("sourceColorSpace", _T.Token).Set("raw")
    image.CreateInput("wrapS", _T.Token).Set("repeat")
    image.CreateInput("wrapT", _T.Token).Set("clamp")
    image.CreateInput("st", _T.Float2).ConnectToSource(st)
    rgb = image.CreateOutput("rgb", _T.Float3)

    surface = UsdShade.Shader.Define(stage, path.AppendChild("Surface"))
    surface.CreateIdAttr("UsdPreviewSurface")
    surface.CreateInput("emissiveColor", _T.Color3f).ConnectToSource(rgb)
    surface.CreateInput("diffuseColor", _T.Color3f).Set((0.0, 0.0, 0.0))
    surface.CreateInput("roughness", _T.Float).Set(1.0)
    surface.CreateInput("metallic", _T.Float).Set(0.0)
    surface.CreateInput("ior", _T.Float).Set(1.0)
    material.CreateSurfaceOutput().ConnectToSource(surface.CreateOutput("surface", _T.Token))
    return material


def select_representation(path, name: str) -> str:
    """Select representation ``name`` in a stage file, in place; returns the
    one selected before.

    Only the variant selection on ``/EnvyDepth`` changes (the textures stay
    as they are); the file is rewritten atomically (:mod:`envydepth_usd.atomic`).

    Raises
    ------
    InputError
        Naming the file: missing, not a USD layer, no ``representation``
        variant set (a format-1 stage: re-export it), no such variant, or
        not writable.
    """
    from .. import atomic
    from ..atomic import check_writable
    check_representation(name)
    path = Path(path)
    if not path.is_file():
        raise InputError("stage file not found; check the path", str(path))
    try:
        layer = Sdf.Layer.OpenAsAnonymous(str(path))
    except Tf.ErrorException:
        layer = None
    if layer is None:
        raise InputError("not a USD file USD can open", str(path))
    spec = layer.GetPrimAtPath(Sdf.Path("/EnvyDepth"))
    vset = spec.variantSets.get(REPRESENTATION_SET) if spec else None
    if vset is None:
        raise InputError(f"the stage has no {REPRESENTATION_SET!r} variant set (format 1, or "
                         "not an EnvyDepth stage): only the lights representation; export it "
                         "again with 'envydepth extract' to get the emissive one", str(path))
    if name not in vset.variants:
        raise InputError(f"the stage has no {name!r} representation (it has "
                         f"{', '.join(sorted(vset.variants))})", str(path))
    before = spec.variantSelections.get(REPRESENTATION_SET, "")
    if before == name:
        return before
    check_writable(path)
    spec.variantSelections[REPRESENTATION_SET] = name
    # a .usd keeps its encoding (crate unless it was text)
    args = {"format": _usd_encoding(path)} if path.suffix.lower() == ".usd" else {}
    with atomic.atomic_path(path) as tmp:
        if not layer.Export(str(tmp), comment="", args=args):
            raise InputError("cannot write the stage (USD reported a failure)", str(path))
    return before


def _usd_encoding(path: Path) -> str:
    with open(path, "rb") as f:
        return "usda" if f.read(8).startswith(b"#usda") else "usdc"
