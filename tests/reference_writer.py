"""The reference writer: the per-attribute stage authoring as it was before
the bulk authoring, frozen here so the writer's output can be compared with
it value for value (tests/test_stage_equality.py, benchmarks/bench_write.py).

Everything under ``/EnvyDepth/Layers/<name>`` (the layer prim's schema
attributes, ``Proxy``, ``VPLs`` and the ``lightRepresentation`` variants of
``Lights``) is authored by the copies below, one Python call per prim spec
and per attribute spec, and the residual is written by OpenImageIO with
float pixels and zip compression. The stage-level prims (``/EnvyDepth``, the
dome, the layer metadata and whatever else the format puts beside the
layers) come from the writer's own ``_build_stage``, on a new in-memory stage
(:func:`open_stage`) and with this module's :func:`author_layer` in place of
the writer's: those few specs are not what
the bulk authoring changed, and sharing them keeps the reference in step
with format changes outside the layers. So does the ``representation``
variant set (``author_representations``): the ``lights`` variant holds only
the dome's texture, and the ``emissive`` variant's meshes and materials are
new in format 2, not part of what the bulk authoring replaced. The light-budget reduction
(:func:`envydepth_usd.lights.reduce_vpls`) is shared too: it computes the
lights, it does not author them.

:func:`layer_differences` compares two layers spec by spec: every prim,
property, variant set and variant, their order, every field (metadata,
defaults, list ops, relationship targets) and every time sample.
"""

from __future__ import annotations

import contextlib
import math
from pathlib import Path

import numpy as np
from pxr import Gf, Sdf, Usd, UsdGeom, Vt

from envydepth_usd.annotations import sanitize_prim_name
from envydepth_usd.lights import DEFAULT_BUDGET, LightSet, palette, reduce_vpls
from envydepth_usd.usd import LAYER_API, author
from envydepth_usd.usd.finite import non_finite_attributes
from envydepth_usd.usd.author import GUIDE_PURPOSE, LAYERS_PATH, SCHEMA_ATTRIBUTES
from envydepth_usd.usd.lights import DEFAULT_VARIANT, LIGHT_RADIUS, VARIANT_SET, VARIANTS
from envydepth_usd.usd.residual import residual_digest, residual_path_for

_T = Sdf.ValueTypeNames
_PARAM_ATTRS = {"height": "envydepth:height", "distance": "envydepth:distance",
                "reference": "envydepth:reference", "max_distance": "envydepth:maxDistance"}


# --------------------------------------------------------------------------
# the whole write

def reference_stage(recon, path, lights: int = DEFAULT_BUDGET, emissive=None,
                    representation=author.DEFAULT_REPRESENTATION,
                    lights_only: bool = False) -> Usd.Stage:
    """The in-memory stage the reference writer builds for ``path``; its
    ``emissive`` representation (hand-built in the tests, else computed) is
    the writer's, planned by the writer's own :func:`author.plan_textures`.
    ``lights_only``: the ``lights`` representation alone."""
    path = Path(path).absolute()
    pixels = np.ascontiguousarray(recon.residual, dtype=np.float32)
    residual = residual_path_for(path, residual_digest(pixels, recon.colorspace or None))
    em = None if lights_only else author.plan_textures(recon, path, emissive)[1]
    with _reference_layer_authoring(), np.errstate(over="ignore", invalid="ignore"):
        return author._build_stage(recon, path, residual, lambda f, m: None, int(lights),
                                   None, em, representation)


def write_reference(recon, path, lights: int = DEFAULT_BUDGET, emissive=None,
                    representation=author.DEFAULT_REPRESENTATION) -> tuple[Path, Path]:
    """Write the reference stage and its textures; (stage, residual) paths.
    Not atomic and without the output checks (but with the walk of the whole
    layer for non-finite values): a test and benchmark tool."""
    path = Path(path).absolute()
    if emissive is None:                 # computed once, as the writer does
        from envydepth_usd.emissive import emissive_representation
        emissive = emissive_representation(recon)
    stage = reference_stage(recon, path, lights, emissive, representation)
    # the walk of the whole layer the writer made before anything was written
    assert non_finite_attributes(stage) == [], "non-finite values"
    pixels = np.ascontiguousarray(recon.residual, dtype=np.float32)
    colorspace = recon.colorspace or None
    residual = residual_path_for(path, residual_digest(pixels, colorspace))
    _write_residual(residual, pixels, colorspace)
    for texture in author.plan_textures(recon, path, emissive)[1].textures():
        _write_residual(texture.path, texture.pixels, colorspace)
    _export_layer(stage.GetRootLayer(), path)
    return path, residual


