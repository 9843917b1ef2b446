"""Write a reconstruction as an output stage, format 2.

:func:`write_stage` turns a :class:`~envydepth_usd.reconstruction.Reconstruction`
into the stage that docs/formats/output-stage.md specifies, plus the distant
residual as an EXR beside it. The layout is a contract read by pipelines:

==================================  ===========  ==========================================
prim                                type         content
==================================  ===========  ==========================================
``/EnvyDepth`` (defaultPrim)        Xform        the probe frame: origin = probe centre,
                                                 +Y up, metres
``/EnvyDepth``                      variant set  ``representation``: ``lights`` (the
                                                 default, :data:`DEFAULT_REPRESENTATION`)
                                                 and ``emissive`` (:mod:`.emissive`)
``/EnvyDepth/Distant``              DomeLight    ``inputs:texture:format = "latlong"``,
                                                 ``inputs:intensity = 1``;
                                                 ``inputs:texture:file`` in each
                                                 representation: ``lights``
                                                 ``@./<stem>_residual.<hash8>.exr@``
``/EnvyDepth/Sun``, ``Sun1``, ...   DistantLight a compact distant source, when there is
                                                 one (:mod:`.sun`)
``/EnvyDepth/Layers``               Scope        groups the local layers
``/EnvyDepth/Layers/<name>``        Xform        ``EnvyDepthLayerAPI`` applied
                                                 (schemas/schema.usda)
``.../<name>/Proxy``                Mesh         the primitive's surface over the layer's
                                                 pixels, vertex ``primvars:displayColor``
                                                 = linear radiance; ``purpose = "guide"``
``.../<name>/VPLs``                 Points       ``purpose = "guide"``; one point per VPL:
                                                 ``points``,
                                                 ``normals``, ``widths`` and vertex
                                                 primvars ``envydepth:radiantIntensity``
                                                 (color3f), ``envydepth:solidAngle``
                                                 (float, sr), ``envydepth:pixel`` (int2,
                                                 row and column)
``.../<name>/Lights``               Xform        variant set ``lightRepresentation``:
                                                 ``disks`` (selected), ``spheres``,
                                                 ``instanced``, ``none``
==================================  ===========  ==========================================

``<name>`` is :func:`~envydepth_usd.annotations.sanitize_prim_name` of the
layer's name; the original is kept in ``envydepth:layerName``. The root layer
has ``upAxis = "Y"``, ``metersPerUnit = 1`` and ``customLayerData`` with
``envydepth:format`` (2), ``envydepth:workingColorspace`` (the colour space of
every radiance and intensity in the stage) and ``envydepth:annotations``: the
annotation document as JSON, its ``probe`` path rewritten relative to the
stage's folder (absolute when no relative path exists; a document without
a ``source`` has its probe resolved against the current directory first), so
the stage alone reopens for editing.

Units
-----
Lengths are metres in the probe frame. Radiance is the probe's linear
radiance in the working colour space; ``envydepth:radiantIntensity`` is
``I = L dOmega d^2 / cos(theta)`` (radiance x m^2, see
:mod:`envydepth_usd.reconstruction`). A VPL's ``width`` is the diameter of a
disc with the area of its pixel's footprint on the primitive,
``sqrt(4 A / pi)`` with ``A = dOmega d^2 / cos(theta)``.

Proxy mesh
----------
Vertices at the VPL positions, a quad per 2 x 2 block of the layer's pixels,
wound toward the probe centre (:mod:`.geometry`).

Purpose
-------
``Proxy`` and ``VPLs`` have ``purpose = "guide"`` (:data:`GUIDE_PURPOSE`):
they describe the light, they are not scene geometry. Rendered as ordinary
geometry they would shut the dome out and cover the lights standing on
them. Hydra draws guides only when asked for the ``guide`` render tag
(usdview: *Display Guide*, off by default) and Blender's USD importer skips
them by default (``import_guide=False``). The lights and the dome keep the
default purpose.

Renderer-facing lights
----------------------
``Lights`` carries the variant set ``lightRepresentation`` (``disks``
selected, ``spheres``, ``instanced``, ``none``): the layer's VPLs reduced to
its share of the stage's light budget (``lights``, default
:data:`~envydepth_usd.lights.DEFAULT_BUDGET`) by
:func:`~envydepth_usd.lights.reduce_vpls`, authored by
:mod:`envydepth_usd.usd.lights` (emission model and UsdLux semantics there).

Atomicity
---------
The stage and its textures (the residual and the emissive representation's
filled dome and layer radiances) are switched together by one rename. Each
texture's name carries a hash of its content,
``<stem>_residual.<hash8>.exr`` (:func:`residual_path_for`), ``_filled.``,
``_emissive.`` (:mod:`.emissive`), so a new texture never overwrites one the
previous stage uses. The textures are computed and written on a second
thread (:mod:`.textures`: each atomically, under its final name; skipped
when a file of that name and content is already there) while the stage is
built in memory referring to their names; the stage is written to a
temporary file beside them and, once every texture is written, renamed over
the old stage in one ``os.replace``: the commit. Only then are textures of this stage's
naming that no stage of the same stem refers to any more removed (the old
stage's, or one orphaned by a killed run). A failure or a kill at any point
leaves either the old stage with its old textures or the new stage with its
new textures, all complete; the probe and the annotation document are never
written nor removed. Temporary
files of a killed run are removed by the next write into the folder
(:func:`~envydepth_usd.atomic.remove_stale_temps`).

Every value of the stage is checked finite before the stage is written: an
overflow (a radiance times a squared distance beyond float32) is an
:class:`~envydepth_usd.errors.InputError` naming the prim, never an ``inf``
in the file (the textures already written for it are then removed).
"""

