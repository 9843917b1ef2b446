"""The ``lightRepresentation`` variants of a layer as usda text.

:mod:`.lights` decides what the lights are; this module writes them as usda
text, property for property and value for value what
:func:`.lights.light_spec` and the instancer authoring of the per-attribute
writer make (tests/test_stage_equality.py compares them spec by spec).
Thousands of prim specs and tens of thousands of attribute specs cost a
Python call each through the Sdf API (seconds at the default budget); as
text they are written by a few string joins and created by one parse.

Numbers are Python's shortest round-trip ``repr`` of the value held (a
float32 widened to float64 is exact), and USD's parser reads each back as
a double and narrows it to the attribute's type: the same bits as the
Sdf API would store.

That ``repr`` is most of the text's cost, so each distinct number is
formatted once (:func:`_reprs`: the lights of a plane share their
orientation, often their colour and radius) and each variant's blocks are
filled by one ``%`` of a repeated template.
"""

from __future__ import annotations

import os
import tempfile

import numpy as np
from pxr import Sdf

__all__ = ["light_values", "lights_prim_text", "parse_usda", "non_finite_lights"]


def light_values(L: np.ndarray, r: np.ndarray, q: np.ndarray | None = None,
                 pos: np.ndarray | None = None) -> dict:
    """The authored values of each light (float32 where the attribute is).

    Parameters
    ----------
    L : (N, 3) array
        Emitted radiance; ``inputs:intensity`` is its largest channel and
        ``inputs:color`` the radiance over it (white when it is not > 0).
    r : (N,) array
        Radius (m).
    q : (N, 4) array, optional
        Orientation ``(i, j, k, real)``; with ``pos`` (N, 3), the translate.
    """
    L = np.asarray(L, dtype=np.float64).reshape(-1, 3)
    top = L.max(axis=1) if len(L) else np.zeros(0)
    lit = top > 0
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        colour = np.where(lit[:, None], L / np.where(lit, top, 1.0)[:, None], 1.0)
        values = {"inputs:intensity": top.astype(np.float32),
                  "inputs:color": colour.astype(np.float32),
                  "inputs:radius": np.asarray(r, dtype=np.float64).astype(np.float32)}
    if pos is not None:
        values["xformOp:translate"] = np.asarray(pos, dtype=np.float64).reshape(-1, 3)
        values["xformOp:orient"] = np.asarray(q, dtype=np.float64).reshape(-1, 4).astype(np.float32)
    return values


_HEAD = {"DiskLight": 'def DiskLight "%s"\n{\n',
         "SphereLight": 'def SphereLight "%s" (\nprepend apiSchemas = ["ShapingAPI"]\n)\n{\n'}
_BODY = ("float inputs:intensity = %s\ncolor3f inputs:color = (%s, %s, %s)\n"
         "float inputs:radius = %s\nbool inputs:normalize = 0\n")
_SHAPING = ("float inputs:shaping:cone:angle = 90\nfloat inputs:shaping:cone:softness = 0\n"
            "float inputs:shaping:focus = 1\n")
_EXTENT = {"DiskLight": "float3[] extent = [(%s, %s, 0), (%s, %s, 0)]\n",
           "SphereLight": "float3[] extent = [(%s, %s, %s), (%s, %s, %s)]\n"}
_XFORM = ("double3 xformOp:translate = (%s, %s, %s)\nquatf xformOp:orient = (%s, %s, %s, %s)\n"
          'uniform token[] xformOpOrder = ["xformOp:translate", "xformOp:orient"]\n')


def _reprs(a) -> np.ndarray:
    """``repr`` of each element of ``a`` (widened to float64: a float32's
    repr is its exact value), as an object array of ``a``'s shape.

    Python's shortest round-trip repr is most of the text's cost, and the
    lights share many numbers (a plane's orientation, a colour, a capped
    radius), so each distinct value is formatted once (distinct bits:
    ``-0.0`` and ``0.0`` keep their own text)."""
    a = np.ascontiguousarray(a, dtype=np.float64)
    bits, inverse = np.unique(a.view(np.int64).ravel(), return_inverse=True)
    text = np.array(list(map(repr, bits.view(np.float64).tolist())) or [""], dtype=object)
    return text[inverse.ravel()].reshape(a.shape)


def _formatted(values: dict) -> dict:
    """The lights' numbers as text, once (the variants share them): object
    arrays of one column per number."""
    colour = _reprs(values["inputs:color"]).reshape(-1, 3)
    radius = values["inputs:radius"]
    out = {"intensity": _reprs(values["inputs:intensity"]), "colour": list(colour.T),
           "r": _reprs(radius), "m": _reprs(-radius.astype(np.float64))}
    if "xformOp:translate" in values:
        p = _reprs(values["xformOp:translate"]).reshape(-1, 3)
        q = _reprs(values["xformOp:orient"]).reshape(-1, 4)
        out["xform"] = [p[:, 0], p[:, 1], p[:, 2], q[:, 3], q[:, 0], q[:, 1], q[:, 2]]
    return out


