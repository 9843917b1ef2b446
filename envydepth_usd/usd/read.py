"""Read an output stage, format 1 or 2, back into the project's data.

:func:`read_stage` reopens what :func:`~envydepth_usd.usd.author.write_stage`
wrote (the layout is in docs/formats/output-stage.md and in
:mod:`envydepth_usd.usd.author`) and returns a :class:`StageContents`:

- the embedded annotation document, validated, whose ``probe_path()``
  resolves against the stage's folder (the writer stored it relative to it);
- one :class:`~envydepth_usd.reconstruction.VPLSet` per local layer, keyed by
  the layer's original name (``envydepth:layerName``), rebuilt from the
  ``VPLs`` Points alone: positions, normals, radiant intensity, solid angle
  and pixel come from the stage; ``distance = |position|`` and
  ``radiance = I cos(theta) / (dOmega d^2)`` with
  ``cos(theta) = n . (-y / |y|)`` invert ``I = L dOmega d^2 / cos(theta)``;
- the layers' ``EnvyDepthLayerAPI`` attributes as authored;
- the absolute path of the distant residual (the DomeLight texture of the
  ``lights`` representation);
- the ``representation`` variants and the one selected (a format-1 stage
  has ``lights`` alone), the emissive representation's textures and, on
  request (``read_stage(path, emissive=True)``), the emissive representation
  itself (:mod:`.read_emissive`).

Arrays come back as float64 (int64 for pixels), at the float32 precision of
the stage. :func:`describe_stage` gives the human summary that
``envydepth info`` prints.

Errors are :class:`~envydepth_usd.errors.InputError` naming the file: a
missing file, a file USD cannot open, and a USD stage that is not an EnvyDepth
stage (no ``/EnvyDepth`` prim or no embedded annotation document).
"""

from __future__ import annotations

import contextlib
import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from pxr import Sdf, Tf, Usd, UsdGeom, UsdLux

from ..annotations import Annotations, decode_json, parse_annotations
from ..errors import EnvyDepthWarning, InputError
from .names import (DISTANT_PATH, FORMAT_VERSION, KEY_ANNOTATIONS, KEY_COLORSPACE, KEY_FORMAT,
                    LAYERS_PATH, READ_FORMATS, ROOT_PATH, SCHEMA_ATTRIBUTE_NAMES, SUN_NAME,
                    VARIANT_SET, VARIANTS, tf_message)
from .read_emissive import (asset_file, composed_with, emissive_summary, read_emissive,
                            representation_names, resolved_asset, selected_representation)

if TYPE_CHECKING:
    from ..reconstruction import DistantSource, VPLSet

__all__ = ["StageContents", "read_stage", "describe_stage", "read_stage_lights"]

_LAYER_API = "EnvyDepthLayerAPI"


@dataclass
class StageContents:
    """What an output stage holds, in the project's own types.

    Attributes
    ----------
    stage_path : Path
        Absolute path of the stage file.
    annotations : Annotations
        The embedded annotation document; its ``source`` is the stage, so
        ``annotations.probe_path()`` resolves against the stage's folder.
    layers : dict of str to VPLSet
        VPLs of each local layer, keyed by the original layer name, in stage
        order.
    layer_attributes : dict of str to dict
        Per layer (same keys), the ``EnvyDepthLayerAPI`` attributes that are
        authored, keyed by the full attribute name (``envydepth:height``),
        as Python values (float, int, str, tuple of 3 floats, list of floats).
    residual_path : Path
        Absolute path of the distant residual EXR (the DomeLight's
        ``inputs:texture:file``); it may be missing on disk.
    prim_paths : dict of str to str
        Prim path of each layer (same keys).
    format : int
        ``envydepth:format`` of the stage.
    working_colorspace : str or None
        ``envydepth:workingColorspace``: the colour space of all radiance and
        intensity values.
    suns : list of DistantSource
        The DistantLights ``/EnvyDepth/Sun``, ``Sun1``, ... (format 2; none in
        a format-1 stage), ``pixels`` and ``fill`` None.
    representations : tuple of str
        The ``representation`` variants (``("lights",)`` for a format-1 stage).
    representation : str
        The one selected.
    filled_path : Path or None
        The ``emissive`` representation's dome texture (None without it).
    emissive_textures : dict of str to Path
        Each layer's emissive radiance texture (same keys as ``layers``).
    emissive : EmissiveRepresentation or None
        Read only when asked for (:func:`read_stage`).
    """

    stage_path: Path
    annotations: Annotations
    layers: dict[str, VPLSet]
    layer_attributes: dict[str, dict]
    residual_path: Path
    prim_paths: dict[str, str] = field(default_factory=dict)
    format: int = FORMAT_VERSION
    working_colorspace: str | None = None
    suns: list[DistantSource] = field(default_factory=list)
    representations: tuple = ("lights",)
    representation: str = "lights"
    filled_path: Path | None = None
    emissive_textures: dict[str, Path] = field(default_factory=dict)
    emissive: object = None