from __future__ import annotations

import json
import math
import os
import warnings
from dataclasses import dataclass
from pathlib import Path
from collections.abc import Callable

import numpy as np
from pxr import Gf, Sdf, Tf, Usd, UsdGeom, UsdLux, Vt

from ..annotations import Annotations, sanitize_prim_name
from .. import atomic
from ..atomic import check_writable
from ..errors import EnvyDepthWarning, InputError
from ..lights import DEFAULT_BUDGET, allocate_budget, reduce_vpls
from ..reconstruction import LayerResult, Reconstruction
from ..timing import step
from .finite import FiniteChecks, non_finite_attributes
from .geometry import GUIDE_PURPOSE, author_proxy, author_vpls, proxy_faces, vec3f
from .lights import DEFAULT_VARIANT, VARIANT_SET, VARIANTS, BulkLights, lights_layer, place_lights
from .emissive import (DEFAULT_REPRESENTATION, REPRESENTATION_SET, REPRESENTATIONS,
                       EmissiveFiles, author_representations, check_representation)
from .sun import author_suns
from .residual import (STAGE_EXTENSIONS, is_residual_name, remove_unreferenced_residuals,
                       residual_digest, residual_path_for)
from .names import (DISTANT_PATH, FORMAT_VERSION, KEY_ANNOTATIONS, KEY_COLORSPACE, KEY_FORMAT,
                    LAYERS_PATH, READ_FORMATS, ROOT_PATH, tf_message)
from .textures import TextureWrite, plan_residual, plan_textures

__all__ = ["FORMAT_VERSION", "READ_FORMATS", "STAGE_EXTENSIONS", "ROOT_PATH", "DISTANT_PATH",
           "LAYERS_PATH", "VARIANT_SET", "VARIANTS", "DEFAULT_VARIANT",
           "SCHEMA_ATTRIBUTES", "GUIDE_PURPOSE", "WrittenStage", "write_stage",
           "write_stage_files", "residual_path_for", "residual_digest", "is_residual_name",
           "proxy_faces", "non_finite_attributes", "tf_message", "REPRESENTATION_SET",
           "REPRESENTATIONS", "DEFAULT_REPRESENTATION", "plan_textures"]

# The stage's names (the format number, prim paths, customLayerData keys)
# are the readers' too: defined once, in .names.

