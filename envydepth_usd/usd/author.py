"""Write a reconstruction as an output stage, format 2.

:func:`write_stage` turns a :class:`~envydepth_usd.reconstruction.Reconstruction`
into the stage that docs/formats/output-stage.md specifies, plus the distant
residual as an EXR beside it. The layout is a contract read by pipelines:

==================================  ===========  ==========================================
prim                                type         content
==================================  ===========  ==========================================
``/EnvyDepth`` (defaultPrim)        Xform        the probe frame: origin = probe centre,
                                                 +Y up, metres
``/EnvyDepth/Distant``              DomeLight    ``inputs:texture:file =
                                                 @./<stem>_residual.<hash8>.exr@``,
                                                 ``inputs:texture:format = "latlong"``,
                                                 ``inputs:intensity = 1``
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
The vertices are the VPL positions (pixel centres projected onto the
primitive). Each 2 x 2 block of neighbouring pixels that all belong to the
layer's VPL set becomes one quad; columns wrap across the u seam (column
``W - 1`` neighbours column 0). Every quad is wound so that its right-handed
normal points toward the probe centre (the origin), which is the side the
VPLs emit to. ``subdivisionScheme`` is ``none``: it is a faceted proxy.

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
The stage and its residual are switched together by one rename. The
residual's name carries a hash of its content,
``<stem>_residual.<hash8>.exr`` (:func:`residual_path_for`), so a new
residual never overwrites the one the previous stage uses. The stage is
built in memory referring to that name; then the residual is written (itself
atomically, under its final name; skipped when a file of that name and
content is already there), the stage is written to a temporary file beside
it and renamed over the old stage in one ``os.replace``: the commit. Only
then are residuals of this stage's naming that no stage of the same stem
refers to any more removed (the old stage's, or one orphaned by a killed
run). A failure or a kill at any point leaves either the old stage with its
old residual or the new stage with its new residual, both complete; the
probe and the annotation document are never written nor removed. Temporary
files of a killed run are removed by the next write into the folder
(:func:`~envydepth_usd.atomic.remove_stale_temps`).

Every value of the stage is checked finite before anything is written: an
overflow (a radiance times a squared distance beyond float32) is an
:class:`~envydepth_usd.errors.InputError` naming the prim, never an ``inf``
in the file.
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
from ..imagefile import write_exr
from ..lights import DEFAULT_BUDGET, allocate_budget, reduce_vpls
from ..reconstruction import LayerResult, Reconstruction, VPLSet
from ..timing import step
from .finite import FiniteChecks, non_finite_attributes
from .lights import DEFAULT_VARIANT, VARIANT_SET, VARIANTS, BulkLights, lights_layer, place_lights
from .sun import author_suns
from .residual import (STAGE_EXTENSIONS, is_residual_name, remove_unreferenced_residuals, residual_digest,
                       residual_path_for, same_residual)

__all__ = ["FORMAT_VERSION", "READ_FORMATS", "STAGE_EXTENSIONS", "ROOT_PATH", "DISTANT_PATH",
           "LAYERS_PATH", "VARIANT_SET", "VARIANTS", "DEFAULT_VARIANT",
           "SCHEMA_ATTRIBUTES", "GUIDE_PURPOSE", "WrittenStage", "write_stage",
           "write_stage_files", "residual_path_for", "residual_digest", "is_residual_name",
           "proxy_faces", "non_finite_attributes", "tf_message"]

#: Output stage format number (customLayerData ``envydepth:format``).
FORMAT_VERSION = 2
#: Formats :mod:`.read` reads (a format-1 stage is a format-2 stage without a sun).
READ_FORMATS = (1, 2)

ROOT_PATH = Sdf.Path("/EnvyDepth")
DISTANT_PATH = ROOT_PATH.AppendChild("Distant")
LAYERS_PATH = ROOT_PATH.AppendChild("Layers")

#: customLayerData keys.
KEY_FORMAT = "envydepth:format"
KEY_ANNOTATIONS = "envydepth:annotations"
KEY_COLORSPACE = "envydepth:workingColorspace"

#: Purpose of the Proxy and VPLs prims: viewers and renderers leave them out.
GUIDE_PURPOSE = UsdGeom.Tokens.guide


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
    """The two files :func:`write_stage_files` wrote (absolute paths)."""

    stage: Path
    residual: Path


def write_stage(recon: Reconstruction, path, *, progress: ProgressFn | None = None,
                lights: int = DEFAULT_BUDGET, protect=()) -> Path:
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
        exist or cannot be written, if a value of the stage would not be
        finite, or if the files cannot be written. Nothing is changed on disk
        then.

    Notes
    -----
    The write is atomic, and the renderer-facing lights follow the
    irradiance-at-the-probe rule; see the module docstring.
    """
    return write_stage_files(recon, path, progress=progress, lights=lights,
                             protect=protect).stage