def _write_residual(residual, pixels, colorspace):
    import OpenImageIO as oiio

    h, w, c = pixels.shape
    out = oiio.ImageOutput.create(str(residual))
    spec = oiio.ImageSpec(w, h, c, oiio.FLOAT)
    spec.channelnames = ("R", "G", "B")
    spec.attribute("compression", "zip")
    if colorspace:
        spec.attribute("oiio:ColorSpace", colorspace)
    assert out.open(str(residual), spec) and out.write_image(pixels), oiio.geterror()
    out.close()


def _export_layer(layer, path):
    fmt = {"format": "usdc"} if path.suffix.lower() == ".usd" else {}
    assert layer.Export(str(path), comment="", args=fmt)


def open_stage(path, *_):
    """The reference's stage: a new in-memory one."""
    return Usd.Stage.CreateInMemory(Path(path).name)


@contextlib.contextmanager
def _reference_layer_authoring():
    real = author._open_stage, author._author_layer
    author._open_stage, author._author_layer = open_stage, author_layer
    try:
        yield
    finally:
        author._open_stage, author._author_layer = real


# --------------------------------------------------------------------------
# one layer, one call per spec (frozen)

def author_layer(stage, lr, shape, schema_ok, budget=1, *_, **__):
    layer_path = LAYERS_PATH.AppendChild(sanitize_prim_name(lr.name))
    xform = UsdGeom.Xform.Define(stage, layer_path)
    prim = xform.GetPrim()
    if schema_ok:
        prim.ApplyAPI(LAYER_API)
    else:
        prim.AddAppliedSchema(LAYER_API)
    for name, value in _schema_values(lr).items():
        type_name, variability = SCHEMA_ATTRIBUTES[name]
        attr = prim.CreateAttribute(name, type_name, False, variability)
        attr.Set(value)
    vpls = lr.vpls
    positions = np.asarray(vpls.positions, dtype=np.float64).reshape(-1, 3)
    normals = np.asarray(vpls.normals, dtype=np.float64).reshape(-1, 3)
    _author_proxy(stage, layer_path.AppendChild("Proxy"), vpls, shape)
    _author_vpls(stage, layer_path.AppendChild("VPLs"), vpls, positions, normals)
    author_lights(stage, layer_path.AppendChild("Lights"), reduce_vpls(vpls, max(budget, 1)))


def _schema_values(lr) -> dict:
    prim = lr.layer.primitive
    geom = lr.geometry or {}
    values: dict = {"envydepth:primitive": prim.type, "envydepth:layerName": lr.name}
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
    pixels = int(np.count_nonzero(lr.selection)) if lr.selection is not None else n_vpl + missed
    values["envydepth:pixelCount"] = pixels
    values["envydepth:vplCount"] = n_vpl
    values["envydepth:missedCount"] = missed
    return values


def _vec3f(a):
    return Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(a, dtype=np.float32).reshape(-1, 3))


def _extent(lo, hi):
    return Vt.Vec3fArray([Gf.Vec3f(*map(float, lo)), Gf.Vec3f(*map(float, hi))])


