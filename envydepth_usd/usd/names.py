"""The output stage's names: prim paths, customLayerData keys, schema
attribute names, variant sets and variants (docs/formats/output-stage.md).

Defined here once, for the writer (:mod:`.author`, :mod:`.lights`,
:mod:`.emissive`, :mod:`.sun`) and the readers (:mod:`.read`,
:mod:`.read_emissive`): a module of names alone, so that ``envydepth info``
imports none of the writer (the light-budget reduction, the texture and
atomic writes, the geometry). The writer's schema attributes with their
types (``author.SCHEMA_ATTRIBUTES``) are kept equal to
:data:`SCHEMA_ATTRIBUTE_NAMES` by ``tests/test_startup.py``.
"""

from __future__ import annotations

from pxr import Sdf

__all__ = ["FORMAT_VERSION", "READ_FORMATS", "ROOT_PATH", "DISTANT_PATH", "LAYERS_PATH",
           "KEY_FORMAT", "KEY_ANNOTATIONS", "KEY_COLORSPACE", "SCHEMA_ATTRIBUTE_NAMES",
           "VARIANT_SET", "VARIANTS", "REPRESENTATION_SET", "MESH_NAME", "LATTICE_ATTRIBUTE",
           "SUN_NAME", "tf_message"]

#: Output stage format number (customLayerData ``envydepth:format``).
FORMAT_VERSION = 2
#: Formats the reader reads (a format-1 stage is a format-2 stage without a sun).
READ_FORMATS = (1, 2)

ROOT_PATH = Sdf.Path("/EnvyDepth")
DISTANT_PATH = ROOT_PATH.AppendChild("Distant")
LAYERS_PATH = ROOT_PATH.AppendChild("Layers")
#: The first sun's DistantLight, ``ROOT_PATH/Sun`` (then ``Sun1``, ...).
SUN_NAME = "Sun"

#: customLayerData keys.
KEY_FORMAT = "envydepth:format"
KEY_ANNOTATIONS = "envydepth:annotations"
KEY_COLORSPACE = "envydepth:workingColorspace"

#: The EnvyDepthLayerAPI attributes, in the writer's order.
SCHEMA_ATTRIBUTE_NAMES = (
    "envydepth:primitive", "envydepth:layerName", "envydepth:height", "envydepth:distance",
    "envydepth:reference", "envydepth:maxDistance", "envydepth:normal",
    "envydepth:footAzimuths", "envydepth:footDistances", "envydepth:pixelCount",
    "envydepth:vplCount", "envydepth:missedCount")

#: The variant set of each layer's ``Lights`` prim and its variants, in order.
VARIANT_SET = "lightRepresentation"
VARIANTS = ("disks", "spheres", "instanced", "none")

#: The variant set on ``/EnvyDepth``; a layer's emissive mesh and its
#: ``uniform int`` lattice attribute (pixels per cell side).
REPRESENTATION_SET = "representation"
MESH_NAME = "Emissive"
LATTICE_ATTRIBUTE = "envydepth:lattice"


def tf_message(e: Exception) -> str:
    """The first quoted message of a Tf error, without the C++ location."""
    text = str(e).strip()
    for line in text.splitlines():
        if ": '" in line:
            return line.split(": '", 1)[1].rstrip("'")
    return text.splitlines()[0] if text else type(e).__name__
