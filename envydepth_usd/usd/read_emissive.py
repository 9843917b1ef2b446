"""Read the ``representation`` variant set and the emissive representation.

:func:`read_emissive` rebuilds an
:class:`~envydepth_usd.emissive.EmissiveRepresentation` from a stage's
``emissive`` variant (:mod:`.emissive` describes it): each layer's
``Emissive`` mesh (points, faces, ``primvars:st``, ``envydepth:lattice``),
its texture through the bound material (``emissiveColor`` <- UsdUVTexture
``inputs:file``) and the filled dome, images read by
:mod:`envydepth_usd.imagefile`. A surface's ``pixels`` are the lattice
cells its faces span in ``st`` (each face covers the cells between its
corners' texture coordinates), and ``filled`` is their union.

A representation other than the one selected is read from a second stage
composed on the same root layer with that variant selected in its session
layer (:func:`composed_with`): the file is not changed, and the stage read
is not recomposed (switching a variant of an open stage recomposes every
prim below ``/EnvyDepth``, thousands of lights, twice: set and clear).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from pxr import Sdf, Usd, UsdGeom, UsdShade

from ..errors import InputError
from .names import LATTICE_ATTRIBUTE, MESH_NAME, REPRESENTATION_SET, ROOT_PATH

if TYPE_CHECKING:
    import numpy as np

__all__ = ["representation_names", "selected_representation", "composed_with",
           "resolved_asset", "asset_file", "emissive_summary", "read_emissive", "covered_pixels"]

def _vset(stage: Usd.Stage):
    root = stage.GetPrimAtPath(ROOT_PATH)
    if not root or not root.GetVariantSets().HasVariantSet(REPRESENTATION_SET):
        return None
    return root.GetVariantSets().GetVariantSet(REPRESENTATION_SET)


def representation_names(stage: Usd.Stage) -> tuple:
    """The stage's representations, ``lights`` first; ``("lights",)`` for a
    format-1 stage (no variant set)."""
    vset = _vset(stage)
    if vset is None:
        return ("lights",)
    names = list(vset.GetVariantNames())
    return tuple(sorted(names, key=lambda n: (n != "lights", n != "emissive", n)))


def selected_representation(stage: Usd.Stage) -> str:
    """The representation selected (``lights`` for a format-1 stage)."""
    vset = _vset(stage)
    return vset.GetVariantSelection() if vset is not None else "lights"


def composed_with(stage: Usd.Stage, name: str) -> Usd.Stage:
    """``stage`` composed with representation ``name`` selected.

    ``stage`` itself when ``name`` is selected already, or when the stage
    has no such variant (a format-1 stage: ``lights`` alone); else a second
    stage on the same root layer (already open: only the composition is
    new) whose session layer, a copy of ``stage``'s, selects ``name``.
    """
    vset = _vset(stage)
    if vset is None or name not in vset.GetVariantNames() or vset.GetVariantSelection() == name:
        return stage
    session = Sdf.Layer.CreateAnonymous(".usda")
    session.TransferContent(stage.GetSessionLayer())
    Sdf.CreatePrimInLayer(session, ROOT_PATH).variantSelections[REPRESENTATION_SET] = name
    return Usd.Stage.Open(stage.GetRootLayer(), session, stage.GetPathResolverContext(),
                          Usd.Stage.LoadAll)


def resolved_asset(stage: Usd.Stage, value: Sdf.AssetPath) -> Path:
    """The absolute path of an asset path of the stage's root layer: USD's
    resolution, else (the file is missing) anchored to the root layer."""
    if value.resolvedPath:
        return Path(value.resolvedPath).resolve()
    return Path(Sdf.ComputeAssetPathRelativeToLayer(stage.GetRootLayer(), value.path)).resolve()


def _texture_shader(mesh_prim: Usd.Prim):
    """The UsdUVTexture feeding the bound material's ``emissiveColor``."""
    material, _ = UsdShade.MaterialBindingAPI(mesh_prim).ComputeBoundMaterial()
    if not material:
        return None
    surface = material.ComputeSurfaceSource()[0]
    emissive = surface.GetInput("emissiveColor") if surface else None
    if not emissive:
        return None
    sources = emissive.GetConnectedSources()[0]
    return UsdShade.Shader(sources[0].source.GetPrim()) if sources else None


def asset_file(stage: Usd.Stage, path: Path, layer_prim_path: str) -> Path | None:
    """The texture file of a layer's ``Emissive`` mesh (composed as the stage
    is now), None when the layer has no mesh."""
    prim = stage.GetPrimAtPath(f"{layer_prim_path}/{MESH_NAME}")
    if not prim:
        return None
    shader = _texture_shader(prim)
    value = shader.GetInput("file").Get() if shader and shader.GetInput("file") else None
    if not isinstance(value, Sdf.AssetPath) or not value.path:
        raise InputError(f"{prim.GetPath()} has no emissive texture (a material:binding to a "
                         "UsdPreviewSurface whose emissiveColor reads a UsdUVTexture)", str(path))
    return resolved_asset(stage, value)