def proxy_faces(pixels, positions, shape):
    height, width = int(shape[0]), int(shape[1])
    pixels = np.asarray(pixels, dtype=np.int64).reshape(-1, 2)
    positions = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    if len(pixels) == 0 or height < 2:
        return np.zeros((0, 4), dtype=np.int32)
    index = np.full((height, width), -1, dtype=np.int64)
    index[pixels[:, 0], pixels[:, 1]] = np.arange(len(pixels))
    ncols = width if width > 2 else width - 1
    if ncols <= 0:
        return np.zeros((0, 4), dtype=np.int32)
    right = np.roll(index, -1, axis=1)[:, :ncols]
    left = index[:, :ncols]
    a, b = left[:-1], right[:-1]
    d, c = left[1:], right[1:]
    ok = (a >= 0) & (b >= 0) & (c >= 0) & (d >= 0)
    quads = np.stack([a[ok], b[ok], c[ok], d[ok]], axis=1)
    if len(quads) == 0:
        return quads.astype(np.int32)
    p = positions[quads]
    normal = np.cross(p[:, 2] - p[:, 0], p[:, 3] - p[:, 1])
    centre = p.mean(axis=1)
    flip = np.einsum("ij,ij->i", normal, -centre) < 0
    quads[flip] = quads[flip][:, ::-1]
    return quads.astype(np.int32)


def _author_proxy(stage, path, vpls, shape):
    mesh = UsdGeom.Mesh.Define(stage, path)
    positions = np.asarray(vpls.positions, dtype=np.float64).reshape(-1, 3)
    quads = proxy_faces(vpls.pixels, positions, shape)
    mesh.CreatePointsAttr(_vec3f(positions))
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(quads), 4, dtype=np.int32)))
    mesh.CreateFaceVertexIndicesAttr(
        Vt.IntArray.FromNumpy(np.ascontiguousarray(quads.ravel(), dtype=np.int32)))
    mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    mesh.CreateDoubleSidedAttr(True)
    mesh.CreatePurposeAttr(GUIDE_PURPOSE)
    color = mesh.CreateDisplayColorPrimvar(UsdGeom.Tokens.vertex)
    color.Set(_vec3f(np.asarray(vpls.radiance).reshape(-1, 3)))
    if len(positions):
        mesh.CreateExtentAttr(_extent(positions.min(axis=0), positions.max(axis=0)))


