"""Every value of an output stage is finite: the checks the writer makes.

The stage's bulk (the ``Proxy`` and ``VPLs`` arrays, the thousands of
cluster lights) is checked from the arrays it is authored from, as it is
authored (:class:`FiniteChecks`); everything else, a few hundred specs, by
a walk of the layer (:func:`non_finite_attributes`, which skips the
subtrees already checked). Walking the whole layer took a quarter of the
write. tests/test_stage_equality.py checks that both together find what a
walk of the whole layer finds.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from pxr import Gf, Sdf, Usd

__all__ = ["FiniteChecks", "non_finite_attributes", "is_finite", "prim_specs"]


def non_finite_attributes(stage_or_layer, skip=()) -> list[str]:
    """Paths of the attribute specs of a stage's root layer (or of a layer)
    whose default value holds a NaN or an infinity: every float scalar,
    vector, quaternion and array, in every variant, is checked.

    Parameters
    ----------
    stage_or_layer : Usd.Stage or Sdf.Layer
    skip : iterable of Sdf.Path, optional
        Prim or variant paths whose subtrees are not visited (the writer
        checks those from the arrays it authors them from).
    """
    layer = (stage_or_layer.GetRootLayer() if isinstance(stage_or_layer, Usd.Stage)
             else stage_or_layer)
    bad = [str(attr.path) for prim in prim_specs(layer, skip) for attr in prim.attributes
           if not is_finite(attr.default)]
    return sorted(bad)


def prim_specs(layer: Sdf.Layer, skip=()):
    """Every prim spec of ``layer``, depth first, variants' prim specs
    included; the subtrees at the prim or variant paths ``skip`` are left out."""
    skip = {Sdf.Path(p) for p in skip}
    stack = list(reversed(layer.rootPrims))
    while stack:
        prim = stack.pop()
        if prim.path in skip:
            continue
        yield prim
        below = list(prim.nameChildren)
        for vset in prim.variantSets:
            below += [variant.primSpec for variant in vset.variants.values()]
        stack += reversed(below)


def is_finite(value) -> bool:
    """False if a float value (scalar, vector, quaternion, array) holds a
    NaN or an infinity; True for every other value."""
    if value is None or isinstance(value, (str, bool, Sdf.AssetPath)):
        return True
    if isinstance(value, (Gf.Quatf, Gf.Quatd, Gf.Quath)):
        value = (value.GetReal(), *value.GetImaginary())
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError):
        return True
    return arr.dtype.kind not in "fc" or bool(np.isfinite(arr).all())


@dataclass
class FiniteChecks:
    """What the writer checked finite while authoring: the non-finite
    attribute paths found, and the subtrees whose values were so checked
    (every float attribute of the ``Proxy`` and ``VPLs`` prims goes through
    :meth:`attr`; the bulk lights are checked from their arrays,
    :func:`.lights.lights_layer`). A walk of the layer
    (:func:`non_finite_attributes`) covers the rest."""

    bad: list = field(default_factory=list)
    checked: list = field(default_factory=list)

    def attr(self, attr: Usd.Attribute, value) -> Usd.Attribute:
        """Record ``attr`` (just authored with ``value``) if it is not finite."""
        if not is_finite(value):
            self.bad.append(str(attr.GetPath()))
        return attr
