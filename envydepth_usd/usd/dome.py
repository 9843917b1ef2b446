"""Working inside someone else's stage: the usdview plugin's USD side.

- :func:`find_dome_light`: the selected DomeLight, else the stage's first.
- :func:`dome_texture_path`: its ``inputs:texture:file`` resolved through the
  stage's asset resolver (with the stage's resolver context bound, anchored
  to the layer that authored the value).
- :func:`author_reconstruction`: put a written output stage into the open
  stage, as a new sublayer of its root layer or of its session layer, so
  Hydra shows the proxies and lights at once. A small overlay layer beside
  the output stage does the placing: it sublayers the output stage, turns
  the original DomeLight off (``active = false``: its light is now the
  residual dome plus the VPLs, and counting both would double it) and puts
  ``/EnvyDepth`` at the dome's world transform (the probe frame is the
  dome's frame). Re-exporting reloads the layers instead of adding them
  again.
- :func:`light_count`, :func:`storm_light_warning`: Storm shades at most
  ``HDST_MAX_LIGHTS`` lights (16 by default).
- :func:`stage_representations`, :func:`show_representation`: the
  reconstruction's ``representation`` variants in the open stage, and
  switching them in its session layer (the files are not touched).
"""

from __future__ import annotations

import os
from pathlib import Path

from pxr import Ar, Gf, Sdf, Usd, UsdGeom, UsdLux

from ..errors import InputError
from .author import ROOT_PATH

__all__ = ["find_dome_light", "dome_texture_path", "author_reconstruction",
           "overlay_path_for", "light_count", "storm_light_limit", "storm_light_warning",
           "STORM_DEFAULT_MAX_LIGHTS", "TARGETS", "stage_representations",
           "show_representation"]

STORM_DEFAULT_MAX_LIGHTS = 16
TARGETS = ("sublayer", "session")


def _is_dome(prim) -> bool:
    return bool(prim) and prim.GetTypeName() in ("DomeLight", "DomeLight_1")


def _ours(prim) -> bool:
    """Under ``/EnvyDepth``: the residual dome of a reconstruction."""
    return prim.GetPath().HasPrefix(Sdf.Path(ROOT_PATH))


def find_dome_light(stage: Usd.Stage, selected=()) -> Usd.Prim | None:
    """The first DomeLight among ``selected`` prims (or their ancestors),
    else the stage's first active DomeLight, else its first inactive one
    (:func:`author_reconstruction` deactivates the dome it replaces), else
    None. The residual DomeLight of a reconstruction (under ``/EnvyDepth``)
    is never chosen: its probe is what is left, not what was captured."""
    for prim in selected or ():
        p = prim
        while p and not p.IsPseudoRoot():
            if _is_dome(p) and not _ours(p):
                return p
            p = p.GetParent()
    inactive = None
    for prim in Usd.PrimRange(stage.GetPseudoRoot(), Usd.PrimAllPrimsPredicate):
        if _is_dome(prim) and not _ours(prim):
            if prim.IsActive():
                return prim
            inactive = inactive or prim
    return inactive


def dome_texture_path(dome: Usd.Prim) -> Path:
    """Local file of the dome's texture, resolved as the stage resolves it.

    Raises
    ------
    InputError
        No texture authored, or it does not resolve to a local file.
    """
    where = str(dome.GetPath())
    attr = dome.GetAttribute("inputs:texture:file")
    value = attr.Get() if attr else None
    if value is None or not value.path:
        raise InputError("the DomeLight has no inputs:texture:file; give it a lat-long HDR "
                         "texture first", where)
    resolved = value.resolvedPath
    if not resolved:
        stage = dome.GetStage()
        spec_layer = next((s.layer for s in attr.GetPropertyStack() if s.HasDefaultValue()),
                          stage.GetRootLayer())
        anchored = Sdf.ComputeAssetPathRelativeToLayer(spec_layer, value.path)
        with Ar.ResolverContextBinder(stage.GetPathResolverContext()):
            resolved = str(Ar.GetResolver().Resolve(anchored))
    if not resolved or not Path(resolved).is_file():
        raise InputError(f"texture {value.path!r} does not resolve to a file "
                         f"({resolved or 'not found by the asset resolver'})", where)
    fmt = dome.GetAttribute("inputs:texture:format")
    if fmt and fmt.Get() not in (None, "automatic", "latlong"):
        raise InputError(f"texture format is {fmt.Get()!r}; EnvyDepth reads lat-long probes only",
                         where)
    return Path(resolved)


def overlay_path_for(recon_stage: Path) -> Path:
    recon_stage = Path(recon_stage)
    return recon_stage.with_name(recon_stage.stem + "_overlay.usda")