def read_stage(path, *, emissive: bool = False) -> StageContents:
    """Read an EnvyDepth output stage.

    Parameters
    ----------
    path : str or os.PathLike
        A ``.usda``, ``.usdc`` or ``.usd`` stage written by
        :func:`~envydepth_usd.usd.write_stage`.
    emissive : bool
        Also read the emissive representation (meshes, and textures through
        :mod:`envydepth_usd.imagefile`) into ``StageContents.emissive``.

    Returns
    -------
    StageContents

    Raises
    ------
    InputError
        Naming the file, if it is missing, is not a USD file, is not an
        EnvyDepth stage, has another format number, or holds an invalid
        annotation document or VPL set.
    """
    with _usd_errors(path):
        stage, path = _open(path)
        stages = _representation_stages(stage)
        c = _contents(stage, path, stages)
        if emissive and "emissive" in stages:
            c.emissive = read_emissive(stages["emissive"], path, c.prim_paths,
                                       c.emissive_textures, c.filled_path)
        return c


def _representation_stages(stage: Usd.Stage) -> dict:
    """The stage composed with each of its representations selected, by name
    (``stage`` itself for the one selected; :func:`.read_emissive.composed_with`)."""
    return {name: composed_with(stage, name) for name in representation_names(stage)}


@contextlib.contextmanager
def _usd_errors(path):
    """USD's own errors while reading (a corrupt crate, a value of the wrong
    type) are the file's fault: an InputError naming it."""
    try:
        yield
    except Tf.ErrorException as e:
        raise InputError(f"USD cannot read it; the file may be truncated or corrupt "
                         f"({tf_message(e)})", str(path)) from None


def read_stage_lights(path, variant: str) -> dict:
    """The renderer-facing lights of every local layer for one
    ``lightRepresentation`` variant, as authored (:func:`.lights.read_lights`).

    Returns
    -------
    dict of str to LightSet
        Keyed by the original layer name, in stage order.

    Raises
    ------
    InputError
        As :func:`read_stage`, or naming the variant if a layer lacks it.
    """
    from .lights import read_lights
    with _usd_errors(path):
        stage, path = _open(path)
        c = _contents(stage, path, _representation_stages(stage))
        try:
            return {name: read_lights(stage, f"{c.prim_paths[name]}/Lights", variant)
                    for name in c.layers}
        except InputError as e:
            raise InputError(e.detail, str(path)) from None


def _open(path):
    path = Path(path)
    if not path.exists():
        raise InputError("stage file not found; check the path", str(path))
    if not path.is_file():
        raise InputError("not a file; expected a .usda, .usdc or .usd stage", str(path))
    path = path.resolve()
    try:
        # A layer of this file still open in the process (a stage someone
        # holds) would be reused as is: bring it in step with the file, which
        # write_stage may have replaced since. Unsaved edits are left alone.
        open_layer = Sdf.Layer.Find(str(path))
        if open_layer is not None and not open_layer.dirty:
            open_layer.Reload()
        stage = Usd.Stage.Open(str(path), Usd.Stage.LoadAll)
    except Tf.ErrorException as e:
        raise InputError(f"not a USD file USD can open ({tf_message(e)})", str(path)) from None
    if stage is None:
        raise InputError("not a USD file USD can open", str(path))
    return stage, path


def _not_envydepth(path: Path, why: str) -> InputError:
    return InputError(f"not an EnvyDepth stage ({why}); "
                      "expected a stage written by 'envydepth extract'", str(path))