def _author_vpls(stage, path, vpls, positions, normals):
    points = UsdGeom.Points.Define(stage, path)
    solid_angle = np.asarray(vpls.solid_angle, dtype=np.float64).ravel()
    d = np.linalg.norm(positions, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        cos = np.nan_to_num(-np.einsum("ij,ij->i", normals, positions) / d, nan=0.0)
    area = solid_angle * d * d / np.maximum(cos, 1e-6)
    widths = np.sqrt(4.0 * area / np.pi)
    points.CreatePurposeAttr(GUIDE_PURPOSE)
    points.CreatePointsAttr(_vec3f(positions))
    points.CreateNormalsAttr(_vec3f(normals))
    points.SetNormalsInterpolation(UsdGeom.Tokens.vertex)
    points.CreateWidthsAttr(Vt.FloatArray.FromNumpy(widths.astype(np.float32)))
    points.SetWidthsInterpolation(UsdGeom.Tokens.vertex)
    pv = UsdGeom.PrimvarsAPI(points.GetPrim())
    pv.CreatePrimvar("envydepth:radiantIntensity", _T.Color3fArray,
                     UsdGeom.Tokens.vertex).Set(_vec3f(np.asarray(vpls.intensity).reshape(-1, 3)))
    pv.CreatePrimvar("envydepth:solidAngle", _T.FloatArray, UsdGeom.Tokens.vertex).Set(
        Vt.FloatArray.FromNumpy(solid_angle.astype(np.float32)))
    pix = np.ascontiguousarray(np.asarray(vpls.pixels).reshape(-1, 2), dtype=np.int32)
    pv.CreatePrimvar("envydepth:pixel", _T.Int2Array, UsdGeom.Tokens.vertex).Set(
        Vt.Vec2iArray.FromNumpy(pix))
    if len(positions):
        half = (widths / 2.0)[:, None]
        points.CreateExtentAttr(_extent((positions - half).min(axis=0),
                                        (positions + half).max(axis=0)))


# --------------------------------------------------------------------------
# the lightRepresentation variants, one call per attribute spec (frozen)

def orientation_quaternions(axes):
    a = np.asarray(axes, dtype=np.float64).reshape(-1, 3)
    a = a / np.maximum(np.linalg.norm(a, axis=1, keepdims=True), 1e-12)
    z = np.array([0.0, 0.0, -1.0])
    real = 1.0 + a @ z
    imag = np.cross(z, a)
    q = np.concatenate([imag, real[:, None]], axis=1)
    q[real < 1e-9] = [1.0, 0.0, 0.0, 0.0]
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def light_radii(positions, cluster_radii=None):
    r = np.minimum(LIGHT_RADIUS, 0.25 * np.linalg.norm(positions, axis=1))
    if cluster_radii is not None:
        r = np.minimum(r, np.maximum(0.5 * cluster_radii, 1e-4))
    return r


def _attr(prim, name, type_name, value, uniform=False):
    a = Sdf.AttributeSpec(prim, name, type_name,
                          Sdf.VariabilityUniform if uniform else Sdf.VariabilityVarying)
    a.default = value
    return a


def light_spec(layer, path, kind, radius, radiance, q=None, position=None):
    spec = Sdf.CreatePrimInLayer(layer, path)
    spec.specifier = Sdf.SpecifierDef
    spec.typeName = kind
    top = float(radiance.max())
    colour = radiance / top if top > 0 else np.ones(3)
    _attr(spec, "inputs:intensity", _T.Float, top)
    _attr(spec, "inputs:color", _T.Color3f, Gf.Vec3f(*map(float, colour)))
    _attr(spec, "inputs:radius", _T.Float, float(radius))
    _attr(spec, "inputs:normalize", _T.Bool, False)
    r = float(radius)
    if kind == "SphereLight":
        spec.SetInfo("apiSchemas", Sdf.TokenListOp.Create(prependedItems=["ShapingAPI"]))
        _attr(spec, "inputs:shaping:cone:angle", _T.Float, 90.0)
        _attr(spec, "inputs:shaping:cone:softness", _T.Float, 0.0)
        _attr(spec, "inputs:shaping:focus", _T.Float, 1.0)
        ext = [Gf.Vec3f(-r, -r, -r), Gf.Vec3f(r, r, r)]
    else:
        ext = [Gf.Vec3f(-r, -r, 0.0), Gf.Vec3f(r, r, 0.0)]
    _attr(spec, "extent", _T.Float3Array, Vt.Vec3fArray(ext))
    if position is not None:
        _attr(spec, "xformOp:translate", _T.Double3, Gf.Vec3d(*map(float, position)))
        _attr(spec, "xformOp:orient", _T.Quatf, Gf.Quatf(float(q[3]), Gf.Vec3f(*map(float, q[:3]))))
        _attr(spec, "xformOpOrder", _T.TokenArray,
              Vt.TokenArray(["xformOp:translate", "xformOp:orient"]), uniform=True)
    return spec


def author_lights(stage, path, lights):
    UsdGeom.Xform.Define(stage, path)
    keep = (np.maximum(lights.intensity, 0.0).max(axis=1) > 0) if len(lights) else []
    pos = lights.positions[keep]
    axes = lights.axes[keep]
    I = np.maximum(lights.intensity[keep], 0.0)
    q = orientation_quaternions(axes)
    r = light_radii(pos, None if lights.radii is None else lights.radii[keep])
    L = I / (np.pi * r * r)[:, None]
    pal = palette(LightSet(pos, axes, I, lights.counts[keep], np.zeros(0, np.int64)), LIGHT_RADIUS)
    layer = stage.GetRootLayer()
    with Sdf.ChangeBlock():
        prim = layer.GetPrimAtPath(path)
        vsets = Sdf.VariantSetSpec(prim, VARIANT_SET)
        for name in VARIANTS:
            Sdf.VariantSpec(vsets, name)
        prim.variantSetNameList.Prepend(VARIANT_SET)
        prim.variantSelections[VARIANT_SET] = DEFAULT_VARIANT
        for variant, kind in (("disks", "DiskLight"), ("spheres", "SphereLight")):
            base = path.AppendVariantSelection(VARIANT_SET, variant)
            for j in range(len(pos)):
                light_spec(layer, base.AppendChild(f"Light_{j:05d}"), kind, r[j], L[j], q[j], pos[j])
        _instancer_spec(layer, path.AppendVariantSelection(VARIANT_SET, "instanced")
                        .AppendChild("Instancer"), pos, q, pal)


def _instancer_spec(layer, path, pos, q, pal):
    spec = Sdf.CreatePrimInLayer(layer, path)
    spec.specifier = Sdf.SpecifierDef
    spec.typeName = "PointInstancer"
    protos = Sdf.CreatePrimInLayer(layer, path.AppendChild("Prototypes"))
    protos.specifier = Sdf.SpecifierDef
    protos.typeName = "Scope"
    targets = []
    for p, colour in enumerate(pal.colours):
        ppath = path.AppendChild("Prototypes").AppendChild(f"Light_{p:03d}")
        light_spec(layer, ppath, "SphereLight", LIGHT_RADIUS, pal.radiance[p] * colour)
        targets.append(ppath)
    rel = Sdf.RelationshipSpec(spec, "prototypes", custom=False)
    for t in targets:
        rel.targetPathList.Append(t.StripAllVariantSelections())
    _attr(spec, "protoIndices", _T.IntArray, Vt.IntArray.FromNumpy(pal.labels.astype(np.int32)))
    _attr(spec, "positions", _T.Point3fArray,
          Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(pos, dtype=np.float32).reshape(-1, 3)))
    _attr(spec, "orientations", _T.QuathArray,
          Vt.QuathArray.FromNumpy(np.ascontiguousarray(q, dtype=np.float16).reshape(-1, 4)))
    s = np.repeat(pal.scales[:, None], 3, axis=1).astype(np.float32)
    _attr(spec, "scales", _T.Float3Array, Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(s)))
    if len(pos):
        lo = pos.min(axis=0) - LIGHT_RADIUS
        hi = pos.max(axis=0) + LIGHT_RADIUS
        _attr(spec, "extent", _T.Float3Array,
              Vt.Vec3fArray([Gf.Vec3f(*map(float, lo)), Gf.Vec3f(*map(float, hi))]))