def _lights(kind: str, names: list[str], formatted: dict) -> str:
    """One ``def <kind>`` block per light, all by one ``%``: the block's
    template repeated, filled from the lights' texts in one flat tuple."""
    if not names:
        return ""
    f = formatted
    r, m = f["r"], f["m"]
    ext = [m, m, r, r] if kind == "DiskLight" else [m, m, m, r, r, r]
    columns = [np.array(names, dtype=object), f["intensity"], *f["colour"], r, *ext]
    columns += f.get("xform", [])
    template = (_HEAD[kind] + _BODY + (_SHAPING if kind == "SphereLight" else "")
                + _EXTENT[kind] + (_XFORM if "xform" in f else "") + "}\n")
    return (template * len(names)) % tuple(np.stack(columns, axis=1).ravel().tolist())


def _vectors(a: np.ndarray) -> str:
    """``(x, y, z), ...``: each row's numbers as their ``repr``."""
    if len(a) == 0:
        return ""
    text = _reprs(np.asarray(a).reshape(len(a), -1))
    row = "(" + ", ".join(["%s"] * text.shape[1]) + ")"
    return ", ".join([row] * len(text)) % tuple(text.ravel().tolist())


def _instancer(final: Sdf.Path, pos, q, pal, radius: float) -> list[str]:
    """The ``instanced`` variant's PointInstancer with its prototypes; the
    prototype targets are the final paths (variant selections stripped)."""
    protos = [f"Light_{p:03d}" for p in range(len(pal.colours))]
    out = ['def PointInstancer "Instancer"\n{\n']
    if protos:
        base = final.AppendChild("Instancer").AppendChild("Prototypes")
        targets = ", ".join(f"<{base.AppendChild(p)}>" for p in protos)
        out.append(f"append rel prototypes = [{targets}]\n")
    else:
        out.append("rel prototypes\n")
    labels = ", ".join(map(str, np.asarray(pal.labels).astype(np.int32).tolist()))
    out.append(f"int[] protoIndices = [{labels}]\n")
    out.append(f"point3f[] positions = [{_vectors(np.asarray(pos, dtype=np.float32))}]\n")
    quat = np.asarray(q, dtype=np.float16).reshape(-1, 4)[:, [3, 0, 1, 2]]
    out.append(f"quath[] orientations = [{_vectors(quat)}]\n")
    scales = np.repeat(np.asarray(pal.scales)[:, None], 3, axis=1).astype(np.float32)
    out.append(f"float3[] scales = [{_vectors(scales)}]\n")
    if len(pos):
        lo = np.asarray(pos).min(axis=0) - radius
        hi = np.asarray(pos).max(axis=0) + radius
        out.append(f"float3[] extent = [{_vectors(np.array([lo, hi], dtype=np.float32))}]\n")
    out.append('def Scope "Prototypes"\n{\n')
    radiance = [pal.radiance[p] * colour for p, colour in enumerate(pal.colours)]
    out.append(_lights("SphereLight", protos, _formatted(
        light_values(np.array(radiance).reshape(-1, 3), np.full(len(protos), radius)))))
    out.append("}\n}\n")
    return out


def lights_prim_text(name: str, final: Sdf.Path, variant_set: str, default: str,
                     values: dict, instancer) -> str:
    """usda text of one ``Lights`` prim, named ``name`` (a root prim, to be
    moved to ``final``): the variant set with ``disks``, ``spheres``,
    ``instanced`` (``instancer = (pos, q, palette, radius)``) and ``none``."""
    names = [f"Light_{j:05d}" for j in range(len(values["inputs:radius"]))]
    formatted = _formatted(values)
    out = [f'def Xform "{name}" (\nvariants = {{\nstring {variant_set} = "{default}"\n}}\n'
           f'prepend variantSets = "{variant_set}"\n)\n{{\nvariantSet "{variant_set}" = {{\n']
    for variant, kind in (("disks", "DiskLight"), ("spheres", "SphereLight")):
        out.append(f'"{variant}" {{\n')
        out.append(_lights(kind, names, formatted))
        out.append("}\n")
    out.append('"instanced" {\n')
    out += _instancer(final, *instancer)
    out.append('}\n"none" {\n}\n}\n}\n')
    return "".join(out)


def parse_usda(text: str) -> Sdf.Layer:
    """An anonymous layer holding the specs of usda ``text``.

    Read from a temporary file: ``Sdf.Layer.ImportFromString`` records a
    change for every spec it creates and took 2.5 times as long; it is the
    fallback where no temporary file can be written."""
    try:
        fd, name = tempfile.mkstemp(suffix=".usda", prefix="envydepth-")
    except OSError:
        layer = Sdf.Layer.CreateAnonymous(".usda")
        layer.ImportFromString(text)
        return layer
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        layer = Sdf.Layer.OpenAsAnonymous(name)
    finally:
        os.unlink(name)
    if layer is None:
        raise RuntimeError("USD could not read back the lights it wrote")
    return layer


def non_finite_lights(base: Sdf.Path, values: dict) -> list[str]:
    """Paths of the attributes of the lights ``base/Light_<j>`` that
    ``values`` would make non-finite (the extent follows the radius)."""
    bad = []
    for name, v in values.items():
        finite = np.isfinite(v).reshape(len(v), -1).all(axis=1) if len(v) else []
        for j in np.flatnonzero(np.logical_not(finite)):
            prim = base.AppendChild(f"Light_{j:05d}")
            bad.append(str(prim.AppendProperty(name)))
            if name == "inputs:radius":
                bad.append(str(prim.AppendProperty("extent")))
    return bad
