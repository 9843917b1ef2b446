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

__all__ = ["footprint_outline", "unwrap_u", "footprint_half_width"]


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