def write_stage_files(recon: Reconstruction, path, *, progress: ProgressFn | None = None,
                      lights: int = DEFAULT_BUDGET, protect=()) -> WrittenStage:
    """:func:`write_stage`, returning both paths written."""
    path = Path(path)
    fmt = stage_format(path)
    check_light_budget(lights)
    check_writable(path)
    path = path.absolute()
    folder = path.parent
    atomic.remove_stale_temps(folder)
    report = progress if progress is not None else (lambda f, m: None)

    pixels = np.ascontiguousarray(recon.residual, dtype=np.float32)
    if pixels.ndim != 3 or pixels.shape[2] != 3:
        raise InputError(f"the residual must be an (H, W, 3) image, found shape {pixels.shape}")
    colorspace = recon.colorspace or None
    residual = residual_path_for(path, residual_digest(pixels, colorspace))

    report(0.0, "building the stage")
    checks = _Build()
    with np.errstate(over="ignore", invalid="ignore"), step("authoring"):
        stage = _build_stage(recon, path, residual, report, int(lights), checks)
    with step("finite check"):
        bad = sorted({*checks.bad, *non_finite_attributes(stage, skip=checks.checked)})
    if bad:
        raise InputError(f"the stage would hold non-finite values at {bad[0]} (a radiance "
                         "times a squared distance beyond float32); lower the probe's "
                         "exposure or the layer's height / distance", str(path))

    keep = {residual}
    for p in (*protect, recon.annotations.probe_path(), recon.annotations.source):
        if p is not None:
            keep.add(Path(p))
    tmp_stage = atomic.temp_path_for(path)
    created = committed = False
    try:
        report(0.9, f"writing {residual.name}")
        if not same_residual(residual, pixels, colorspace):
            # A new name: the old stage still refers to its own residual.
            # (A file of that name with other pixels is damaged, or a 1 in
            # 4e9 hash collision: it is replaced, not removed on failure.)
            created = not residual.exists()
            with step("residual write"):
                _write_residual(residual, pixels, colorspace)
        report(0.95, f"writing {path.name}")
        with step("layer write"):
            _export_layer(stage.GetRootLayer(), tmp_stage, fmt, path)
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
        if tmp_stage.exists():
            tmp_stage.unlink()
        if created and not committed and residual.exists():
            residual.unlink()               # no stage refers to it
    report(1.0, f"wrote {path.name} and {residual.name}")
    return WrittenStage(stage=path, residual=residual)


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


def _write_residual(path: Path, pixels: np.ndarray, colorspace) -> None:
    write_exr(path, pixels, colorspace=colorspace)


def _export_layer(layer: Sdf.Layer, tmp: Path, fmt: str, final: Path) -> None:
    args = {"format": fmt} if tmp.suffix.lower() == ".usd" else {}
    try:
        ok = layer.Export(str(tmp), comment="", args=args)
    except Tf.ErrorException as e:
        raise InputError(f"cannot write the stage ({tf_message(e)})", str(final)) from None
    if not ok:
        raise InputError("cannot write the stage (USD reported a failure)", str(final))


def tf_message(e: Exception) -> str:
    """The first quoted message of a Tf error, without the C++ location."""
    text = str(e).strip()
    for line in text.splitlines():
        if ": '" in line:
            return line.split(": '", 1)[1].rstrip("'")
    return text.splitlines()[0] if text else type(e).__name__


# --------------------------------------------------------------------------
# stage construction

