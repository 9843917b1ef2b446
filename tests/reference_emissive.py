"""The emissive representation's texture dilation and mesh cells as they
were first written, frozen as the reference of
:func:`envydepth_usd.emissive.texture.layer_texture` and
:func:`envydepth_usd.emissive.mesh.layer_cells`.

The texture's rings come from scipy's exact Euclidean feature transform of
the whole probe padded across the seam and the poles (mask and radiance);
the cells from two cumulative sums of the whole probe's VPL mask, and an
extrusion's corners from its primitive met at every column of the lattice's
rows. The product finds the same rings and cells by compiled loops over
the layer's neighbourhood and its cells (tests/test_emissive_texture.py and
tests/test_emissive_mesh.py compare the two; benchmarks/bench_representation.py
times them). Do not edit this copy to follow the product: it is the
yardstick.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from envydepth_usd.emissive.mesh import (LayerCells, extrusion_outline, lattice_directions,
                                         lattice_edges)
from envydepth_usd.latlong import column_longitudes, uv_to_direction
from envydepth_usd.primitives import MIN_COSINE

__all__ = ["reference_layer_texture", "reference_corner_points", "reference_layer_cells"]


def _wrap_pad(image: np.ndarray, k: int) -> np.ndarray:
    """``image`` (H, W, ...) padded by ``k`` pixels on every side with its
    lat-long neighbours: columns wrap across the u seam; the rows beyond a
    pole are the rows below (above) it, half way round and in reverse order."""
    h, w = image.shape[:2]
    if k == 0:
        return image.copy()
    k = min(k, h)
    top = np.roll(image[:k][::-1], w // 2, axis=1)
    bottom = np.roll(image[h - k:][::-1], w // 2, axis=1)
    tall = np.concatenate([top, image, bottom], axis=0)
    kw = min(k, w)
    return np.concatenate([tall[:, w - kw:], tall, tall[:, :kw]], axis=1)


def reference_layer_texture(radiance: np.ndarray, pixels: np.ndarray, dilation: int = 4) -> np.ndarray:
    """The layer's texture, dilated through scipy's exact feature transform
    of the whole padded probe.

    Parameters
    ----------
    radiance : (H, W, 3) ndarray
        The probe's radiance.
    pixels : (H, W) bool ndarray
        The pixels the layer's mesh covers.
    dilation : int
        Rings of pixels beyond ``pixels`` that repeat the nearest one.

    Returns
    -------
    (H, W, 3) float32 ndarray
    """
    L = np.asarray(radiance, dtype=np.float32)
    m = np.asarray(pixels, dtype=bool)
    h, w = m.shape
    out = np.zeros((h, w, 3), dtype=np.float32)
    out[m] = L[m]
    if dilation <= 0 or not m.any():
        return out
    k = int(dilation)
    pm = _wrap_pad(m, k)
    pl = _wrap_pad(out, k)
    dist, (ir, ic) = ndimage.distance_transform_edt(~pm, return_indices=True)
    ring = (dist > 0) & (dist <= k)
    grown = pl.copy()
    grown[ring] = pl[ir[ring], ic[ring]]
    kh, kw = min(k, h), min(k, w)
    return grown[kh:kh + h, kw:kw + w]


def _corner_directions(height, width, rows, cols):
    """Unit directions of the lattice corners ``(rows, cols)`` (``(R, C, 3)``),
    exact at the poles."""
    u = cols[None, :] / width
    v = rows[:, None] / height
    d = uv_to_direction(u, v)
    d[rows == 0] = (0.0, 1.0, 0.0)
    d[rows == height] = (0.0, -1.0, 0.0)
    return d


def _horizontal_plane(d, height, max_distance):
    dy = d[..., 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = height / dy
    ok = (np.sign(dy) == np.sign(height)) & (np.abs(dy) >= MIN_COSINE)
    return np.where(ok, t, np.nan)


def _vertical_plane(d, axis, distance):
    dm = d @ np.asarray(axis, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = distance / dm
    return np.where(dm >= MIN_COSINE, t, np.nan)


def _extrusion(d, rho_centres, width):
    """Rays through corners (``(R, W + 1, 3)``) against the polygon through
    the column centres' foot points: corner column ``b`` lies between
    columns ``b - 1`` and ``b`` (cyclically)."""
    phi = column_longitudes(width)
    px, pz = rho_centres * np.sin(phi), rho_centres * np.cos(phi)
    b = np.arange(width + 1)
    lo, hi = (b - 1) % width, b % width
    ex, ez = px[hi] - px[lo], pz[hi] - pz[lo]
    phib = np.pi - 2.0 * np.pi * b / width
    ax, az = np.sin(phib), np.cos(phib)
    denom = ax * ez - az * ex
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (px[lo] * ez - pz[lo] * ex) / denom
    s = np.where((np.abs(denom) > 1e-12) & (s > 0), s, np.nan)
    # the segment's normal, for the grazing test
    ln = np.hypot(ex, ez)
    with np.errstate(divide="ignore", invalid="ignore"):
        nx, nz = ez / ln, -ex / ln
    dxz = np.hypot(d[..., 0], d[..., 2])
    cos = np.abs(d[..., 0] * nx[None, :] + d[..., 2] * nz[None, :])
    with np.errstate(divide="ignore", invalid="ignore"):
        t = s[None, :] / dxz
    ok = np.isfinite(t) & (dxz > 1e-9) & ~(cos < MIN_COSINE)
    return np.where(ok, t, np.nan)


def reference_corner_points(layer_result, height: int, width: int, lattice: int = 1,
                  reference_selection=None):
    """Where the rays through the lattice corners meet the layer's primitive.

    Parameters
    ----------
    layer_result : LayerResult
        A local layer of the reconstruction.
    height, width : int
        The probe's size.
    lattice : int
        Pixels per cell side.
    reference_selection : (H, W) bool ndarray, optional
        An extrusion's reference layer's selection (required for an extrusion).

    Returns
    -------
    rows, cols : ndarray of int
        The corners' pixel boundaries (:func:`lattice_edges`).
    points : (R, C, 3) ndarray
        The hits, NaN where the corner's ray misses.
    """
    rows, cols = lattice_edges(height, lattice), lattice_edges(width, lattice)
    d = lattice_directions(height, width, lattice)
    p = layer_result.layer.primitive
    if p.type == "horizontal_plane":
        t = _horizontal_plane(d, p.params["height"], p.max_distance)
    elif p.type == "vertical_plane":
        g = layer_result.geometry
        t = _vertical_plane(d, g["plane_axis"], g["distance"])
    elif p.type == "extrusion":
        if reference_selection is None:
            raise ValueError("an extrusion's mesh needs its reference's selection")
        rho = extrusion_outline(layer_result, reference_selection, height, width)
        full = (d if lattice == 1 else
                _corner_directions(height, width, rows, np.arange(width + 1)))
        t_all = _extrusion(full, rho, width)
        t = t_all[:, cols]
    else:
        raise ValueError(f"primitive {p.type!r} has no surface")
    if p.max_distance is not None:
        t = np.where(t > p.max_distance, np.nan, t)
    return rows, cols, d * t[..., None]


def reference_layer_cells(layer_result, height: int, width: int, lattice: int = 1,
                reference_selection=None):
    """The cells of one local layer's mesh and their corners' points, by
    summed-area tables of the whole probe (parameters and result as
    :func:`envydepth_usd.emissive.mesh.layer_cells`)."""
    lattice = int(lattice)
    if lattice < 1:
        raise ValueError(f"lattice must be >= 1, not {lattice}")
    rows, cols, pts = reference_corner_points(layer_result, height, width, lattice, reference_selection)
    local = np.asarray(layer_result.local, dtype=bool)
    # a cell is in when every pixel of it is local
    cum = np.zeros((height + 1, width + 1), dtype=np.int64)
    cum[1:, 1:] = np.cumsum(np.cumsum(local, axis=0), axis=1)
    count = (cum[rows[1:]][:, cols[1:]] - cum[rows[:-1]][:, cols[1:]]
             - cum[rows[1:]][:, cols[:-1]] + cum[rows[:-1]][:, cols[:-1]])
    area = np.diff(rows)[:, None] * np.diff(cols)[None, :]
    hit = np.isfinite(pts).all(axis=-1)
    cell = ((count == area) & hit[:-1, :-1] & hit[:-1, 1:] & hit[1:, :-1] & hit[1:, 1:])
    pixels = np.repeat(np.repeat(cell, np.diff(rows), axis=0), np.diff(cols), axis=1)
    return LayerCells(rows=rows, cols=cols, points=pts, cells=cell, pixels=pixels,
                      lattice=lattice)
