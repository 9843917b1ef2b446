"""Screen geometry of the lat-long view that knows the sphere.

The brush footprint is the spherical cap of the brush's angular radius: in
each row it is one interval of longitude (the same formula
:func:`~envydepth_usd.strokes.stroke_mask` fills), so on the lat-long image
it widens toward the poles and, once the cap holds a pole, spans every
longitude. Everything here works in texture coordinates (u, v), with u
*unwrapped* (not taken modulo 1) so a shape that crosses the seam stays in
one piece; the view draws it once per visible copy of the image.
"""

from __future__ import annotations

import numpy as np

from ..latlong import cap_half_width, v_to_latitude
from ..strokes import stroke_mask

__all__ = ["footprint_outline", "unwrap_u", "footprint_half_width", "footprint_block",
           "paint_footprints"]


def footprint_half_width(v_centre: float, radius_deg: float, v):
    """Half-width in u of the cap at rows ``v`` (NaN outside the cap, 0.5
    where it spans all longitudes)."""
    r = np.deg2rad(radius_deg)
    lat_c = v_to_latitude(v_centre)
    lat = v_to_latitude(v)
    half = cap_half_width(lat_c, lat, r)
    half = np.where(np.abs(lat - lat_c) > r + 1e-12, np.nan, half)
    return half / (2.0 * np.pi)


def footprint_outline(u: float, v: float, radius_deg: float, n: int = 48):
    """Closed outline of the brush cap centred at (u, v), as an ``(M, 2)``
    array of (u, v) with u unwrapped around ``u``.

    When the cap holds a pole it is drawn as a band from that pole's edge
    (v = 0 or 1) across all longitudes, ``u - 0.5 .. u + 0.5``.
    """
    r = np.deg2rad(radius_deg)
    lat_c = float(v_to_latitude(v))
    lat_top = min(lat_c + r, 0.5 * np.pi)
    lat_bot = max(lat_c - r, -0.5 * np.pi)
    vs = np.linspace((0.5 * np.pi - lat_top) / np.pi, (0.5 * np.pi - lat_bot) / np.pi, n)
    hw = np.nan_to_num(footprint_half_width(v, radius_deg, vs), nan=0.0)
    hw = np.minimum(hw, 0.5)
    left = np.column_stack([u - hw, vs])
    right = np.column_stack([u + hw, vs])[::-1]
    return np.vstack([left, right, left[:1]])


def unwrap_u(points) -> np.ndarray:
    """A polyline's (u, v) with u unwrapped: each step takes the short way
    across the seam, as :mod:`~envydepth_usd.strokes` rasterises it."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2).copy()
    if len(p) > 1:
        du = (np.diff(p[:, 0]) + 0.5) % 1.0 - 0.5
        p[1:, 0] = p[0, 0] + np.cumsum(du)
    return p


def footprint_block(stroke, height: int, width: int):
    """A stroke's pixels on a ``height x width`` lat-long (the rasteriser's
    own :func:`~envydepth_usd.strokes.stroke_mask`, so exactly the footprint
    it seeds), as ``(row0, col0, mask)``: the mask's bounding block."""
    m = stroke_mask(stroke, height, width)
    rows = np.flatnonzero(m.any(axis=1))
    if rows.size == 0:
        return 0, 0, np.zeros((0, 0), bool)
    r0, r1 = rows[0], rows[-1] + 1
    cols = np.flatnonzero(m[r0:r1].any(axis=0))
    c0, c1 = cols[0], cols[-1] + 1
    return int(r0), int(c0), m[r0:r1, c0:c1].copy()


def paint_footprints(rgba: np.ndarray, blocks) -> np.ndarray:
    """Paint footprint blocks into an ``(h, w, 4)`` uint8 image, in order.

    ``blocks``: ``((row0, col0, mask), (r, g, b), fill_alpha, edge_alpha,
    hatched)`` each; the fill covers the mask (every other diagonal band of
    3 pixels when hatched: an exclude stroke), the edge is the mask's
    ring just outside it (the pixels a 4-neighbour of it that it does not
    hold), drawn dark: the fill is exactly the stroke's pixels."""
    H, W = rgba.shape[:2]
    for (r0, c0, m), colour, fill_alpha, edge_alpha, hatched in blocks:
        if m.size == 0:
            continue
        hh, ww = m.shape
        fill = m
        if hatched:
            diag = (np.arange(r0, r0 + hh)[:, None] + np.arange(c0, c0 + ww)[None, :]) // 3
            fill = m & (diag % 2 == 0)
        rgba[r0:r0 + hh, c0:c0 + ww][fill] = (*colour, fill_alpha)
        p = np.pad(m, 2)
        grown = p[1:-1, 1:-1] | p[:-2, 1:-1] | p[2:, 1:-1] | p[1:-1, :-2] | p[1:-1, 2:]
        ring = grown & ~p[1:-1, 1:-1]               # the block plus one pixel around it
        a, b = max(r0 - 1, 0), min(r0 + hh + 1, H)
        c, d = max(c0 - 1, 0), min(c0 + ww + 1, W)
        ring = ring[a - (r0 - 1):b - (r0 - 1), c - (c0 - 1):d - (c0 - 1)]
        rgba[a:b, c:d][ring] = (0, 0, 0, edge_alpha)
    return rgba
