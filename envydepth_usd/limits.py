"""Ranges and limits of the annotation document (docs/formats/annotations.md,
"Ranges and limits"); :mod:`.annotations` validates against them and
re-exports them."""

__all__ = ["SELECTION_RANGES", "LENGTH_RANGE", "MAX_RADIUS_DEG", "SUN_ANGLE_RANGE",
           "MAX_DOCUMENT_BYTES", "MAX_LAYERS", "MAX_STROKES_PER_LAYER", "MAX_POINTS_PER_STROKE",
           "MAX_POINTS", "MAX_STROKE_SAMPLES", "MAX_STROKE_LENGTH", "MAX_NAME_LENGTH",
           "MAX_PATH_LENGTH"]

# Every valid document parses in well under a second and extracts without an
# overflow; anything outside is refused with a message naming the field.

#: Selection parameter -> (lowest, highest) accepted; ``epsilon`` must also
#: stay below its highest, 1. ``sigma_r`` divides squared differences of
#: log10 radiance: below 1e-6 no two pixels are alike, above 1e3 all are.
#: ``sigma_s`` is in squared radians of great-circle distance: its standard
#: deviation sqrt(sigma_s / 2) runs from 0.004 degrees to about pi radians
#: (the whole sphere). The propagated values lie in [0, 1], so a threshold
#: ``epsilon`` of 1 or more selects nothing, and below 1e-30 it is zero in
#: the float32 arithmetic of the engines.
SELECTION_RANGES = {"sigma_r": (1e-6, 1e3), "sigma_s": (1e-8, 20.0),
                    "iterations": (1, 100000), "epsilon": (1e-30, 1.0)}

#: (lowest, highest) magnitude of every length (``height``, ``distance``,
#: ``max_distance``), metres: a millimetre to 100 km. Beyond that a VPL's
#: intensity (radiance x squared distance) could leave float32.
LENGTH_RANGE = (1e-3, 1e5)

#: Largest brush radius, degrees (a hemisphere).
MAX_RADIUS_DEG = 90.0

#: (lowest, highest) ``angle`` of a source declared by direction, degrees: the
#: cap taken around it. Above 10 degrees a source is not compact (treated as
#: one direction it would err by up to 2 a / (3 pi), 1.9 %, see sun.py).
SUN_ANGLE_RANGE = (0.01, 10.0)

#: Largest annotation document read, bytes (16 MiB; the bundled ones are a
#: few kB, a dense hand-painted one a few hundred kB).
MAX_DOCUMENT_BYTES = 16 * 1024 * 1024
#: Most layers in a document.
MAX_LAYERS = 64
#: Most strokes in one layer.
MAX_STROKES_PER_LAYER = 1000
#: Most points in one stroke.
MAX_POINTS_PER_STROKE = 10000
#: Most points in the whole document.
MAX_POINTS = 200000
#: Most brush samples of all strokes together: a stroke is rasterised as one
#: spherical cap every quarter brush radius along its polyline (strokes.py),
#: so this bounds the rasterisation time (about 3 us a sample at 2048x1024)
#: whatever the points.
MAX_STROKE_SAMPLES = 1000000
#: Longest total polyline length of all strokes, radians of the (u, v)
#: bound of strokes.py (about 160 great circles): bounds the rows filled by
#: large brushes.
MAX_STROKE_LENGTH = 1000.0
#: Longest layer name and colour space name (characters).
MAX_NAME_LENGTH = 256
#: Longest probe path (characters).
MAX_PATH_LENGTH = 4096
