"""The renderer-facing lights of a layer: the ``lightRepresentation`` variants.

:func:`author_lights` writes a layer's :class:`~envydepth_usd.lights.LightSet`
(the budget reduction of its VPLs) under ``<layer>/Lights`` as the variant set
``lightRepresentation``; :func:`read_lights` reads any variant back as a
``LightSet`` (the preview renderer, the benchmark and the tests use it, so
what is measured is what was authored).

==============  ==============================================================
variant         content under ``Lights``
==============  ==============================================================
``disks``       (selected) one ``DiskLight`` per cluster light, ``Light_00000``
                ... : one-sided Lambertian emitters, like the VPLs
``spheres``     one ``SphereLight`` per cluster light with ``ShapingAPI``
                (cone 90 degrees, focus 1)
``instanced``   ``Instancer`` (PointInstancer) of SphereLight prototypes
                ``Instancer/Prototypes/Light_000`` ...: a palette of colours
                times a ladder of intensities, fine-tuned by each instance's
                scale
``none``        nothing: for pipelines that read the ``VPLs`` points
==============  ==============================================================

Emission model and UsdLux semantics
-----------------------------------
Every cluster light stands for a one-sided Lambertian point of on-axis
radiant intensity ``I`` (RGB) and axis ``a`` (:mod:`envydepth_usd.lights`).
We follow the UsdLux clarification (OpenUSD 25.05):
a light's emitted radiance is ``L = intensity * 2^exposure * color``
(``normalize = false``, exposure not authored), radii are world-space. All
lights are oriented so that their local -Z (the UsdLux emission axis of disks
and of shaping) is ``a``, by ``xformOp:orient``.

* DiskLight of radius ``r``: emits ``L`` from one face into -Z, so its
  radiant intensity is ``pi r^2 L cos(theta)``: exactly the VPL lobe. So
  ``L = I / (pi r^2)``. No interpretation is involved; this is why
  ``disks`` is the selected variant.
* SphereLight of radius ``r`` with ShapingAPI ``cone:angle = 90``,
  ``cone:softness = 0`` and ``focus = 1``: a small sphere (r much smaller
  than its distance to any receiver) of intensity ``pi r^2 L`` confined to
  the front hemisphere, with the focus read as a cosine power about the
  light's axis (what spot lights do): the same lobe, same
  ``L = I / (pi r^2)``. Caveat: the 25.05 text defines focus against the
  light's *surface* normal; for a finite sphere that leaves the intensity
  uniform within the cone (times 2/3), i.e. a hemisphere lobe. A renderer
  reading it that way (or ignoring focus, as Blender's importer does)
  renders these lights wrongly away from the probe; the benchmark measures
  that case too.
* Instanced: the prototype's radiance ``L_p`` and colour come from a
  palette of 16 colours times intensity levels 1.25 apart
  (:func:`envydepth_usd.lights.palette`); the instance's uniform scale
  ``s`` (within 1.25^+-0.5) makes the world radius ``s r`` and so the
  intensity ``pi (s r)^2 L_p`` (radiance is kept when normalize is off).
  Blender ignores instance scale for a light's power; the ladder keeps it
  within 25% per light there.

``r`` is :data:`LIGHT_RADIUS`, capped at a quarter of the light's distance
to the probe and at half the radius of the disc with the cluster's surface
area, so neighbouring lights never overlap (Cycles' MIS undercounts
coincident emitters). ``treatAsPoint`` is deliberately not authored:
Blender's importer then drops the radius, and with it the ``pi r^2`` of an
unnormalized light, which made the spheres 150 times too bright in Cycles
(benchmarks/validate_cycles.py). Lights are authored at the Sdf level in
one change block (one notification, not one per light); the ``disks`` and
``spheres`` lights, thousands of prims, are written as usda text, parsed in
one call and copied into the variant in one ``Sdf.CopySpec``: the same specs
and values as :func:`light_spec` authors one Python call each, in a fraction
of the time (tests/test_stage_equality.py, benchmarks/bench_write.py).
"""

from __future__ import annotations

import numpy as np
from pxr import Gf, Sdf, Usd, UsdGeom, UsdLux, Vt

from ..errors import InputError
from ..lights import LightSet, palette

__all__ = ["VARIANT_SET", "VARIANTS", "DEFAULT_VARIANT", "LIGHT_RADIUS",
           "author_lights", "read_lights", "orientation_quaternions", "light_radii",
           "light_spec"]

VARIANT_SET = "lightRepresentation"
VARIANTS = ("disks", "spheres", "instanced", "none")
DEFAULT_VARIANT = "disks"
#: Radius of the authored lights (m), capped at a quarter of the distance.
LIGHT_RADIUS = 0.05

