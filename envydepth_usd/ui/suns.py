"""The distant sources the panel marks on the probe; pure numpy, no Qt.

The probe view shows every source the detection rule finds in the probe
(:func:`~envydepth_usd.sun.detect_sources`, at the probe's full resolution,
once per probe) with what the document makes of it: a DistantLight, or kept
local because the document's ``sun.keep_local`` names it, an include stroke
of a local layer touches it, or ``sun.detect`` is false. These are the rules
of :func:`~envydepth_usd.sun.sources_for`, which the export runs (a
declared ``sun.sources`` entry over it makes it a DistantLight whatever the
rest says); the marks only say which applies, so the export and the marks
agree.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..colour import luminance
from ..latlong import direction_to_uv, great_circle_distance, pixel_directions, pixel_solid_angles
from ..sun import KEEP_LOCAL_DEG, cap_mask, detect_sources, direction_from_angles, take_sources

__all__ = ["SourceMark", "DetectedSource", "detect", "source_marks"]


@dataclass(frozen=True)
class DetectedSource:
    """A source the rule found: where, how large, how strong, and the
    luminance centroid of its pixels (what ``sun.keep_local`` is matched
    against)."""

    direction: tuple
    angle: float
    power_share: float
    centroid: tuple
    pixels: np.ndarray


@dataclass(frozen=True)
class SourceMark:
    """A detected source as the probe view shows it.

    Attributes
    ----------
    u, v : float
        Texture coordinates of its direction.
    angle : float
        Angular diameter, degrees.
    power_share : float
        Its share of the probe's luminance power.
    centroid : tuple
        The direction ``sun.keep_local`` names it by.
    distant : bool
        True when the export makes it a DistantLight.
    why : str
        What the document makes of it, in words.
    """

    u: float
    v: float
    angle: float
    power_share: float
    centroid: tuple
    distant: bool
    why: str


def detect(radiance, regions=None) -> list[DetectedSource]:
    """Every source the rule finds in ``radiance`` (largest first), measured;
    ``regions``: the rule's extents if already found
    (:func:`~envydepth_usd.sun.candidate_regions`)."""
    L = np.asarray(radiance, dtype=np.float64)
    h, w = L.shape[:2]
    y = luminance(L) * pixel_solid_angles(h, w)
    dirs = pixel_directions(h, w)
    out = []
    for s in detect_sources(L) if regions is None else take_sources(L, regions):
        c = y[s.pixels] @ dirs[s.pixels]
        out.append(DetectedSource(tuple(s.direction), float(s.angle), float(s.power_share),
                                  tuple(c / np.linalg.norm(c)), s.pixels))
    return out


def source_marks(annotations, detected) -> list[SourceMark]:
    """What ``annotations`` make of each ``detected`` source (see the module
    docstring); ``annotations`` None is a document without layers."""
    from ..strokes import rasterize_strokes
    sun = annotations.sun if annotations is not None else None
    keep = [direction_from_angles(a, e) for a, e in ((sun.keep_local or ()) if sun else ())]
    claims, declared = [], []
    if detected and sun is not None:
        h, w = detected[0].pixels.shape
        for i, so in enumerate(sun.sources or ()):
            m = (rasterize_strokes(so.strokes, h, w) > 0 if so.strokes else
                 cap_mask(h, w, direction_from_angles(so.azimuth, so.elevation), so.angle))
            declared.append((f"sun.sources[{i}]", m))
    for lay in annotations.layers if annotations is not None else ():
        inc = tuple(s for s in lay.strokes if s.mode == "include")
        if lay.primitive.is_local and inc and detected:
            h, w = detected[0].pixels.shape
            claims.append((lay.name, rasterize_strokes(inc, h, w) > 0))
    out = []
    for s in detected:
        u, v = direction_to_uv(np.asarray(s.direction))
        pinned = next((name for name, m in declared if (m & s.pixels).any()), None)
        if pinned:
            distant, why = True, f"a DistantLight, declared by {pinned}"
        elif sun is not None and sun.detect is False:
            distant, why = False, "detection is off (sun.detect = false)"
        elif any(np.degrees(great_circle_distance(np.asarray(s.centroid), k)) <= KEEP_LOCAL_DEG
                 for k in keep):
            distant, why = False, "kept local (sun.keep_local)"
        else:
            by = next((name for name, m in claims if (m & s.pixels).any()), None)
            distant = by is None
            why = (f"stays in layer {by!r}: an include stroke touches it" if by
                   else "a DistantLight")
        out.append(SourceMark(float(u), float(v), s.angle, s.power_share, s.centroid,
                              distant, why))
    return out
