"""The compact distant sources of an output stage (format 2): DistantLights.

Each :class:`~envydepth_usd.reconstruction.DistantSource` of a
reconstruction becomes ``/EnvyDepth/Sun`` (the first), ``/EnvyDepth/Sun1``,
``/EnvyDepth/Sun2``, ... (docs/formats/output-stage.md, "The sun"):

=============================  =================================================
``xformOp:orient``             the rotation taking +Z to the direction toward the
                               source (a DistantLight emits along its -Z axis)
``inputs:angle``               angular diameter, degrees
``inputs:normalize``           true: ``intensity * colour`` is the irradiance
``inputs:intensity``           the irradiance's largest channel
``inputs:color``               the irradiance divided by it (largest channel 1,
                               so no colour picker clamps it)
``envydepth:powerShare``       custom float: its share of the probe's luminance
                               power (``sum Y dOmega``), 0..1
``envydepth:origin``           custom string: ``detected`` or the annotation
                               field that declared it (``sun.sources[0]``)
=============================  =================================================

No ``inputs:exposure`` is authored (a reader applies ``2^exposure`` if one is).
"""

from __future__ import annotations

import numpy as np
from pxr import Gf, Sdf, Usd, UsdGeom, UsdLux

from ..errors import InputError
from ..reconstruction import DistantSource
from .names import SUN_NAME

__all__ = ["SUN_NAME", "ATTR_SHARE", "ATTR_ORIGIN", "sun_path", "author_suns", "read_suns"]

ATTR_SHARE = "envydepth:powerShare"
ATTR_ORIGIN = "envydepth:origin"


def sun_path(root: Sdf.Path, index: int) -> Sdf.Path:
    """``root/Sun`` for the first source, ``root/Sun<index>`` after it."""
    return root.AppendChild(SUN_NAME if index == 0 else f"{SUN_NAME}{index}")


def _orientation(direction) -> Gf.Quatf:
    d = np.asarray(direction, dtype=np.float64)
    d = d / np.linalg.norm(d)
    if d[2] < -1.0 + 1e-12:                      # toward -Z: half a turn about X
        return Gf.Quatf(0.0, 1.0, 0.0, 0.0)
    q = Gf.Rotation(Gf.Vec3d(0.0, 0.0, 1.0), Gf.Vec3d(*d)).GetQuat()
    return Gf.Quatf(q)


def author_suns(stage: Usd.Stage, root: Sdf.Path, suns) -> list[Sdf.Path]:
    """Author one DistantLight per source under ``root``; returns their paths."""
    paths = []
    for i, s in enumerate(suns):
        path = sun_path(root, i)
        light = UsdLux.DistantLight.Define(stage, path)
        UsdGeom.Xformable(light).AddOrientOp(UsdGeom.XformOp.PrecisionFloat).Set(
            _orientation(s.direction))
        e = np.maximum(np.asarray(s.irradiance, dtype=np.float64), 0.0)
        peak = float(e.max())
        light.CreateAngleAttr(float(s.angle))
        light.CreateNormalizeAttr(True)
        light.CreateIntensityAttr(peak)
        colour = e / peak if peak > 0 else np.ones(3)
        light.CreateColorAttr(Gf.Vec3f(*(float(c) for c in colour)))
        prim = light.GetPrim()
        prim.CreateAttribute(ATTR_SHARE, Sdf.ValueTypeNames.Float, custom=True).Set(
            float(s.power_share))
        prim.CreateAttribute(ATTR_ORIGIN, Sdf.ValueTypeNames.String, custom=True).Set(str(s.origin))
        paths.append(path)
    return paths


def _value(prim, name, default):
    attr = prim.GetAttribute(name)
    v = attr.Get() if attr and attr.HasAuthoredValue() else None
    return default if v is None else v


def _number(prim, name, default, where) -> float:
    v = _value(prim, name, default)
    try:
        x = np.asarray(v, dtype=np.float64)
    except (TypeError, ValueError):
        x = np.array(np.nan)
    if not np.all(np.isfinite(x)):
        raise InputError(f"{prim.GetPath()}.{name} is {v!r}; expected a finite number", where)
    return x


def read_suns(stage: Usd.Stage, root: Sdf.Path, where: str = "") -> list[DistantSource]:
    """The DistantLights ``Sun``, ``Sun1``, ... under ``root``, in order, as
    :class:`DistantSource` (``pixels`` and ``fill`` None). A value that is not
    a finite number is an :class:`InputError` naming the attribute and ``where``
    (the stage)."""
    out = []
    i = 0
    while True:
        prim = stage.GetPrimAtPath(sun_path(root, i))
        if not prim or not prim.IsA(UsdLux.DistantLight):
            return out
        m = UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(Usd.TimeCode.Default())
        z = m.TransformDir(Gf.Vec3d(0.0, 0.0, 1.0))
        d = np.array([z[0], z[1], z[2]], dtype=np.float64)
        if not (np.all(np.isfinite(d)) and np.linalg.norm(d) > 0):
            raise InputError(f"{prim.GetPath()} has no usable transform", where)
        d /= np.linalg.norm(d)
        intensity = _number(prim, "inputs:intensity", 1.0, where)
        exposure = _number(prim, "inputs:exposure", 0.0, where)
        colour = _number(prim, "inputs:color", (1.0, 1.0, 1.0), where)
        if colour.shape != (3,):
            raise InputError(f"{prim.GetPath()}.inputs:color is not a colour", where)
        out.append(DistantSource(direction=d, angle=float(_number(prim, "inputs:angle", 0.53, where)),
                                 irradiance=intensity * 2.0 ** exposure * colour,
                                 power_share=float(_number(prim, ATTR_SHARE, 0.0, where)),
                                 origin=str(_value(prim, ATTR_ORIGIN, "detected"))))
        i += 1