def _mesh_arrays(prim: Usd.Prim, path: Path):
    import numpy as np
    mesh = UsdGeom.Mesh(prim)
    points = np.asarray(mesh.GetPointsAttr().Get() or [], dtype=np.float64).reshape(-1, 3)
    counts = np.asarray(mesh.GetFaceVertexCountsAttr().Get() or [], dtype=np.int32)
    indices = np.asarray(mesh.GetFaceVertexIndicesAttr().Get() or [], dtype=np.int32)
    st_value = UsdGeom.PrimvarsAPI(prim).GetPrimvar("st").Get()
    st = np.asarray(st_value if st_value is not None else [], dtype=np.float32).reshape(-1, 2)
    if len(st) != len(points) or counts.sum() != len(indices) or (
            len(indices) and (indices.min() < 0 or indices.max() >= len(points))):
        raise InputError(f"{prim.GetPath()}: its points, primvars:st and faces do not agree "
                         f"({len(points)} points, {len(st)} st, {len(counts)} faces, "
                         f"{len(indices)} indices); re-export the stage", str(path))
    lattice = prim.GetAttribute(LATTICE_ATTRIBUTE).Get() if prim.HasAttribute(
        LATTICE_ATTRIBUTE) else None
    return points, st, counts, indices, int(lattice or 1)


def covered_pixels(st: np.ndarray, counts: np.ndarray, indices: np.ndarray, shape) -> np.ndarray:
    """``(H, W)`` bool: the lattice cells each face spans in ``st`` (between
    its corners' rounded pixel coordinates)."""
    import numpy as np
    h, w = int(shape[0]), int(shape[1])
    mask = np.zeros((h, w), dtype=bool)
    if len(counts) == 0:
        return mask
    col = np.rint(st[:, 0].astype(np.float64) * w).astype(np.int64)
    row = np.rint((1.0 - st[:, 1].astype(np.float64)) * h).astype(np.int64)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    c0 = np.minimum.reduceat(col[indices], starts)
    c1 = np.maximum.reduceat(col[indices], starts)
    r0 = np.minimum.reduceat(row[indices], starts)
    r1 = np.maximum.reduceat(row[indices], starts)
    span_r, span_c = int((r1 - r0).max()), int((c1 - c0).max())
    for dr in range(max(span_r, 1)):
        for dc in range(max(span_c, 1)):
            ok = (r0 + dr < r1) & (c0 + dc < c1)
            mask[np.clip(r0[ok] + dr, 0, h - 1), (c0[ok] + dc) % w] = True
    return mask


def read_emissive(stage: Usd.Stage, path: Path, prim_paths: dict, textures: dict,
                  filled: Path):
    """The stage's emissive representation (module docstring); ``prim_paths``
    and ``textures`` by layer name and ``filled`` the dome, as
    :func:`.read.read_stage` found them; ``stage`` composed with any
    representation (:func:`composed_with`)."""
    import numpy as np
    from ..emissive import EmissiveRepresentation, EmissiveSurface
    from ..imagefile import read_image

    dome, _ = read_image(filled)
    shape = dome.shape[:2]
    surfaces = []
    stage = composed_with(stage, "emissive")
    for name, prim_path in prim_paths.items():
        prim = stage.GetPrimAtPath(f"{prim_path}/{MESH_NAME}")
        if not prim or name not in textures:
            continue
        points, st, counts, indices, lattice = _mesh_arrays(prim, path)
        texture, _ = read_image(textures[name])
        if texture.shape[:2] != shape:
            raise InputError(f"the emissive texture of {name!r} is "
                             f"{texture.shape[1]}x{texture.shape[0]}, the dome "
                             f"{shape[1]}x{shape[0]}", str(textures[name]))
        surfaces.append(EmissiveSurface(
            name=name, points=points, st=st, face_vertex_counts=counts,
            face_vertex_indices=indices, pixels=covered_pixels(st, counts, indices, shape),
            texture=np.ascontiguousarray(texture[..., :3], dtype=np.float32),
            lattice=lattice))
    covered = np.zeros(shape, dtype=bool)
    for s in surfaces:
        covered |= s.pixels
    return EmissiveRepresentation(surfaces=surfaces,
                                  dome=np.ascontiguousarray(dome[..., :3], dtype=np.float32),
                                  filled=covered)


def emissive_summary(stage: Usd.Stage, layer_prim_path: str, texture: Path | None) -> str:
    """``envydepth info``'s line for a layer's emissive surface; ``stage``
    composed with any representation, best with ``emissive``
    (:func:`composed_with`)."""
    stage = composed_with(stage, "emissive")
    prim = stage.GetPrimAtPath(f"{layer_prim_path}/{MESH_NAME}")
    if not prim:
        return "no surface (its pixels stay in the dome)"
    mesh = UsdGeom.Mesh(prim)
    faces = len(mesh.GetFaceVertexCountsAttr().Get() or [])
    vertices = len(mesh.GetPointsAttr().Get() or [])
    lattice = prim.GetAttribute(LATTICE_ATTRIBUTE).Get() if prim.HasAttribute(
        LATTICE_ATTRIBUTE) else "?"
    where = "(no texture)" if texture is None else (
        f"{texture.name}{'' if texture.is_file() else ' (missing)'}")
    return f"{faces} faces, {vertices} vertices, lattice {lattice}, texture {where}"