def _contents(stage: Usd.Stage, path: Path, stages: dict, read_vpls=None) -> StageContents:
    """The stage's contents; ``stages`` from :func:`_representation_stages`;
    ``StageContents.layers`` holds ``read_vpls(layer_prim, path)`` per layer
    (default :func:`_read_vpls`, the whole VPLSet)."""
    read_vpls = read_vpls or _read_vpls
    root_layer = stage.GetRootLayer()
    data = dict(root_layer.customLayerData)
    root = stage.GetPrimAtPath(ROOT_PATH)
    if not root or not root.IsValid():
        raise _not_envydepth(path, f"no {ROOT_PATH} prim")
    if KEY_ANNOTATIONS not in data:
        raise _not_envydepth(path, f"no {KEY_ANNOTATIONS!r} in the layer's customLayerData")
    fmt = data.get(KEY_FORMAT)
    if type(fmt) is not int or fmt not in READ_FORMATS:
        raise InputError(f"this tool reads output stages of formats "
                         f"{' and '.join(map(str, READ_FORMATS))}, "
                         f"found {KEY_FORMAT} = {fmt!r}", str(path))
    text = data[KEY_ANNOTATIONS]
    if not isinstance(text, str):
        raise InputError(f"{KEY_ANNOTATIONS} is a {type(text).__name__}, expected the "
                         "annotation document as a JSON string", str(path))
    try:
        doc = decode_json(text, KEY_ANNOTATIONS)
        annotations = parse_annotations(doc, source=path)
    except InputError as e:
        # The same validation as a document file (annotations.py).
        raise InputError(f"the embedded annotation document is invalid: {e}", str(path)) from None

    layers: dict[str, VPLSet] = {}
    attributes: dict[str, dict] = {}
    prim_paths: dict[str, str] = {}
    layers_prim = stage.GetPrimAtPath(LAYERS_PATH)
    if layers_prim:
        for prim in layers_prim.GetChildren():
            if not _has_layer_api(prim):
                continue
            attrs = _layer_attributes(prim)
            name = attrs.get("envydepth:layerName") or prim.GetName()
            attributes[name] = attrs
            layers[name] = read_vpls(prim, path)
            prim_paths[name] = str(prim.GetPath())

    residual = _residual_path(stages["lights"], path)
    filled, textures = None, {}
    if "emissive" in stages:
        filled = _residual_path(stages["emissive"], path)
        for name, prim_path in prim_paths.items():
            texture = asset_file(stages["emissive"], path, prim_path)
            if texture is not None:
                textures[name] = texture
    return StageContents(stage_path=path, annotations=annotations, layers=layers,
                         layer_attributes=attributes, residual_path=residual,
                         prim_paths=prim_paths, format=int(fmt),
                         working_colorspace=data.get(KEY_COLORSPACE),
                         suns=_read_suns(stage, path) if fmt >= 2 else [],
                         representations=tuple(stages), representation=selected_representation(stage),
                         filled_path=filled, emissive_textures=textures)


def _read_suns(stage: Usd.Stage, path: Path) -> list:
    """The stage's suns (:func:`.sun.read_suns`); their reader (and numpy)
    imported only when there is one."""
    if not stage.GetPrimAtPath(ROOT_PATH.AppendChild(SUN_NAME)):
        return []
    from .sun import read_suns
    return read_suns(stage, ROOT_PATH, str(path))


def _has_layer_api(prim: Usd.Prim) -> bool:
    # Read the apiSchemas list op rather than HasAPI, so a process whose
    # schema registry lacks the plugin still reads the stage.
    op = prim.GetMetadata("apiSchemas")
    if op is None:
        return False
    return _LAYER_API in op.GetAddedOrExplicitItems() or _LAYER_API in prim.GetAppliedSchemas()


def _py(value):
    """An attribute's value as Python: a Gf vector of 3 as a tuple of floats,
    an array (of numbers or of vectors) as a flat list, else as it is."""
    if isinstance(value, (bool, int, float, str)):
        return value
    if hasattr(value, "__len__"):
        kind = type(value).__name__
        if kind.startswith("Vec") and not kind.endswith("Array") and len(value) == 3:
            return tuple(float(v) for v in value)
        return list(_flat(value))
    return value


def _flat(value):
    for v in value:
        if hasattr(v, "__len__") and not isinstance(v, str):
            yield from _flat(v)
        else:
            yield v


def _layer_attributes(prim: Usd.Prim) -> dict:
    out = {}
    for name in SCHEMA_ATTRIBUTE_NAMES:
        attr = prim.GetAttribute(name)
        if attr and attr.HasAuthoredValue():
            value = attr.Get()
            out[name] = str(value) if name == "envydepth:primitive" else _py(value)
    return out


