"""The emissive representation: occluding proxies textured with the probe.

Each local layer's primitive becomes a mesh over the pixels it covers, its
surface emitting the probe's own radiance (a texture in lat-long
coordinates), and the dome keeps the distant pixels with a background filled
in where local layers took pixels (docs/formats/output-stage.md,
"Representations"). Seen from the probe centre every direction meets either
a surface or the dome, each with the probe's radiance: exact for every
normal without energy compensation; away from the centre, occlusion and
parallax are the geometry's.

Pure functions on numpy arrays and the dataclasses of :mod:`.representation`;
no USD here (``usd/emissive.py`` authors it, ``usd/read.py`` reads it back).

=====================  ====================================================
module                 contents
=====================  ====================================================
``representation``     :class:`EmissiveSurface`, :class:`EmissiveRepresentation`,
                       :func:`emissive_representation` (the composition)
``mesh``               the mesh on a layer's primitive over its pixel lattice
``weld``               the layers' meshes made to share the corners where they
                       meet (no crack between them off-centre)
``texture``            the layer's radiance texture, dilated so filtering
                       never bleeds black or another layer into it
``fill``               the dome's invented background behind local layers
=====================  ====================================================
"""

from .representation import EmissiveRepresentation, EmissiveSurface, emissive_representation

__all__ = ["EmissiveSurface", "EmissiveRepresentation", "emissive_representation"]
