"""Strokes to seeds: rasterise painted polylines on the sphere.

A stroke is a polyline in lat-long texture coordinates with a brush radius
given as a great-circle angle, so it covers the same part of the world at any
resolution and widens in the image toward the poles, as a brush on a sphere
should. Between two points the polyline runs straight in (u, v), taking the
short way across the u seam (from u = 0.98 to u = 0.02 is a step of 0.04, not
0.96): the segment the artist saw on screen.

Seeds follow the paper's eq. 6: +1 on include pixels (the set I), -1 on
exclude pixels (the set O), 0 elsewhere. Where an include and an exclude
stroke overlap, exclude wins: an exclude stroke is the artist saying "never
this".
"""

from __future__ import annotations

import numba
import numpy as np

from .annotations import Stroke
from .latlong import cap_half_width, row_latitudes, uv_to_pixel, v_to_latitude

__all__ = ["sample_polyline", "stroke_mask", "fill_row_intervals", "rasterize_strokes"]


def sample_polyline(points, radius: float) -> np.ndarray:
    """(u, v) samples along a polyline, no two further apart than a quarter
    of the brush radius (in angle), with u unwrapped across the seam."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    out = [pts[:1]]
    for a, b in zip(pts[:-1], pts[1:]):
        du = (b[0] - a[0] + 0.5) % 1.0 - 0.5          # short way across the seam
        dv = b[1] - a[1]
        # Angular length bound: longitude step shrinks with cos(latitude), but
        # bounding by the full 2*pi*du keeps the spacing safe everywhere.
        length = np.hypot(2 * np.pi * du, np.pi * dv)
        n = max(1, int(np.ceil(length / max(radius * 0.25, 1e-4))))
        t = np.arange(1, n + 1)[:, None] / n
        out.append(np.column_stack([a[0] + du * t[:, 0], a[1] + dv * t[:, 0]]))
    s = np.concatenate(out)
    s[:, 0] = np.mod(s[:, 0], 1.0)
    return s


def stroke_mask(stroke: Stroke, height: int, width: int, out=None) -> np.ndarray:
    """Pixels whose centre lies within the stroke's angular radius of its
    polyline, as an ``(H, W)`` bool array.

    Each sample of the polyline covers a spherical cap; in every row the
    cap is one interval of longitude, ``|lon - lon_s| <= acos((cos r -
    sin lat sin lat_s) / (cos lat cos lat_s))``, so the mask is filled
    interval by interval (a compiled loop, :func:`fill_row_intervals`)
    rather than by testing every pixel against every sample. A brush
    smaller than a pixel still marks the pixel under each sample, so a
    stroke never vanishes at low resolution.

    Parameters
    ----------
    out : (H, W) bool ndarray, optional
        Mark the stroke's pixels in this array (those already set stay
        set) and return it, instead of a new one: a layer's strokes are
        painted into one mask without a full-size array per stroke.
    """
    radius = float(np.deg2rad(stroke.radius_deg))
    samples = sample_polyline(stroke.points, radius)
    lat_s = v_to_latitude(samples[:, 1])
    u_s = samples[:, 0]
    row_lat = row_latitudes(height)
    # (sample, row) pairs whose rows the cap reaches: each sample's band of
    # rows, a row wider on each side, then the exact test
    first = np.floor((0.5 * np.pi - lat_s - radius) * height / np.pi - 0.5).astype(np.int64) - 1
    last = np.ceil((0.5 * np.pi - lat_s + radius) * height / np.pi - 0.5).astype(np.int64) + 1
    first = np.clip(first, 0, height - 1)
    last = np.clip(last, 0, height - 1)
    count = last - first + 1
    si = np.repeat(np.arange(samples.shape[0]), count)
    ri = first[si] + (np.arange(si.size) - np.repeat(np.cumsum(count) - count, count))
    near = np.abs(row_lat[ri] - lat_s[si]) <= radius
    si, ri = si[near], ri[near]
    half = cap_half_width(lat_s[si], row_lat[ri], radius)
    whole = half >= np.pi
    # columns whose centre u = (c + 0.5) / W lies in [u_s - du, u_s + du]
    du = half / (2.0 * np.pi)
    c_lo = np.ceil((u_s[si] - du) * width - 0.5).astype(np.int64)
    c_hi = np.floor((u_s[si] + du) * width - 0.5).astype(np.int64)
    whole |= (c_hi - c_lo + 1) >= width
    keep = ~whole & (c_hi >= c_lo)
    r, lo, hi = ri[keep], c_lo[keep], c_hi[keep]
    # intervals [start, end) per row; one that wraps across the seam is two
    lo_m, hi_m = np.mod(lo, width), np.mod(hi, width)
    wrap = lo_m > hi_m
    w_rows = ri[whole]
    rows = np.concatenate([w_rows, r, r[wrap]])
    starts = np.concatenate([np.zeros_like(w_rows), lo_m, np.zeros(wrap.sum(), np.int64)])
    ends = np.concatenate([np.full_like(w_rows, width), np.where(wrap, width, hi_m + 1),
                           hi_m[wrap] + 1])
    mask = np.zeros((height, width), dtype=bool) if out is None else out
    fill_row_intervals(mask, rows, starts, ends)
    r, c = uv_to_pixel(samples[:, 0], samples[:, 1], height, width)
    mask[r, c] = True
    return mask


@numba.njit(cache=True, nogil=True)
def fill_row_intervals(mask, rows, starts, ends):
    """``mask[rows[i], starts[i]:ends[i]] = True`` for every ``i`` (a
    stroke's caps, :func:`stroke_mask`): a compiled loop, since numpy's
    difference array over every row the stroke reaches, and a full-size mask
    per stroke, were half of rasterising six layers at 1600x800."""
    for i in range(rows.size):
        r = rows[i]
        for c in range(starts[i], ends[i]):
            mask[r, c] = True


def rasterize_strokes(strokes, height: int, width: int) -> np.ndarray:
    """Seeds of one selection (paper, eq. 6): ``(H, W)`` float32 with +1 on
    include pixels, -1 on exclude pixels (exclude wins), 0 elsewhere."""
    inc = np.zeros((height, width), dtype=bool)
    exc = np.zeros((height, width), dtype=bool)
    for s in strokes:
        stroke_mask(s, height, width, out=inc if s.mode == "include" else exc)
    seeds = np.zeros((height, width), dtype=np.float32)
    seeds[inc] = 1.0
    seeds[exc] = -1.0
    return seeds