#: The EnvyDepthLayerAPI attributes: name -> (value type, variability).
SCHEMA_ATTRIBUTES: dict[str, tuple] = {
    "envydepth:primitive": (Sdf.ValueTypeNames.Token, Sdf.VariabilityUniform),
    "envydepth:layerName": (Sdf.ValueTypeNames.String, Sdf.VariabilityVarying),
    "envydepth:height": (Sdf.ValueTypeNames.Float, Sdf.VariabilityVarying),
    "envydepth:distance": (Sdf.ValueTypeNames.Float, Sdf.VariabilityVarying),
    "envydepth:reference": (Sdf.ValueTypeNames.String, Sdf.VariabilityVarying),
    "envydepth:maxDistance": (Sdf.ValueTypeNames.Float, Sdf.VariabilityVarying),
    "envydepth:normal": (Sdf.ValueTypeNames.Vector3f, Sdf.VariabilityVarying),
    "envydepth:footAzimuths": (Sdf.ValueTypeNames.FloatArray, Sdf.VariabilityVarying),
    "envydepth:footDistances": (Sdf.ValueTypeNames.FloatArray, Sdf.VariabilityVarying),
    "envydepth:pixelCount": (Sdf.ValueTypeNames.Int, Sdf.VariabilityVarying),
    "envydepth:vplCount": (Sdf.ValueTypeNames.Int, Sdf.VariabilityVarying),
    "envydepth:missedCount": (Sdf.ValueTypeNames.Int, Sdf.VariabilityVarying),
}

#: Primitive parameter in the annotation document -> schema attribute.
_PARAM_ATTRS = {"height": "envydepth:height", "distance": "envydepth:distance",
                "reference": "envydepth:reference",
                "max_distance": "envydepth:maxDistance"}

ProgressFn = Callable[[float, str], None]

_warned_unregistered = False


# --------------------------------------------------------------------------
# public entry point

@dataclass(frozen=True)
class WrittenStage:
    """The files :func:`write_stage_files` wrote (absolute paths): the
    stage, its residual and the emissive representation's textures (the
    filled dome first)."""

    stage: Path
    residual: Path
    textures: tuple = ()


def write_stage(recon: Reconstruction, path, *, progress: ProgressFn | None = None,
                lights: int = DEFAULT_BUDGET, protect=(),
                representation: str = DEFAULT_REPRESENTATION, emissive=None,
                lattice: int | None = None) -> Path:
    """Write ``recon`` as an output stage (format 2) and its residual EXR.

    Parameters
    ----------
    recon : Reconstruction
        The extraction result. ``recon.residual`` ``(H, W, 3)`` becomes the
        DomeLight texture; each of ``recon.local_layers`` becomes a layer prim.
    path : str or os.PathLike
        The stage file: ``.usda`` (text), ``.usdc`` or ``.usd`` (binary crate).
        The residual goes beside it as ``<stem>_residual.<hash8>.exr``
        (:func:`residual_path_for`).
    progress : callable, optional
        ``progress(fraction, message)``, called with fractions from 0 to 1.
    lights : int
        The stage's light budget (>= 1): the renderer-facing lights of all
        layers together (:func:`~envydepth_usd.lights.allocate_budget`).
    protect : iterable of path, optional
        Files never to remove when old residuals are cleaned up (the probe and
        the annotation document are always protected).
    representation : str
        The ``representation`` variant selected: ``"lights"`` or
        ``"emissive"`` (both are written).
    emissive : EmissiveRepresentation, optional
        The ``emissive`` variant's content; by default
        :func:`~envydepth_usd.emissive.emissive_representation` of ``recon``
        at ``lattice``.
    lattice : int, optional
        Pixels per emissive mesh cell side (when ``emissive`` is computed).

    Returns
    -------
    Path
        The absolute path of the stage written (:func:`write_stage_files`
        also gives the residual's).

    Raises
    ------
    InputError
        If the extension is not one of ``.usda``, ``.usdc``, ``.usd``, if
        ``lights`` is not a positive integer, if the output folder does not
        exist or cannot be written, if ``representation`` is unknown, if a
        value of the stage would not be finite, or if the files cannot be
        written. Nothing is changed on disk then (a texture written before
        the failure is removed).

    Notes
    -----
    The write is atomic, and the renderer-facing lights follow the
    irradiance-at-the-probe rule; see the module docstring.
    """
    return write_stage_files(recon, path, progress=progress, lights=lights, protect=protect,
                             representation=representation, emissive=emissive,
                             lattice=lattice).stage