def _array(attr, width: int, dtype, what: str, prim: Usd.Prim, path: Path, n=None):
    import numpy as np
    value = attr.Get() if attr else None
    if value is None:
        if n == 0:
            return np.zeros((0, width) if width > 1 else 0, dtype=dtype)
        raise InputError(f"{prim.GetPath()} has no {what}", str(path))
    arr = np.asarray(value, dtype=dtype)
    arr = arr.reshape(-1, width) if width > 1 else arr.reshape(-1)
    if n is not None and len(arr) != n:
        raise InputError(f"{prim.GetPath()}: {what} has {len(arr)} values for {n} points",
                         str(path))
    return arr


def _read_vpls(layer_prim: Usd.Prim, path: Path) -> VPLSet:
    import numpy as np
    from ..reconstruction import VPLSet
    prim = layer_prim.GetChild("VPLs")
    if not prim or not prim.IsA(UsdGeom.Points):
        raise InputError(f"{layer_prim.GetPath()} has no VPLs Points prim", str(path))
    points = UsdGeom.Points(prim)
    pv = UsdGeom.PrimvarsAPI(prim)
    pts_value = points.GetPointsAttr().Get()
    positions = (np.asarray(pts_value, dtype=np.float64).reshape(-1, 3)
                 if pts_value is not None else np.zeros((0, 3)))
    n = len(positions)
    normals = _array(points.GetNormalsAttr(), 3, np.float64, "normals", prim, path, n)
    intensity = _array(pv.GetPrimvar("envydepth:radiantIntensity").GetAttr(), 3,
                       np.float64, "primvars:envydepth:radiantIntensity", prim, path, n)
    solid_angle = _array(pv.GetPrimvar("envydepth:solidAngle").GetAttr(), 1,
                         np.float64, "primvars:envydepth:solidAngle", prim, path, n)
    pixels = _array(pv.GetPrimvar("envydepth:pixel").GetAttr(), 2, np.int64,
                    "primvars:envydepth:pixel", prim, path, n)
    for what, arr in (("points", positions), ("normals", normals),
                      ("primvars:envydepth:radiantIntensity", intensity),
                      ("primvars:envydepth:solidAngle", solid_angle)):
        if not np.isfinite(arr).all():
            raise InputError(f"{prim.GetPath()}.{what} holds NaN or infinite values; "
                             "re-export the stage", str(path))
    distance = np.linalg.norm(positions, axis=1)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        cos = -np.einsum("ij,ij->i", normals, positions) / distance
        radiance = intensity * (cos / (solid_angle * distance * distance))[:, None]
    radiance = np.nan_to_num(radiance, nan=0.0, posinf=0.0, neginf=0.0)
    return VPLSet(positions=positions, normals=normals, intensity=intensity,
                  radiance=radiance, solid_angle=solid_angle, distance=distance,
                  pixels=pixels)


@dataclass
class _VPLTotals:
    """What ``envydepth info`` prints of a layer's VPLs: their number and
    total power per channel."""

    count: int
    power: tuple


def _vpl_totals(layer_prim: Usd.Prim, path: Path) -> _VPLTotals:
    """The VPL count and ``pi * sum(I)`` of a layer (the
    :meth:`VPLSet.total_power` of :func:`_read_vpls`'s set), from the points'
    count and the radiant intensity alone: the other arrays are not read."""
    prim = layer_prim.GetChild("VPLs")
    if not prim or not prim.IsA(UsdGeom.Points):
        raise InputError(f"{layer_prim.GetPath()} has no VPLs Points prim", str(path))
    pts_value = UsdGeom.Points(prim).GetPointsAttr().Get()
    n = len(pts_value) if pts_value is not None else 0
    what = "primvars:envydepth:radiantIntensity"
    attr = UsdGeom.PrimvarsAPI(prim).GetPrimvar("envydepth:radiantIntensity").GetAttr()
    value = attr.Get() if attr else None
    sums = _channel_sums(value) if hasattr(value, "__len__") and len(value) == n else None
    if sums is None:        # missing, mismatched or another type: numpy's reading and errors
        import numpy as np
        sums = _array(attr, 3, np.float64, what, prim, path, n).sum(axis=0).tolist()
    # A sum is finite exactly when its terms are (float32 terms cannot
    # overflow a float64 sum).
    if not all(math.isfinite(x) for x in sums):
        raise InputError(f"{prim.GetPath()}.{what} holds NaN or infinite values; "
                         "re-export the stage", str(path))
    return _VPLTotals(count=n, power=tuple(math.pi * x for x in sums))


