"""EnvyDepth-USD: local lighting from one HDR lat-long probe.

The data flow is one way (see ARCHITECTURE.md)::

    probe -> strokes -> selection -> primitives -> VPLs -> USD stage

Each arrow is a small module of pure functions on numpy arrays and plain
dataclasses: :mod:`.probe` and :mod:`.colour` (reading and colour), :mod:`.latlong`
(the DomeLight lat-long geometry), :mod:`.annotations` (the format-1 document),
:mod:`.strokes` (strokes to seeds), :mod:`.selection` (edit propagation and the
partition), :mod:`.primitives` (ray/primitive intersection), :mod:`.vpl` (VPLs
and their radiometry), :mod:`.pipeline` (the whole extraction) and
:mod:`.usd` (the only place that imports ``pxr``).
"""

__version__ = "0.1.0"