_T = Sdf.ValueTypeNames


def orientation_quaternions(axes: np.ndarray) -> np.ndarray:
    """Unit quaternions ``(i, j, k, real)`` rotating local -Z onto each axis."""
    a = np.asarray(axes, dtype=np.float64).reshape(-1, 3)
    a = a / np.maximum(np.linalg.norm(a, axis=1, keepdims=True), 1e-12)
    z = np.array([0.0, 0.0, -1.0])
    real = 1.0 + a @ z
    imag = np.cross(z, a)
    q = np.concatenate([imag, real[:, None]], axis=1)
    opposite = real < 1e-9          # axis = +Z: half turn about X
    q[opposite] = [1.0, 0.0, 0.0, 0.0]
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def light_radii(positions: np.ndarray, cluster_radii=None) -> np.ndarray:
    """The radius of each light: at most LIGHT_RADIUS, a quarter of its
    distance from the probe, and half its cluster's own radius."""
    r = np.minimum(LIGHT_RADIUS, 0.25 * np.linalg.norm(positions, axis=1))
    if cluster_radii is not None:
        # neighbouring coplanar lights must not overlap: a renderer's BSDF
        # rays find only the first of two coincident emitters (Cycles' MIS
        # then undercounts them)
        r = np.minimum(r, np.maximum(0.5 * cluster_radii, 1e-4))
    return r


def _attr(prim, name, type_name, value, uniform=False):
    a = Sdf.AttributeSpec(prim, name, type_name,
                          Sdf.VariabilityUniform if uniform else Sdf.VariabilityVarying)
    a.default = value
    return a


def light_spec(layer, path, kind, radius, radiance, q=None, position=None):
    """One SphereLight/DiskLight prim spec (Sdf level)."""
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
        _attr(spec, "xformOp:orient", _T.Quatf,
              Gf.Quatf(float(q[3]), Gf.Vec3f(*map(float, q[:3]))))
        _attr(spec, "xformOpOrder", _T.TokenArray,
              Vt.TokenArray(["xformOp:translate", "xformOp:orient"]), uniform=True)
    return spec


def author_lights(stage: Usd.Stage, path: Sdf.Path, lights: LightSet,
                  non_finite: list | None = None) -> tuple:
    """Author ``<layer>/Lights`` with its ``lightRepresentation`` variants.

    Parameters
    ----------
    stage : Usd.Stage
        Being built; its root layer is the edit target.
    path : Sdf.Path
        The ``Lights`` prim path.
    lights : LightSet
        The layer's cluster lights (lights without intensity are skipped).
    non_finite : list, optional
        When given, the values of the ``disks`` and ``spheres`` variants are
        checked from the arrays they are written from: the path of each of
        their attributes that holds a NaN or an infinity is appended.

    Returns
    -------
    tuple of Sdf.Path
        The variant paths whose values were so checked (a walk of the layer
        for non-finite values may skip them); empty without ``non_finite``.
    """
    UsdGeom.Xform.Define(stage, path)
    keep = (np.maximum(lights.intensity, 0.0).max(axis=1) > 0) if len(lights) else []
    pos = lights.positions[keep]
    axes = lights.axes[keep]
    I = np.maximum(lights.intensity[keep], 0.0)
    q = orientation_quaternions(axes)
    r = light_radii(pos, None if lights.radii is None else lights.radii[keep])
    L = I / (np.pi * r * r)[:, None]
    pal = palette(LightSet(pos, axes, I, lights.counts[keep], np.zeros(0, np.int64)),
                  LIGHT_RADIUS)
    values = _light_values(L, r, q, pos)
    kinds = (("disks", "DiskLight"), ("spheres", "SphereLight"))
    # The cluster lights are written as usda text and parsed in one call:
    # thousands of prim specs and tens of thousands of attribute specs, one
    # Python call each, took seconds; the parsed specs are copied in whole.
    bulk = Sdf.Layer.CreateAnonymous(".usda")
    bulk.ImportFromString(_lights_text(kinds, values))
    layer = stage.GetRootLayer()
    checked = []
    with Sdf.ChangeBlock():
        prim = layer.GetPrimAtPath(path)
        vsets = Sdf.VariantSetSpec(prim, VARIANT_SET)
        for name in VARIANTS:
            Sdf.VariantSpec(vsets, name)
        prim.variantSetNameList.Prepend(VARIANT_SET)
        prim.variantSelections[VARIANT_SET] = DEFAULT_VARIANT
        for variant, kind in kinds:
            base = path.AppendVariantSelection(VARIANT_SET, variant)
            if len(pos):
                Sdf.CopySpec(bulk, Sdf.Path.absoluteRootPath.AppendChild(variant), layer, base)
            if non_finite is not None:
                non_finite.extend(_non_finite_lights(base, kind, values))
                checked.append(base)
        _instancer_spec(layer, path.AppendVariantSelection(VARIANT_SET, "instanced")
                        .AppendChild("Instancer"), pos, q, pal)
    return tuple(checked)