#: VPLs in a layer from which numpy sums it: Python's loop costs about 30 ns
#: a VPL, numpy's pairwise sum of a column 6 ns after its import (about
#: 0.08 s of ``envydepth info``), so below it (1600x800 and smaller) numpy is
#: not imported at all.
_NUMPY_FROM = 2_000_000


def _channel_sums(value):
    """The per-channel float64 sums of a Vt array of 3-vectors of float32 or
    float64, or None for any other value: below :data:`_NUMPY_FROM` by
    Python's loop over the array's buffer, in array order (the bits of
    numpy's ``sum(axis=0)``), from it by numpy's pairwise sum of each
    column (the same to about 1e-15)."""
    try:
        view = memoryview(value)
    except TypeError:
        return None
    if view.ndim != 2 or view.shape[1] != 3 or view.format not in ("f", "d") \
            or not view.c_contiguous:
        return None
    if len(view) >= _NUMPY_FROM:
        import numpy as np
        columns = np.asarray(view)
        return [float(columns[:, c].sum(dtype=np.float64)) for c in range(3)]
    flat = view.cast("B").cast(view.format)
    return [sum(flat[c::3]) for c in range(3)]


def _residual_path(stage: Usd.Stage, path: Path) -> Path:
    dome = stage.GetPrimAtPath(DISTANT_PATH)
    if not dome or not dome.IsA(UsdLux.DomeLight):
        raise _not_envydepth(path, f"no {DISTANT_PATH} DomeLight")
    value = UsdLux.DomeLight(dome).GetTextureFileAttr().Get()
    if value is None or not value.path:
        raise InputError(f"{DISTANT_PATH} has no inputs:texture:file", str(path))
    return resolved_asset(stage, value)


# --------------------------------------------------------------------------
# summary

def _format_bytes(n: int) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024.0
    return f"{n} B"


def _triple(v) -> str:
    return "(" + ", ".join(f"{float(x):.4g}" for x in v) + ")"


def _primitive_summary(attrs: dict) -> str:
    kind = attrs.get("envydepth:primitive", "?")
    parts = [kind]
    if "envydepth:height" in attrs:
        parts.append(f"height {attrs['envydepth:height']:.4g} m")
    if "envydepth:distance" in attrs:
        parts.append(f"distance {attrs['envydepth:distance']:.4g} m")
    if "envydepth:reference" in attrs:
        parts.append(f"on {attrs['envydepth:reference']!r}")
    if attrs.get("envydepth:maxDistance"):
        parts.append(f"max distance {attrs['envydepth:maxDistance']:.4g} m")
    if "envydepth:normal" in attrs:
        parts.append(f"normal {_triple(attrs['envydepth:normal'])}")
    if attrs.get("envydepth:footAzimuths"):
        parts.append(f"{len(attrs['envydepth:footAzimuths'])} foot samples")
    return ", ".join(parts)


def _lights_summary(stage: Usd.Stage, layer_path: str, path=None) -> str:
    prim = stage.GetPrimAtPath(f"{layer_path}/Lights")
    if not prim:
        return "no Lights prim"
    vset = prim.GetVariantSets().GetVariantSet(VARIANT_SET)
    names = list(vset.GetVariantNames()) if vset else []
    names.sort(key=lambda v: (VARIANTS.index(v) if v in VARIANTS else len(VARIANTS), v))
    selected = vset.GetVariantSelection() if vset else ""
    disks = spheres = instanced = protos = 0
    for p in Usd.PrimRange(prim):           # one pass: thousands of lights
        if p.IsA(UsdLux.DiskLight):
            disks += 1
        elif p.IsA(UsdLux.SphereLight):
            spheres += 1
        elif p.IsA(UsdGeom.PointInstancer):
            pi = UsdGeom.PointInstancer(p)
            idx = pi.GetProtoIndicesAttr().Get()
            instanced += len(idx) if idx is not None else 0
            protos += len(pi.GetPrototypesRel().GetTargets())
    if selected and selected not in names:
        warnings.warn(f"{path}: {layer_path}/Lights selects {VARIANT_SET} {selected!r}, which "
                      f"is not one of its variants ({', '.join(names) or 'none'}); renderers "
                      "show no lights for this layer", EnvyDepthWarning, stacklevel=3)
        what = "not a variant of the stage: no lights"
    elif selected == "instanced":
        what = f"{instanced} instanced SphereLights of {protos} prototypes"
    elif selected == "none":
        what = "no lights"
    elif selected == "disks":
        what = f"{disks} DiskLights"
    else:
        what = f"{spheres} SphereLights"
    return f"{VARIANT_SET} = {selected or '(none selected)'} ({what}); variants: {', '.join(names)}"


