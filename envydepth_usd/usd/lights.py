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
one change block (one notification, not one per light). The writer does
not author them one Python call per spec: :func:`lights_layer` writes the
``Lights`` prims of all layers as usda text (:mod:`.lights_text`), parsed in
one call into the layer the stage is then built on, and :func:`place_lights`
moves each into place: the same specs and values as :func:`light_spec`
authors one call each, in a fraction of the time
(tests/test_stage_equality.py, benchmarks/bench_write.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pxr import Gf, Sdf, Usd, UsdGeom, UsdLux, Vt

from ..errors import InputError
from ..lights import LightSet, palette
from .lights_text import light_values, lights_prim_text, non_finite_lights, parse_usda
from .names import VARIANT_SET, VARIANTS

__all__ = ["VARIANT_SET", "VARIANTS", "DEFAULT_VARIANT", "LIGHT_RADIUS",
           "BulkLights", "lights_layer", "place_lights", "author_lights", "read_lights",
           "orientation_quaternions", "light_radii", "light_spec"]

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


@dataclass
class BulkLights:
    """The ``Lights`` prims of several layers, parsed into one layer at
    temporary root prims (:func:`lights_layer`), each to be moved to its
    place by :func:`place_lights`."""

    layer: Sdf.Layer
    #: final ``Lights`` path -> the root prim holding it until it is placed
    parked: dict
    #: variant paths whose values were checked finite from their arrays
    checked: list


def lights_layer(entries, non_finite: list | None = None) -> BulkLights:
    """Parse the ``Lights`` prims of ``entries`` into one new layer.

    Parameters
    ----------
    entries : iterable of (Sdf.Path, LightSet)
        Each layer's final ``Lights`` path and its cluster lights (lights
        without intensity are skipped).
    non_finite : list, optional
        When given, the values of the ``disks`` and ``spheres`` variants are
        checked from the arrays they are written from: the path of each of
        their attributes that holds a NaN or an infinity is appended (and
        the variant paths go to ``checked``: a walk may skip them).

    Notes
    -----
    A stage opened on the returned layer and masked to the stage's root prim
    is the writer's stage: moving a parked prim into place
    (:func:`place_lights`) is a rename of its specs in the layer, where
    copying them took three times as long.
    """
    texts, parked, checked = ["#usda 1.0\n"], {}, []
    for i, (path, lights) in enumerate(entries):
        path = Sdf.Path(path)
        values, instancer = _prepared(lights)
        name = f"EnvyDepthLights_{i}"
        texts.append(lights_prim_text(name, path, VARIANT_SET, DEFAULT_VARIANT, values,
                                      instancer))
        parked[path] = Sdf.Path.absoluteRootPath.AppendChild(name)
        if non_finite is not None:
            for variant in ("disks", "spheres"):
                base = path.AppendVariantSelection(VARIANT_SET, variant)
                non_finite.extend(non_finite_lights(base, values))
                checked.append(base)
    return BulkLights(parse_usda("".join(texts)), parked, checked)


def place_lights(bulk: BulkLights, path: Sdf.Path) -> None:
    """Move the parked ``Lights`` prim of ``path`` to ``path`` (appended to
    its parent's children, as if it had been authored there now)."""
    path = Sdf.Path(path)
    edit = Sdf.BatchNamespaceEdit()
    edit.Add(Sdf.NamespaceEdit.ReparentAndRename(
        bulk.parked.pop(path), path.GetParentPath(), path.name, -1))
    if not bulk.layer.Apply(edit):
        raise RuntimeError(f"USD could not move the lights to {path}")


def author_lights(stage: Usd.Stage, path: Sdf.Path, lights: LightSet,
                  non_finite: list | None = None) -> tuple:
    """Author ``<layer>/Lights`` with its ``lightRepresentation`` variants
    into a stage's root layer (what :func:`lights_layer` and
    :func:`place_lights` do for the writer, for one prim of any stage).

    Parameters
    ----------
    stage : Usd.Stage
        Its root layer is the edit target; ``path``'s parent exists.
    path : Sdf.Path
        The ``Lights`` prim path.
    lights : LightSet
        The layer's cluster lights (lights without intensity are skipped).
    non_finite : list, optional
        As :func:`lights_layer`.

    Returns
    -------
    tuple of Sdf.Path
        The variant paths checked finite from their arrays.
    """
    path = Sdf.Path(path)
    bulk = lights_layer([(path, lights)], non_finite)
    Sdf.CopySpec(bulk.layer, bulk.parked[path], stage.GetRootLayer(), path)
    return tuple(bulk.checked)


def _prepared(lights: LightSet):
    """The values of the cluster lights and the instancer's arguments."""
    keep = (np.maximum(lights.intensity, 0.0).max(axis=1) > 0) if len(lights) else []
    pos = lights.positions[keep]
    axes = lights.axes[keep]
    I = np.maximum(lights.intensity[keep], 0.0)
    q = orientation_quaternions(axes)
    r = light_radii(pos, None if lights.radii is None else lights.radii[keep])
    L = I / (np.pi * r * r)[:, None]
    pal = palette(LightSet(pos, axes, I, lights.counts[keep], np.zeros(0, np.int64)),
                  LIGHT_RADIUS)
    return light_values(L, r, q, pos), (pos, q, pal, LIGHT_RADIUS)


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
