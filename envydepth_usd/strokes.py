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

import numpy as np

from .annotations import Stroke
from .latlong import pixel_directions, uv_to_direction, uv_to_pixel

__all__ = ["stroke_mask", "rasterize_strokes", "layer_seeds"]


def _sample_polyline(points, radius: float) -> np.ndarray:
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


def stroke_mask(stroke: Stroke, height: int, width: int,
                directions: np.ndarray | None = None) -> np.ndarray:
    """Pixels whose centre lies within the stroke's angular radius of its
    polyline, as an ``(H, W)`` bool array.

    A brush smaller than a pixel still marks the pixel under each sample, so a
    stroke never vanishes at low resolution.
    """
    if directions is None:
        directions = pixel_directions(height, width)
    radius = np.deg2rad(stroke.radius_deg)
    samples = _sample_polyline(stroke.points, radius)
    sdir = uv_to_direction(samples[:, 0], samples[:, 1])
    mask = np.zeros((height, width), dtype=bool)
    cos_r = np.cos(radius)
    # Only the rows within the radius of a sample can be hit.
    lat = 0.5 * np.pi - np.pi * samples[:, 1]
    row_lat = 0.5 * np.pi - np.pi * (np.arange(height) + 0.5) / height
    chunk = max(1, 4096 * 64 // max(width, 1))
    for start in range(0, len(samples), chunk):
        sl = slice(start, start + chunk)
        lo = np.min(lat[sl]) - radius
        hi = np.max(lat[sl]) + radius
        rows = np.nonzero((row_lat >= lo - np.pi / height) & (row_lat <= hi + np.pi / height))[0]
        if rows.size == 0:
            continue
        band = directions[rows[0]:rows[-1] + 1]                      # (h, W, 3)
        dots = np.tensordot(band, sdir[sl].T, axes=([2], [0]))       # (h, W, s)
        mask[rows[0]:rows[-1] + 1] |= (dots >= cos_r).any(axis=2)
    r, c = uv_to_pixel(samples[:, 0], samples[:, 1], height, width)
    mask[r, c] = True
    return mask


def rasterize_strokes(strokes, height: int, width: int) -> np.ndarray:
    """Seeds of one selection (paper, eq. 6): ``(H, W)`` float32 with +1 on
    include pixels, -1 on exclude pixels (exclude wins), 0 elsewhere."""
    directions = pixel_directions(height, width)
    inc = np.zeros((height, width), dtype=bool)
    exc = np.zeros((height, width), dtype=bool)
    for s in strokes:
        m = stroke_mask(s, height, width, directions)
        if s.mode == "include":
            inc |= m
        else:
            exc |= m
    seeds = np.zeros((height, width), dtype=np.float32)
    seeds[inc] = 1.0
    seeds[exc] = -1.0
    return seeds


def layer_seeds(layers, height: int, width: int) -> np.ndarray:
    """Seeds of every layer, ``(K, H, W)`` float32."""
    out = np.zeros((len(layers), height, width), dtype=np.float32)
    for k, lay in enumerate(layers):
        if lay.strokes:
            out[k] = rasterize_strokes(lay.strokes, height, width)
    return out