def _sun_lines(suns) -> list[str]:
    """``envydepth info``'s lines for the distant sources: direction as
    azimuth (0 toward +Z, the probe image's centre column; +90 toward +X, a
    quarter from its left) and elevation (+90 up), degrees; angular
    diameter; irradiance (working-space RGB); share of the probe's power."""
    lines = [f"  distant sources (DistantLight): {len(suns)}"]
    for i, s in enumerate(suns):
        from ..latlong import angles_of_direction
        from .sun import sun_path
        az, el = (round(a, 2) + 0.0 for a in angles_of_direction(s.direction))   # no "-0.00"
        lines.append(f"    {sun_path(ROOT_PATH, i).name} [{s.origin}]: azimuth {az:.2f} deg, "
                     f"elevation {el:.2f} deg, angle {s.angle:.3g} deg, irradiance (R, G, B) "
                     f"{_triple(s.irradiance)}, {100 * s.power_share:.1f} % of the probe's power")
    return lines


def _texture_line(res: Path) -> str:
    if not res.is_file():
        return f"{res} (missing)"
    size = _format_bytes(res.stat().st_size)
    from ..exrheader import exr_size
    shape = exr_size(res)           # OpenImageIO (and numpy) only for what it cannot read
    if shape is not None:
        return f"{res} ({shape[1]}x{shape[0]}, {size})"
    try:
        from ..imagefile import image_size
        h, w = image_size(res)
        return f"{res} ({w}x{h}, {size})"
    except InputError as e:
        return f"{res} ({size}, unreadable: {e.detail})"


def describe_stage(path) -> str:
    """A multi-line human summary of an output stage (``envydepth info``).

    Lists the stage's format and size, the working colour space, the probe,
    the residual texture (path, resolution, file size), the representations
    (the one selected) and the emissive dome, then per local layer
    its primitive and parameters, pixel / VPL / missed counts, total power
    per channel (``pi * sum(I)``, a one-sided Lambertian emitter's power),
    the light representation variants and the emissive surface, and finally
    the distant layers.

    Parameters
    ----------
    path : str or os.PathLike
        The stage.

    Returns
    -------
    str
        Lines separated by ``\\n``, no trailing newline.

    Raises
    ------
    InputError
        As :func:`read_stage`.
    """
    with _usd_errors(path):
        return _describe(path)


def _describe(path) -> str:
    stage, path = _open(path)
    stages = _representation_stages(stage)
    c = _contents(stage, path, stages, read_vpls=_vpl_totals)
    lines = [f"EnvyDepth stage {path} (format {c.format}, "
             f"{_format_bytes(path.stat().st_size)})"]
    lines.append(f"  working colour space: {c.working_colorspace}")
    probe = c.annotations.probe_path()
    lines.append(f"  probe: {probe}{'' if probe.is_file() else ' (missing)'}")
    lines.append(f"  distant residual: {_texture_line(c.residual_path)}")
    others = [n for n in c.representations if n != c.representation]
    lines.append(f"  representation: {c.representation} (selected)"
                 + (f"; also {', '.join(others)} (envydepth info STAGE --representation NAME "
                    "switches)" if others else "; the only one (no representation variant set)"))
    if c.filled_path is not None:
        lines.append(f"  emissive dome (distant pixels + invented background): "
                     f"{_texture_line(c.filled_path)}")
    lines.append(f"  local layers: {len(c.layers)}")
    for name, vpls in c.layers.items():
        attrs = c.layer_attributes[name]
        lines.append(f"    {name} [{_primitive_summary(attrs)}]")
        lines.append(f"      pixels {attrs.get('envydepth:pixelCount', '?')}, "
                     f"VPLs {vpls.count}, missed {attrs.get('envydepth:missedCount', '?')}")
        lines.append(f"      total power (R, G, B): {_triple(vpls.power)}")
        lines.append(f"      lights: {_lights_summary(stage, c.prim_paths[name], path)}")
        if "emissive" in stages:
            summary = emissive_summary(stages["emissive"], c.prim_paths[name],
                                       c.emissive_textures.get(name))
            lines.append(f"      emissive: {summary}")
    lines.extend(_sun_lines(c.suns))
    distant = [lay.name for lay in c.annotations.layers if not lay.primitive.is_local]
    if distant:
        lines.append(f"  distant layers (in the residual): {', '.join(distant)}")
    return "\n".join(lines)