# --------------------------------------------------------------------------
# comparing two layers

def _same_value(a, b) -> bool:
    if type(a) is not type(b):
        return False
    if isinstance(a, (Gf.Quatf, Gf.Quatd, Gf.Quath)):
        return _same_value(a.GetReal(), b.GetReal()) and \
            _same_value(tuple(a.GetImaginary()), tuple(b.GetImaginary()))
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same_value(a[k], b[k]) for k in a)
    try:
        x, y = np.asarray(a), np.asarray(b)
    except (TypeError, ValueError):
        return a == b
    if x.dtype.kind in "fciub" and y.dtype.kind in "fciub":
        # bit for bit: NaN equals NaN, -0 differs from 0
        return x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes()
    return a == b


def _children(layer, path):
    """The ordered children fields of a spec (not info keys)."""
    spec = layer.GetObjectAtPath(path)
    out = {}
    if isinstance(spec, (Sdf.PrimSpec, Sdf.PseudoRootSpec)):
        out["nameChildren"] = list(spec.nameChildren.keys())
        out["properties"] = list(spec.properties.keys())
    if isinstance(spec, Sdf.PrimSpec):
        out["variantSets"] = list(spec.variantSets.keys())
    if isinstance(spec, Sdf.VariantSetSpec):
        out["variants"] = list(spec.variants.keys())
    if isinstance(spec, Sdf.VariantSpec):
        out["nameChildren"] = list(spec.primSpec.nameChildren.keys())
        out["properties"] = list(spec.primSpec.properties.keys())
        out["variantSets"] = list(spec.primSpec.variantSets.keys())
    if isinstance(spec, Sdf.RelationshipSpec):
        out["targets"] = str(spec.targetPathList)
    if isinstance(spec, Sdf.AttributeSpec):
        out["connections"] = str(spec.connectionPathList)
    return out