def _build_stage(recon: Reconstruction, path: Path, residual: Path,
                 report: ProgressFn, budget: int = DEFAULT_BUDGET,
                 checks: _Build | None = None) -> Usd.Stage:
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

    dome = UsdLux.DomeLight.Define(stage, DISTANT_PATH)
    dome.CreateTextureFileAttr(Sdf.AssetPath(f"./{residual.name}"))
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
    points = _vec3f(positions)          # one array for the mesh and the points
    _author_proxy(stage, layer_path.AppendChild("Proxy"), vpls, shape, positions, points, checks)
    _author_vpls(stage, layer_path.AppendChild("VPLs"), vpls, positions, normals, points, checks)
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


# --------------------------------------------------------------------------
# geometry

def _vec3f(a: np.ndarray) -> Vt.Vec3fArray:
    a = np.asarray(a)       # Vt rounds float64 to float32 as numpy does, in one pass less
    f64 = a.dtype == np.float64
    return Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(a, np.float64 if f64 else np.float32).reshape(-1, 3))


def _extent(lo: np.ndarray, hi: np.ndarray) -> Vt.Vec3fArray:
    return Vt.Vec3fArray([Gf.Vec3f(*map(float, lo)), Gf.Vec3f(*map(float, hi))])


def _bounds(positions: np.ndarray, pad=None) -> Vt.Vec3fArray:
    """The extent of (N, 3) ``positions`` grown by ``pad`` (N,), one axis at a time (faster)."""
    lo, hi = [], []
    for k in range(3):
        x = positions[:, k]
        lo.append((x if pad is None else x - pad).min())
        hi.append((x if pad is None else x + pad).max())
    return _extent(lo, hi)


