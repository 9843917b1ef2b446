"""Regions to strokes: what a proposal paints, as ordinary strokes.

A region of the reduced probe becomes horizontal strokes of one brush radius,
one every 1.5 radii of latitude (so their caps overlap), each over a run of
the region's pixels in that row: only pixels at least ``margin + radius``
from the region's edge are painted, so every cap stays ``margin`` inside it
and the selection engine decides the last few degrees at full resolution.
"""

from __future__ import annotations

import numpy as np

from .regions import distance_to_outside

__all__ = ["row_runs", "region_strokes", "stroke", "latitude_ring", "HORIZON_RING_DEG"]

#: Longest step in u between two points of a proposed stroke (a segment
#: runs straight in (u, v) the short way round, so it must stay under 0.5).
MAX_DU = 0.125


#: Latitudes (degrees, on the side of the horizon a layer cannot reach) of
#: the rings of exclude strokes that keep a floor below the horizon and a
#: ceiling or the sky above it; a brush of 2 degrees covers 1 to 11 degrees
#: (and a ring of 1 degree at 1 degree the first one).
HORIZON_RING_DEG = (3.0, 6.0, 9.0)


def stroke(mode: str, radius_deg: float, points) -> dict:
    """A stroke as the annotation document writes it."""
    return {"mode": mode, "radius_deg": round(float(radius_deg), 3),
            "points": [[round(float(u), 5), round(float(v), 5)] for u, v in points]}


def row_runs(row) -> list[tuple[int, int]]:
    """Runs ``(start, length)`` of True in a row that wraps (a run may cross
    the seam: its start is then near the end of the row)."""
    row = np.asarray(row, dtype=bool)
    w = row.size
    if row.all():
        return [(0, w)]
    if not row.any():
        return []
    # rotate so that column 0 is False: no run crosses the new seam
    shift = int(np.argmin(row))
    r = np.roll(row, -shift).astype(np.int8)
    d = np.diff(np.concatenate([[0], r, [0]]))
    starts = np.nonzero(d == 1)[0]
    ends = np.nonzero(d == -1)[0]
    return [(int((s + shift) % w), int(e - s)) for s, e in zip(starts, ends)]


def _run_points(start, length, w, v):
    """Points along a run of pixel centres (u wraps), no step over MAX_DU."""
    u0 = (start + 0.5) / w
    span = (length - 1) / w
    n = max(1, int(np.ceil(span / MAX_DU)))
    return [((u0 + span * i / n) % 1.0, v) for i in range(n + 1)] if length > 1 else [(u0, v)]


def region_strokes(region, mode: str, radius_deg: float, margin_deg: float,
                   within=None) -> list[dict]:
    """Strokes that paint a region of the reduced probe.

    Parameters
    ----------
    region : (h, w) bool ndarray
        The region (its edge is where the strokes keep away from).
    mode : {'include', 'exclude'}
    radius_deg, margin_deg : float
        The brush radius; how far inside the region's edge every cap stays.
    within : (h, w) bool ndarray, optional
        Paint only these pixels of the region.

    Returns
    -------
    list of dict
        Strokes in the document's form. A region too thin for the brush
        gets one cap, as large as fits, at its deepest pixel.
    """
    region = np.asarray(region, dtype=bool)
    h, w = region.shape
    depth = distance_to_outside(region)
    ok = depth >= margin_deg + radius_deg
    if within is not None:
        ok &= within
    step = 1.5 * radius_deg
    targets = np.arange(-90.0 + 0.5 * radius_deg, 90.0, step)
    rows = np.unique(np.clip(np.round((90.0 - targets) / 180.0 * h - 0.5), 0, h - 1).astype(int))
    out = []
    for r in rows:
        v = (r + 0.5) / h
        for start, length in row_runs(ok[r]):
            out.append(stroke(mode, radius_deg, _run_points(start, length, w, v)))
    if not out:
        cand = depth if within is None else np.where(within, depth, 0.0)
        if cand.max() > 0:
            r, c = np.unravel_index(int(np.argmax(cand)), cand.shape)
            rad = max(0.5 * float(cand[r, c]), 0.1)
            out.append(stroke(mode, rad, [((c + 0.5) / w, (r + 0.5) / h)]))
    return out


def latitude_ring(mode: str, radius_deg: float, latitude_deg: float) -> dict:
    """One stroke all the way round at a latitude."""
    v = 0.5 - latitude_deg / 180.0
    n = int(np.ceil(1.0 / MAX_DU))
    return stroke(mode, radius_deg, [(i / n % 1.0, v) for i in range(n + 1)])