def write_stage_files(recon: Reconstruction, path, *, progress: ProgressFn | None = None,
                      lights: int = DEFAULT_BUDGET, protect=(),
                      representation: str = DEFAULT_REPRESENTATION, emissive=None,
                      lattice: int | None = None, texture_thread: bool = True) -> WrittenStage:
    """:func:`write_stage`, returning every path written. ``texture_thread``
    False computes and writes the textures on the calling thread
    (:class:`~.textures.TextureWrite`), one step after the other."""
    path = Path(path)
    fmt = stage_format(path)
    check_light_budget(lights)
    check_representation(representation)
    check_writable(path)
    path = path.absolute()
    folder = path.parent
    atomic.remove_stale_temps(folder)
    report = progress if progress is not None else (lambda f, m: None)

    report(0.0, "the emissive representation and the textures (on a second thread)")
    res = plan_residual(recon, path)
    residual = res.path
    # The textures are computed and written on a second thread while this
    # one builds the stage (.textures); the stage needs only their names.
    textures = TextureWrite(recon, path, res, emissive, lattice, beside=texture_thread)
    tmp_stage = atomic.temp_path_for(path)
    committed = False
    try:
        report(0.05, "building the stage")
        checks = _Build()
        with np.errstate(over="ignore", invalid="ignore"), step("authoring"):
            stage = _build_stage(recon, path, residual, report, int(lights), checks,
                                 textures, representation)
        with step("finite check"):
            bad = sorted({*checks.bad, *non_finite_attributes(stage, skip=checks.checked)})
        if bad:
            raise InputError(f"the stage would hold non-finite values at {bad[0]} (a radiance "
                             "times a squared distance beyond float32); lower the probe's "
                             "exposure or the layer's height / distance", str(path))
        written = [res, *textures.files().textures()]
        keep = {t.path for t in written}
        for p in (*protect, recon.annotations.probe_path(), recon.annotations.source):
            if p is not None:
                keep.add(Path(p))
        report(0.9, f"writing {path.name}")
        with step("layer write"):
            _export_layer(stage.GetRootLayer(), tmp_stage, fmt, path)
        report(0.95, f"writing {len(written)} textures")
        with step("waiting for the textures"):
            textures.wait()
        try:
            with atomic.deferred_signals():
                atomic.replace(tmp_stage, path)              # the commit
                committed = True
                remove_unreferenced_residuals(path, keep)
        except KeyboardInterrupt as e:
            # Ctrl+C / SIGTERM held back during the commit arrive here.
            e.stage_written = committed
            raise
    finally:
        textures.close(committed)
        if tmp_stage.exists():
            tmp_stage.unlink()
    report(1.0, f"wrote {path.name}, {residual.name} and {len(written) - 1} emissive "
                "textures")
    return WrittenStage(stage=path, residual=residual,
                        textures=tuple(t.path for t in written[1:]))


def check_light_budget(lights) -> None:
    """An InputError unless ``lights`` is a positive integer."""
    if isinstance(lights, bool) or not isinstance(lights, (int, np.integer)) or lights < 1:
        raise InputError(f"the light budget must be a positive integer, found {lights!r}",
                         "--lights")


@dataclass
class _Build(FiniteChecks):
    """What the stage's build carries from step to step: the finite checks
    and the parked ``Lights`` prims (:func:`_open_stage`)."""

    lights: BulkLights | None = None


# --------------------------------------------------------------------------
# file-level helpers (separate so tests can make them fail)