def proxy_faces(pixels: np.ndarray, positions: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Quads of the proxy mesh over a layer's pixels.

    Parameters
    ----------
    pixels : (N, 2) array_like of int
        (row, column) of each VPL's pixel; no pixel twice.
    positions : (N, 3) array_like
        The VPL positions (the mesh vertices), metres.
    shape : (int, int)
        ``(H, W)`` of the probe at the extraction resolution.

    Returns
    -------
    (F, 4) ndarray of int32
        Vertex indices (into the VPL arrays) of one quad per 2 x 2 block of
        neighbouring pixels all in the set: rows ``r, r + 1``, columns
        ``c, (c + 1) mod W`` (the u seam wraps when ``W > 2``). Each quad is
        wound so its right-handed normal points toward the origin.
    """
    height, width = int(shape[0]), int(shape[1])
    pixels = np.asarray(pixels, dtype=np.int64).reshape(-1, 2)
    positions = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    if len(pixels) == 0 or height < 2:
        return np.zeros((0, 4), dtype=np.int32)
    # Only the band of rows the pixels span: the whole map's quads, in order.
    top = int(pixels[:, 0].min())
    index = np.full((int(pixels[:, 0].max()) - top + 1, width), -1, dtype=np.int32)
    index[pixels[:, 0] - top, pixels[:, 1]] = np.arange(len(pixels), dtype=np.int32)
    ncols = width if width > 2 else width - 1  # wrap only when it adds a block
    if ncols <= 0:
        return np.zeros((0, 4), dtype=np.int32)
    right = np.roll(index, -1, axis=1)[:, :ncols]
    left = index[:, :ncols]
    a, b = left[:-1], right[:-1]          # row r: (r, c), (r, c+1)
    d, c = left[1:], right[1:]            # row r+1: (r+1, c), (r+1, c+1)
    ok = (a >= 0) & (b >= 0) & (c >= 0) & (d >= 0)
    corners = [a[ok], b[ok], c[ok], d[ok]]
    quads = np.stack(corners, axis=1)
    if len(quads) == 0:
        return quads
    # Flip where the normal (p2 - p0) x (p3 - p1) faces away from the origin (n . sum p_k > 0):
    # np.cross's and the sum's operations in order, the same einsum on (F, 3) arrays (so the
    # same flips), in chunks that stay in cache, one coordinate's gathers at a time.
    coords, chunk = positions.T.copy(), 1 << 15
    flip = np.empty(len(quads), dtype=bool)
    for lo in range(0, len(quads), chunk):
        index_of = [k[lo:lo + chunk].astype(np.intp) for k in corners]
        e, f = [], []
        total = np.empty((len(index_of[0]), 3))
        for i, x in enumerate(coords):
            x0, x1, x2, x3 = (x[k] for k in index_of)
            e.append(x2 - x0)
            f.append(x3 - x1)
            x0 += x1
            x0 += x2
            x0 += x3
            total[:, i] = x0
        normal = np.empty_like(total)
        normal[:, 0] = e[1] * f[2] - e[2] * f[1]
        normal[:, 1] = e[2] * f[0] - e[0] * f[2]
        normal[:, 2] = e[0] * f[1] - e[1] * f[0]
        flip[lo:lo + chunk] = np.einsum("ij,ij->i", normal, total) > 0
    return np.where(flip[:, None], quads[:, ::-1], quads)


def _author_proxy(stage, path, vpls: VPLSet, shape, positions, points, checks) -> None:
    mesh = UsdGeom.Mesh.Define(stage, path)
    quads = proxy_faces(vpls.pixels, positions, shape)
    checks.attr(mesh.CreatePointsAttr(points), points)
    mesh.CreateFaceVertexCountsAttr(
        Vt.IntArray.FromNumpy(np.full(len(quads), 4, dtype=np.int32)))
    mesh.CreateFaceVertexIndicesAttr(
        Vt.IntArray.FromNumpy(np.ascontiguousarray(quads.ravel(), dtype=np.int32)))
    mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    mesh.CreateDoubleSidedAttr(True)
    mesh.CreatePurposeAttr(GUIDE_PURPOSE)
    color = mesh.CreateDisplayColorPrimvar(UsdGeom.Tokens.vertex)
    radiance = _vec3f(np.asarray(vpls.radiance).reshape(-1, 3))
    color.Set(radiance)
    checks.attr(color.GetAttr(), radiance)
    if len(positions):
        extent = _bounds(positions)
        checks.attr(mesh.CreateExtentAttr(extent), extent)


def _cos_to_probe(positions: np.ndarray, normals: np.ndarray):
    """Distance to the origin and cos(theta) between each normal and the
    direction back to the probe."""
    x, y, z = positions[:, 0], positions[:, 1], positions[:, 2]
    d = np.sqrt(x * x + y * y + z * z)      # np.linalg.norm's sum, in its order
    with np.errstate(invalid="ignore", divide="ignore"):
        cos = -np.einsum("ij,ij->i", normals, positions) / d
    return d, np.nan_to_num(cos, nan=0.0)


def _author_vpls(stage, path, vpls: VPLSet, positions, normals, points_array, checks) -> None:
    points = UsdGeom.Points.Define(stage, path)
    solid_angle = np.asarray(vpls.solid_angle, dtype=np.float64).ravel()
    d, cos = _cos_to_probe(positions, normals)
    area = solid_angle * d * d / np.maximum(cos, 1e-6)
    widths = np.sqrt(4.0 * area / np.pi)

    points.CreatePurposeAttr(GUIDE_PURPOSE)
    checks.attr(points.CreatePointsAttr(points_array), points_array)
    value = _vec3f(normals)
    checks.attr(points.CreateNormalsAttr(value), value)
    points.SetNormalsInterpolation(UsdGeom.Tokens.vertex)
    value = Vt.FloatArray.FromNumpy(widths.astype(np.float32))
    checks.attr(points.CreateWidthsAttr(value), value)
    points.SetWidthsInterpolation(UsdGeom.Tokens.vertex)
    pv = UsdGeom.PrimvarsAPI(points.GetPrim())
    for name, type_name, value in (
            ("envydepth:radiantIntensity", Sdf.ValueTypeNames.Color3fArray,
             _vec3f(np.asarray(vpls.intensity).reshape(-1, 3))),
            ("envydepth:solidAngle", Sdf.ValueTypeNames.FloatArray,
             Vt.FloatArray.FromNumpy(solid_angle.astype(np.float32))),
            ("envydepth:pixel", Sdf.ValueTypeNames.Int2Array,
             Vt.Vec2iArray.FromNumpy(np.ascontiguousarray(
                 np.asarray(vpls.pixels).reshape(-1, 2), dtype=np.int32)))):
        primvar = pv.CreatePrimvar(name, type_name, UsdGeom.Tokens.vertex)
        primvar.Set(value)
        checks.attr(primvar.GetAttr(), value)
    if len(positions):
        extent = _bounds(positions, widths / 2.0)
        checks.attr(points.CreateExtentAttr(extent), extent)