#: Fields ListInfoKeys leaves out when their value is empty.
_CORE_FIELDS = ("specifier", "typeName", "default", "custom", "variability", "active",
                "kind", "instanceable", "apiSchemas", "variantSetNames", "variantSelection",
                "interpolation", "elementSize", "documentation", "comment", "hidden",
                "permission", "prefix", "suffix", "targetPaths", "connectionPaths")


def _fields(spec) -> list:
    owner = spec.primSpec if isinstance(spec, Sdf.VariantSpec) else spec
    keys = set(spec.ListInfoKeys()) | {f"variant:{k}" for k in owner.ListInfoKeys()
                                       if owner is not spec}
    for k in _CORE_FIELDS:
        if owner.HasInfo(k):
            keys.add(k if owner is spec else f"variant:{k}")
    return sorted(keys)


def _info(spec, key):
    if key.startswith("variant:"):
        return spec.primSpec.GetInfo(key[len("variant:"):])
    return spec.GetInfo(key)


def _paths(layer) -> list:
    """Every spec path but relationship targets' (specs without fields,
    which a file does not keep; the targets are compared as the
    relationship's list op)."""
    paths = []
    layer.Traverse(Sdf.Path.absoluteRootPath,
                   lambda p: None if p.IsTargetPath() else paths.append(p))
    return paths


def _small_leaf(spec) -> bool:
    """A prim spec without children, variant sets or arrays of more than 64
    elements: compared as one piece of usda text (shortest round-trip
    numbers, so equal text is equal values) instead of field by field."""
    if not isinstance(spec, Sdf.PrimSpec) or spec.nameChildren or spec.variantSets:
        return False
    for attr in spec.attributes:
        if attr.typeName.isArray:
            value = attr.default
            if value is not None and len(value) > 64:
                return False
    return True


def layer_differences(a: Sdf.Layer, b: Sdf.Layer, limit: int = 10) -> list[str]:
    """What differs between two layers (empty when they are the same): the
    set and order of specs, each spec's type, children order, fields and
    values (bit for bit), and time samples. At most ``limit`` lines."""
    out = []
    pa, pb = _paths(a), _paths(b)
    in_b = set(pb)
    if set(pa) != in_b:
        only_a, only_b = sorted(set(pa) - in_b), sorted(in_b - set(pa))
        out.append(f"specs only in the first: {only_a[:5]} ({len(only_a)}); "
                   f"only in the second: {only_b[:5]} ({len(only_b)})")
    as_text = {p for p in pa if p.IsPrimPath() and _small_leaf(a.GetPrimAtPath(p))}
    for path in pa:
        if len(out) >= limit:
            break
        if path not in in_b or (path.IsPropertyPath() and path.GetPrimPath() in as_text):
            continue
        sa, sb = a.GetObjectAtPath(path), b.GetObjectAtPath(path)
        if type(sa) is not type(sb):
            out.append(f"{path}: {type(sa).__name__} != {type(sb).__name__}")
            continue
        if path in as_text:
            if sa.GetAsText() != sb.GetAsText():
                out.append(f"{path}: {sa.GetAsText()[:300]} != {sb.GetAsText()[:300]}")
            continue
        ca, cb = _children(a, path), _children(b, path)
        if ca != cb:
            out.append(f"{path}: children {ca} != {cb}")
        ka, kb = _fields(sa), _fields(sb)
        if ka != kb:
            out.append(f"{path}: fields {ka} != {kb}")
            continue
        for key in ka:
            va, vb = _info(sa, key), _info(sb, key)
            if not _same_value(va, vb):
                out.append(f"{path}: {key} {str(va)[:200]} != {str(vb)[:200]}")
        ta, tb = a.ListTimeSamplesForPath(path), b.ListTimeSamplesForPath(path)
        if list(ta) != list(tb):
            out.append(f"{path}: time samples {list(ta)} != {list(tb)}")
        else:
            for t in ta:
                if not _same_value(a.QueryTimeSample(path, t), b.QueryTimeSample(path, t)):
                    out.append(f"{path}: time sample {t} differs")
    return out[:limit]