def stage_format(path: Path) -> str:
    """The USD file format for a stage path; an InputError names a bad extension."""
    ext = path.suffix.lower()
    if ext not in STAGE_EXTENSIONS:
        found = repr(path.suffix) if path.suffix else "no extension"
        raise InputError(f"a stage must end in .usda, .usdc or .usd, found {found}",
                         str(path))
    return STAGE_EXTENSIONS[ext]


def _export_layer(layer: Sdf.Layer, tmp: Path, fmt: str, final: Path) -> None:
    args = {"format": fmt} if tmp.suffix.lower() == ".usd" else {}
    try:
        ok = layer.Export(str(tmp), comment="", args=args)
    except Tf.ErrorException as e:
        raise InputError(f"cannot write the stage ({tf_message(e)})", str(final)) from None
    if not ok:
        raise InputError("cannot write the stage (USD reported a failure)", str(final))


# --------------------------------------------------------------------------
# stage construction

def _build_stage(recon: Reconstruction, path: Path, residual: Path,
                 report: ProgressFn, budget: int = DEFAULT_BUDGET,
                 checks: _Build | None = None,
                 emissive: EmissiveFiles | TextureWrite | None = None,
                 representation: str = DEFAULT_REPRESENTATION) -> Usd.Stage:
    # ``emissive`` None: the ``lights`` representation alone (tests); a
    # TextureWrite: its files, waited for only once everything else is built
    checks = checks if checks is not None else _Build()
    shares = allocate_budget([lr.vpls for lr in recon.local_layers], budget)
    stage = _open_stage(path, recon.local_layers, shares, checks)
    root_layer = stage.GetRootLayer()
    root_layer.documentation = (
        f"EnvyDepth output stage, format {FORMAT_VERSION} (docs/formats/output-stage.md): "
        "local lighting reconstructed from one HDR lat-long probe.")
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)

    root = UsdGeom.Xform.Define(stage, ROOT_PATH)
    stage.SetDefaultPrim(root.GetPrim())

    dome = UsdLux.DomeLight.Define(stage, DISTANT_PATH)      # its texture: per representation
    dome.CreateTextureFormatAttr(UsdLux.Tokens.latlong)
    dome.CreateIntensityAttr(1.0)

    author_suns(stage, ROOT_PATH, recon.suns)

    UsdGeom.Scope.Define(stage, LAYERS_PATH)
    height, width = np.asarray(recon.residual).shape[:2]
    local = recon.local_layers
    schema_ok = _schema_ok()
    for i, lr in enumerate(local):
        report(0.05 + 0.85 * i / max(len(local), 1), f"layer {lr.name}")
        _author_layer(stage, lr, (height, width), schema_ok, shares[i], checks)
    if isinstance(emissive, TextureWrite):
        with step("waiting for the emissive representation"):
            emissive = emissive.files()
    author_representations(stage, ROOT_PATH, residual, emissive, [lr.name for lr in local],
                           representation)

    root_layer.customLayerData = {
        KEY_FORMAT: FORMAT_VERSION,
        KEY_COLORSPACE: str(recon.colorspace),
        KEY_ANNOTATIONS: json.dumps(_rebased_document(recon.annotations, path.parent),
                                    ensure_ascii=False),
    }
    return stage


def _open_stage(path: Path, local, shares, checks: _Build) -> Usd.Stage:
    """The stage to build on: a new layer that already holds every layer's
    ``Lights`` prim (reduced to its share of the budget), parsed in one call
    and parked at root prims until :func:`_author_layer` moves each into
    place (:func:`.lights.lights_layer`); the stage is masked to
    ``/EnvyDepth``, so the parked prims are never composed."""
    entries = [(LAYERS_PATH.AppendChild(sanitize_prim_name(lr.name)).AppendChild("Lights"),
                reduce_vpls(lr.vpls, max(share, 1))) for lr, share in zip(local, shares)]
    checks.lights = lights_layer(entries, checks.bad)
    checks.checked += checks.lights.checked
    return Usd.Stage.OpenMasked(checks.lights.layer, Usd.StagePopulationMask([ROOT_PATH]))