def _light_values(L, r, q, pos) -> dict:
    """The authored values of each cluster light, as :func:`light_spec`
    writes them (float32 where the attribute is float)."""
    top = L.max(axis=1) if len(L) else np.zeros(0)
    lit = top > 0
    with np.errstate(invalid="ignore", divide="ignore"):
        colour = np.where(lit[:, None], L / np.where(lit, top, 1.0)[:, None], 1.0)
    return {"inputs:intensity": top.astype(np.float32),
            "inputs:color": colour.astype(np.float32),
            "inputs:radius": np.asarray(r, dtype=np.float32),
            "xformOp:translate": np.asarray(pos, dtype=np.float64),
            "xformOp:orient": np.asarray(q, dtype=np.float32)}


_HEAD = {"DiskLight": 'def DiskLight "Light_%05d"\n{\n',
         "SphereLight": 'def SphereLight "Light_%05d" (\nprepend apiSchemas = ["ShapingAPI"]\n)\n{\n'}
_BODY = ("float inputs:intensity = %r\ncolor3f inputs:color = (%r, %r, %r)\n"
         "float inputs:radius = %r\nbool inputs:normalize = 0\n")
_SHAPING = ("float inputs:shaping:cone:angle = 90\nfloat inputs:shaping:cone:softness = 0\n"
            "float inputs:shaping:focus = 1\n")
_EXTENT = {"DiskLight": "float3[] extent = [(%r, %r, 0), (%r, %r, 0)]\n",
           "SphereLight": "float3[] extent = [(%r, %r, %r), (%r, %r, %r)]\n"}
_XFORM = ("double3 xformOp:translate = (%r, %r, %r)\nquatf xformOp:orient = (%r, %r, %r, %r)\n"
          'uniform token[] xformOpOrder = ["xformOp:translate", "xformOp:orient"]\n}\n')


def _lights_text(kinds, values) -> str:
    """usda text of one ``over "<variant>"`` prim per variant holding its
    lights, property for property as :func:`light_spec` authors them.
    Numbers are Python's shortest round-trip repr of the float32 (or
    float64) value, so the parsed values are the same bit for bit."""
    intensity = values["inputs:intensity"].astype(np.float64).tolist()
    colour = values["inputs:color"].astype(np.float64).tolist()
    radius = values["inputs:radius"].astype(np.float64).tolist()
    pos = values["xformOp:translate"].tolist()
    q = values["xformOp:orient"].astype(np.float64).tolist()
    out = ["#usda 1.0\n"]
    for variant, kind in kinds:
        out.append(f'over "{variant}"\n{{\n')
        template = (_HEAD[kind] + _BODY + (_SHAPING if kind == "SphereLight" else "")
                    + _EXTENT[kind] + _XFORM)
        for j, (t, c, rr, p, qq) in enumerate(zip(intensity, colour, radius, pos, q)):
            ext = (-rr, -rr, rr, rr) if kind == "DiskLight" else (-rr, -rr, -rr, rr, rr, rr)
            out.append(template % (j, t, c[0], c[1], c[2], rr, *ext, p[0], p[1], p[2],
                                   qq[3], qq[0], qq[1], qq[2]))
        out.append("}\n")
    return "".join(out)


def _non_finite_lights(base: Sdf.Path, kind: str, values: dict) -> list[str]:
    """Paths of the non-finite attributes of the lights under ``base``."""
    bad = []
    for name, v in values.items():
        finite = np.isfinite(v).reshape(len(v), -1).all(axis=1) if len(v) else []
        for j in np.flatnonzero(np.logical_not(finite)):
            prim = base.AppendChild(f"Light_{j:05d}")
            bad.append(str(prim.AppendProperty(name)))
            if name == "inputs:radius":
                bad.append(str(prim.AppendProperty("extent")))
    return bad


def _instancer_spec(layer, path, pos, q, pal) -> None:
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
    _attr(spec, "protoIndices", _T.IntArray,
          Vt.IntArray.FromNumpy(pal.labels.astype(np.int32)))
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
# reading back