def author_reconstruction(stage: Usd.Stage, recon_stage, dome: Usd.Prim | None = None,
                          target: str = "sublayer") -> Path:
    """Add the output stage ``recon_stage`` to ``stage`` (see the module docstring).

    Parameters
    ----------
    stage : Usd.Stage
        The open stage.
    recon_stage : path
        An output stage written by :func:`~envydepth_usd.usd.write_stage`.
    dome : Usd.Prim, optional
        The DomeLight the probe came from; turned off and used to place
        ``/EnvyDepth``.
    target : {'sublayer', 'session'}
        A new sublayer of the root layer (saved with the stage), or of the
        session layer (this session only).

    Returns
    -------
    Path
        The overlay layer that was added (or reloaded).
    """
    if target not in TARGETS:
        raise InputError(f"unknown target {target!r}; expected one of {', '.join(TARGETS)}",
                         "target")
    recon_stage = Path(recon_stage).resolve()
    overlay = overlay_path_for(recon_stage)
    layer = Sdf.Layer.CreateAnonymous(".usda")
    layer.subLayerPaths.append("./" + recon_stage.name)
    if dome is not None:
        over = Sdf.CreatePrimInLayer(layer, dome.GetPath())
        over.specifier = Sdf.SpecifierOver
        over.active = False
        xf = UsdGeom.Xformable(dome).ComputeLocalToWorldTransform(Usd.TimeCode.Default())
        if not Gf.IsClose(xf, Gf.Matrix4d(1.0), 1e-9):
            root = Sdf.CreatePrimInLayer(layer, ROOT_PATH)
            root.specifier = Sdf.SpecifierOver
            op = Sdf.AttributeSpec(root, "xformOp:transform", Sdf.ValueTypeNames.Matrix4d)
            op.default = xf
            order = Sdf.AttributeSpec(root, "xformOpOrder", Sdf.ValueTypeNames.TokenArray,
                                      variability=Sdf.VariabilityUniform)
            order.default = ["xformOp:transform"]
    layer.comment = "EnvyDepth reconstruction: written by the usdview plugin"
    tmp = overlay.with_name(overlay.name + ".tmp.usda")
    layer.Export(str(tmp))
    os.replace(tmp, overlay)

    host = stage.GetRootLayer() if target == "sublayer" else stage.GetSessionLayer()
    ident = str(overlay)
    if target == "sublayer" and not host.anonymous:
        try:
            ident = "./" + os.path.relpath(overlay, Path(host.realPath).parent).replace(os.sep, "/")
        except ValueError:
            pass
    present = [p for p in host.subLayerPaths
               if Path(Sdf.ComputeAssetPathRelativeToLayer(host, p)).resolve() == overlay]
    for path in (recon_stage, overlay):          # a re-export: bring open layers up to date
        existing = Sdf.Layer.Find(str(path))
        if existing is not None:
            existing.Reload(force=True)
    if not present:
        host.subLayerPaths.insert(0, ident)
    return overlay


def light_count(stage: Usd.Stage) -> int:
    """Active, visible prims with the UsdLux LightAPI (what Storm counts)."""
    n = 0
    for prim in stage.Traverse():
        if prim.HasAPI(UsdLux.LightAPI):
            vis = UsdGeom.Imageable(prim).ComputeVisibility() if prim.IsA(UsdGeom.Imageable) else "inherited"
            n += vis != UsdGeom.Tokens.invisible
    return n


def storm_light_limit() -> int:
    """Storm's light cap: ``$HDST_MAX_LIGHTS``, else 16."""
    try:
        return int(os.environ.get("HDST_MAX_LIGHTS", STORM_DEFAULT_MAX_LIGHTS))
    except ValueError:
        return STORM_DEFAULT_MAX_LIGHTS


def storm_light_warning(count: int, limit: int | None = None) -> str | None:
    """The message to show when Storm will drop lights, else None."""
    limit = storm_light_limit() if limit is None else limit
    if count <= limit:
        return None
    return (f"The stage now has {count} lights but usdview's default renderer, Storm, shades at "
            f"most {limit} (HDST_MAX_LIGHTS) and drops the rest, so the lighting you see is "
            "incomplete. Ways around it: start usdview with HDST_MAX_LIGHTS set higher "
            f"(e.g. HDST_MAX_LIGHTS={max(2 * count, 64)} usdview …; `envydepth usdview` does it); "
            "set the lightRepresentation variant of layers you do not need lit to 'none' "
            "(their proxy and VPL points still show); show the emissive representation "
            "(EnvyDepth menu: no layer lights; Storm draws its proxies but lights other "
            "geometry only from the dome and the sun); or pick a renderer without the cap "
            "(RenderMan, Arnold, Cycles, … in usdview's renderer menu).")


def stage_representations(stage: Usd.Stage) -> tuple[tuple, str]:
    """The ``representation`` variants of the reconstruction at
    ``/EnvyDepth`` in ``stage`` and the one selected; ``((), "")`` when the
    stage has no reconstruction with the variant set (none added yet, or a
    format-1 output stage)."""
    from .emissive import REPRESENTATION_SET
    root = stage.GetPrimAtPath(ROOT_PATH)
    if not root or not root.GetVariantSets().HasVariantSet(REPRESENTATION_SET):
        return (), ""
    vset = root.GetVariantSets().GetVariantSet(REPRESENTATION_SET)
    return tuple(sorted(vset.GetVariantNames())), vset.GetVariantSelection()


def show_representation(stage: Usd.Stage, name: str) -> str:
    """Select representation ``name`` of the reconstruction in ``stage``'s
    session layer (the strongest opinion; no file changes, Hydra redraws);
    returns the one selected before.

    Raises
    ------
    InputError
        If the stage holds no reconstruction with the variant set, or not
        that representation.
    """
    from .emissive import REPRESENTATION_SET
    names, before = stage_representations(stage)
    if not names:
        raise InputError("the stage has no EnvyDepth reconstruction with representations "
                         "(write one with Annotate Dome Light…, or open a stage written by "
                         "'envydepth extract')", str(ROOT_PATH))
    if name not in names:
        raise InputError(f"the reconstruction has no {name!r} representation (it has "
                         f"{', '.join(names)})", str(ROOT_PATH))
    with Usd.EditContext(stage, stage.GetSessionLayer()):
        stage.GetPrimAtPath(ROOT_PATH).GetVariantSets().GetVariantSet(
            REPRESENTATION_SET).SetVariantSelection(name)
    return before