def _schema_ok() -> bool:
    global _warned_unregistered
    from . import schema_available
    ok = schema_available()
    if not ok and not _warned_unregistered:
        _warned_unregistered = True
        warnings.warn(
            "the EnvyDepthLayerAPI schema is not registered in this process (USD looked "
            "up schemas before envydepth_usd.usd was imported); the stage is "
            "written correctly, but schema fallbacks are unavailable here",
            EnvyDepthWarning, stacklevel=3)
    return ok


def _rebased_document(ann: Annotations, stage_dir: Path) -> dict:
    """The annotation document with ``probe`` relative to ``stage_dir``."""
    doc = ann.to_dict()
    probe = ann.probe_path().resolve()
    try:
        doc["probe"] = Path(os.path.relpath(probe, Path(stage_dir).resolve())).as_posix()
    except ValueError:  # e.g. another drive on Windows: no relative path
        doc["probe"] = probe.as_posix()
    return doc


def _author_layer(stage: Usd.Stage, lr: LayerResult, shape: tuple[int, int],
                  schema_ok: bool, budget: int, checks: _Build) -> None:
    # ``budget`` (the layer's share of lights) was spent by _open_stage,
    # which reduced and parsed every layer's lights before the stage existed
    layer_path = LAYERS_PATH.AppendChild(sanitize_prim_name(lr.name))
    xform = UsdGeom.Xform.Define(stage, layer_path)
    prim = xform.GetPrim()
    if schema_ok:
        prim.ApplyAPI(_layer_api())
    else:
        prim.AddAppliedSchema(_layer_api())
    for name, value in _schema_values(lr).items():
        type_name, variability = SCHEMA_ATTRIBUTES[name]
        attr = prim.CreateAttribute(name, type_name, False, variability)
        attr.Set(value)

    vpls = lr.vpls
    positions = np.asarray(vpls.positions, dtype=np.float64).reshape(-1, 3)
    normals = np.asarray(vpls.normals, dtype=np.float64).reshape(-1, 3)
    points = vec3f(positions)          # one array for the mesh and the points
    author_proxy(stage, layer_path.AppendChild("Proxy"), vpls, shape, positions, points, checks)
    author_vpls(stage, layer_path.AppendChild("VPLs"), vpls, positions, normals, points, checks)
    checks.checked += [layer_path.AppendChild("Proxy"), layer_path.AppendChild("VPLs")]
    place_lights(checks.lights, layer_path.AppendChild("Lights"))


def _layer_api() -> str:
    from . import LAYER_API
    return LAYER_API


def _schema_values(lr: LayerResult) -> dict:
    """Schema attribute values for one layer (only those that apply)."""
    prim = lr.layer.primitive
    geom = lr.geometry or {}
    values: dict = {"envydepth:primitive": prim.type,
                    "envydepth:layerName": lr.name}
    for key, attr in _PARAM_ATTRS.items():
        if key in prim.params and prim.params[key] is not None:
            v = prim.params[key]
            values[attr] = str(v) if key == "reference" else float(v)
    normal = geom.get("normal")
    if normal is None and prim.type == "horizontal_plane" and "height" in prim.params:
        normal = (0.0, -math.copysign(1.0, prim.params["height"]), 0.0)
    if normal is not None:
        n = np.asarray(normal, dtype=np.float64).reshape(3)
        values["envydepth:normal"] = Gf.Vec3f(*map(float, n))
    for key, attr in (("foot_azimuths", "envydepth:footAzimuths"),
                      ("foot_distances", "envydepth:footDistances")):
        if geom.get(key) is not None:
            values[attr] = Vt.FloatArray.FromNumpy(
                np.ascontiguousarray(np.asarray(geom[key], dtype=np.float32).ravel()))
    n_vpl = len(lr.vpls)
    missed = int(lr.missed or 0)
    if lr.selection is not None:
        pixels = int(np.count_nonzero(lr.selection))
    else:
        pixels = n_vpl + missed
    values["envydepth:pixelCount"] = pixels
    values["envydepth:vplCount"] = n_vpl
    values["envydepth:missedCount"] = missed
    return values