def _emission(prim: Usd.Prim) -> tuple[np.ndarray, float, str]:
    """(radiance RGB, radius, kind) of a Sphere/Disk light prim, local space."""
    light = UsdLux.LightAPI(prim)
    intensity = float(light.GetIntensityAttr().Get())
    exposure = float(light.GetExposureAttr().Get() or 0.0)
    colour = np.array(light.GetColorAttr().Get(), dtype=np.float64)
    if prim.IsA(UsdLux.SphereLight):
        radius, kind = float(UsdLux.SphereLight(prim).GetRadiusAttr().Get()), "sphere"
    elif prim.IsA(UsdLux.DiskLight):
        radius, kind = float(UsdLux.DiskLight(prim).GetRadiusAttr().Get()), "disk"
    else:
        raise ValueError(f"{prim.GetPath()} is not a SphereLight or DiskLight")
    L = intensity * 2.0 ** exposure * colour
    return L, radius, kind


def _from_matrix(m: Gf.Matrix4d, L, radius, kind, normalize):
    a = np.array(m, dtype=np.float64)           # row vectors: p' = p M
    origin = a[3, :3]
    axis = -a[2, :3]
    scale = abs(np.linalg.det(a[:3, :3])) ** (1.0 / 3.0)
    rw = radius * scale
    area = (4.0 if kind == "sphere" else 1.0) * np.pi * rw * rw
    Lw = L / area if normalize else L
    return origin, axis / max(np.linalg.norm(axis), 1e-300), np.pi * rw * rw * Lw


def read_lights(stage: Usd.Stage, lights_path: str, variant: str) -> LightSet:
    """The lights of one ``lightRepresentation`` variant, as a LightSet.

    The variant is selected in the stage's session layer (the file is not
    changed). Intensity is the on-axis radiant intensity ``pi r_w^2 L`` with
    ``r_w`` the world-space radius (module docstring).

    Raises
    ------
    InputError
        If the prim or the variant does not exist.
    """
    prim = stage.GetPrimAtPath(lights_path)
    if not prim:
        raise InputError(f"no Lights prim at {lights_path}")
    vset = prim.GetVariantSets().GetVariantSet(VARIANT_SET)
    if not vset or variant not in vset.GetVariantNames():
        raise InputError(f"no {VARIANT_SET} variant {variant!r} on {lights_path}; "
                         f"choose one of {', '.join(VARIANTS)}")
    with Usd.EditContext(stage, stage.GetSessionLayer()):
        vset.SetVariantSelection(variant)
    cache = UsdGeom.XformCache()
    pos, axes, inten = [], [], []
    for p in Usd.PrimRange(prim):
        if p.IsA(UsdGeom.PointInstancer):
            _instanced(p, cache, pos, axes, inten)
        elif p.IsA(UsdLux.SphereLight) or p.IsA(UsdLux.DiskLight):
            if any(a.IsA(UsdGeom.PointInstancer) for a in _ancestors(p, prim)):
                continue
            L, radius, kind = _emission(p)
            norm = bool(UsdLux.LightAPI(p).GetNormalizeAttr().Get())
            o, a, i = _from_matrix(cache.GetLocalToWorldTransform(p), L, radius, kind, norm)
            pos.append(o), axes.append(a), inten.append(i)
    with Usd.EditContext(stage, stage.GetSessionLayer()):
        vset.ClearVariantSelection()
    if not pos:
        return LightSet.empty()
    n = len(pos)
    return LightSet(np.array(pos), np.array(axes), np.array(inten),
                    np.ones(n, np.int64), np.zeros(0, np.int64))


def _ancestors(p, stop):
    q = p.GetParent()
    while q and q != stop:
        yield q
        q = q.GetParent()


def _instanced(p, cache, pos, axes, inten):
    inst = UsdGeom.PointInstancer(p)
    protos = inst.GetPrototypesRel().GetTargets()
    params = []
    stage = p.GetStage()
    for t in protos:
        proto = stage.GetPrimAtPath(t)
        L, radius, kind = _emission(proto)
        params.append((L, radius, kind, bool(UsdLux.LightAPI(proto).GetNormalizeAttr().Get())))
    idx = np.asarray(inst.GetProtoIndicesAttr().Get(), dtype=np.int64)
    xf = inst.ComputeInstanceTransformsAtTime(Usd.TimeCode.Default(), Usd.TimeCode.Default())
    world = cache.GetLocalToWorldTransform(p)
    for m, j in zip(xf, idx):
        L, radius, kind, norm = params[j]
        o, a, i = _from_matrix(m * world, L, radius, kind, norm)
        pos.append(o), axes.append(a), inten.append(i)
