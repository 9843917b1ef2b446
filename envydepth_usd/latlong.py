"""Lat-long (equirectangular) geometry on USD's DomeLight convention.

The convention is the one UsdLux's DomeLight documents, after the OpenEXR
lat-long definition: the dome's top pole is +Y; the first pixel (top-left)
is latitude +pi/2, longitude +pi; the last (bottom-right) is latitude -pi/2,
longitude -pi; latitude 0, longitude 0 is +Z and longitude +pi/2 is +X.

With texture coordinates ``u = (column + 0.5) / W`` from the left and
``v = (row + 0.5) / H`` from the top:

=========  =====================================================
longitude  ``phi = pi - 2 pi u``
latitude   ``theta = pi/2 - pi v``
direction  ``(cos theta sin phi, sin theta, cos theta cos phi)``
inverse    ``u = 0.5 - atan2(x, z) / (2 pi)  (mod 1)``, ``v = acos(y) / pi``
=========  =====================================================

Landmarks: ``u = 0.5`` looks along +Z, ``u = 0.25`` along +X, ``u = 0.75``
along -X, the left and right edges along -Z, the top row +Y.

All functions are pure numpy and broadcast over leading dimensions.
"""

from __future__ import annotations

import functools

import numpy as np

__all__ = ["uv_to_direction", "direction_to_uv", "pixel_directions", "pixel_directions_at",
           "pixel_solid_angles", "row_solid_angles", "great_circle_distance",
           "uv_to_pixel", "pixel_uv", "v_to_latitude", "row_latitudes", "column_longitudes",
           "cap_half_width", "direction_from_angles", "angles_of_direction", "grid_neighbours"]


def v_to_latitude(v):
    """Latitude ``theta = pi/2 - pi v`` of the texture coordinate ``v``
    (from the top row), in radians."""
    return 0.5 * np.pi - np.pi * np.asarray(v, dtype=np.float64)


def row_latitudes(height: int) -> np.ndarray:
    """Latitude of each row's centre of a ``height``-row lat-long grid,
    ``(H,)``: ``pi/2 - pi (row + 0.5) / H``."""
    return 0.5 * np.pi - np.pi * (np.arange(height) + 0.5) / height


def column_longitudes(width: int) -> np.ndarray:
    """Longitude of each column's centre of a ``width``-column lat-long grid,
    ``(W,)``: ``pi - 2 pi (column + 0.5) / W``."""
    return np.pi - 2.0 * np.pi * (np.arange(width) + 0.5) / width


def cap_half_width(lat_centre, lat, radius):
    """Half-width in longitude (radians) of the spherical cap of angular
    ``radius`` centred at latitude ``lat_centre``, at latitude ``lat``
    (broadcast together).

    A point of latitude ``lat`` lies within the cap where its longitude is
    within ``arccos((cos r - sin a sin b) / (cos a cos b))`` of the centre's
    (the spherical law of cosines): 0 where the row lies beyond the cap's
    reach, ``pi`` where the cap spans every longitude of the row. A centre
    or row within about 1e-8 rad of a pole spans every longitude of the rows
    it reaches (``pi``; the quotient is not computable there).
    """
    lat_centre = np.asarray(lat_centre, dtype=np.float64)
    lat = np.asarray(lat, dtype=np.float64)
    den = np.cos(lat_centre) * np.cos(lat)
    with np.errstate(divide="ignore", invalid="ignore"):
        c = (np.cos(radius) - np.sin(lat_centre) * np.sin(lat)) / den
    return np.where(den < 1e-12, np.pi, np.arccos(np.clip(c, -1.0, 1.0)))


def uv_to_direction(u, v):
    """Unit direction of lat-long texture coordinates.

    Parameters
    ----------
    u, v : array_like
        Texture coordinates; ``u`` wraps (any real value), ``v`` in [0, 1]
        from the top row.

    Returns
    -------
    (..., 3) ndarray of float64
        Unit vectors in the probe frame (+Y up).
    """
    u = np.asarray(u, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    u, v = np.broadcast_arrays(u, v)
    phi = np.pi - 2.0 * np.pi * u
    theta = v_to_latitude(v)
    c = np.cos(theta)
    return np.stack([c * np.sin(phi), np.sin(theta), c * np.cos(phi)], axis=-1)


def direction_to_uv(d):
    """Lat-long texture coordinates of directions.

    Parameters
    ----------
    d : (..., 3) array_like
        Directions; they need not be normalised (zero vectors give NaN).

    Returns
    -------
    u, v : ndarray
        ``u`` in [0, 1), ``v`` in [0, 1].
    """
    d = np.asarray(d, dtype=np.float64)
    n = np.linalg.norm(d, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        y = np.clip(d[..., 1] / n, -1.0, 1.0)
    u = np.mod(0.5 - np.arctan2(d[..., 0], d[..., 2]) / (2.0 * np.pi), 1.0)
    v = np.arccos(y) / np.pi
    return u, v


def pixel_uv(height: int, width: int):
    """Texture coordinates of pixel centres, as ``(H, W)`` arrays ``u, v``."""
    u = (np.arange(width) + 0.5) / width
    v = (np.arange(height) + 0.5) / height
    return np.meshgrid(u, v)


def pixel_directions(height: int, width: int) -> np.ndarray:
    """Unit direction of every pixel centre, shape ``(H, W, 3)``."""
    u, v = pixel_uv(height, width)
    return uv_to_direction(u, v)


def pixel_directions_at(height: int, width: int, rows, cols) -> np.ndarray:
    """Unit directions of the centres of some pixels, shape ``(N, 3)``: the
    rows of :func:`pixel_directions` at ``rows``, ``cols`` without the whole
    map (from per-row and per-column tables of the same angles)."""
    lat, phi = _pixel_angles(height, width)
    rows, cols = np.asarray(rows), np.asarray(cols)
    c = lat[0][rows]
    out = np.empty(np.broadcast_shapes(rows.shape, cols.shape) + (3,))
    np.multiply(c, phi[0][cols], out=out[..., 0])      # written in place: no stack
    out[..., 1] = lat[1][rows]
    np.multiply(c, phi[1][cols], out=out[..., 2])
    return out


@functools.lru_cache(maxsize=8)
def _pixel_angles(height, width):
    """``(cos, sin)`` of each row's latitude and ``(sin, cos)`` of each
    column's longitude angle, as :func:`uv_to_direction` uses them."""
    u = (np.arange(width) + 0.5) / width
    v = (np.arange(height) + 0.5) / height
    theta = v_to_latitude(v)
    phi = np.pi - 2.0 * np.pi * u
    return (np.cos(theta), np.sin(theta)), (np.sin(phi), np.cos(phi))


def row_solid_angles(height: int, width: int) -> np.ndarray:
    """Exact solid angle of one pixel of each row, shape ``(H,)``.

    A pixel of row ``r`` spans longitudes ``2 pi / W`` and polar angles
    ``[pi r / H, pi (r + 1) / H]``, so its solid angle is
    ``(2 pi / W) (cos(pi r / H) - cos(pi (r + 1) / H))``. The whole map sums to
    ``4 pi`` to rounding.
    """
    edges = np.cos(np.pi * np.arange(height + 1) / height)
    return (2.0 * np.pi / width) * (edges[:-1] - edges[1:])


def pixel_solid_angles(height: int, width: int) -> np.ndarray:
    """Exact solid angle of every pixel, shape ``(H, W)`` (see
    :func:`row_solid_angles`)."""
    return np.repeat(row_solid_angles(height, width)[:, None], width, axis=1)


def great_circle_distance(a, b):
    """Angle in radians between directions ``a`` and ``b`` (..., 3).

    Uses ``atan2(|a x b|, a . b)``, accurate for tiny and for near-antipodal
    angles alike (``acos`` of the dot product is not).
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    cross = np.linalg.norm(np.cross(a, b), axis=-1)
    dot = np.sum(a * b, axis=-1)
    return np.arctan2(cross, dot)


def uv_to_pixel(u, v, height: int, width: int):
    """Integer pixel (row, column) that contains texture coordinates (u, v);
    ``u`` wraps, ``v`` is clamped to the map."""
    col = np.floor(np.mod(np.asarray(u, dtype=np.float64), 1.0) * width).astype(np.int64) % width
    row = np.clip(np.floor(np.asarray(v, dtype=np.float64) * height).astype(np.int64), 0, height - 1)
    return row, col


def direction_from_angles(azimuth_deg, elevation_deg) -> np.ndarray:
    """Unit direction of an azimuth and elevation in degrees.

    Azimuth is the lat-long longitude of :mod:`.latlong`: 0 toward +Z (the
    image's centre column), +90 toward +X (a quarter from the left), +-180
    toward -Z (the left and right edges); elevation is the latitude, +90 up (+Y).
    """
    phi = np.radians(np.asarray(azimuth_deg, dtype=np.float64))
    theta = np.radians(np.asarray(elevation_deg, dtype=np.float64))
    c = np.cos(theta)
    return np.stack([c * np.sin(phi), np.sin(theta), c * np.cos(phi)], axis=-1)


def angles_of_direction(d) -> tuple[float, float]:
    """(azimuth, elevation) in degrees of a direction (the inverse of
    :func:`direction_from_angles`; azimuth in (-180, 180], within 1e-4
    degrees of -180 reads 180)."""
    d = np.asarray(d, dtype=np.float64)
    d = d / np.linalg.norm(d)
    az = float(np.degrees(np.arctan2(d[0], d[2])))
    el = float(np.degrees(np.arcsin(np.clip(d[1], -1.0, 1.0))))
    return (180.0 if az <= -180.0 + 1e-4 else az), el


def grid_neighbours(rows, cols, height: int, width: int):
    """The 4-neighbours of pixels on the lat-long grid: columns wrap across
    the u seam, and the row beyond a pole is the same row half way round.

    Returns a list of four ``(rows, cols)`` pairs of arrays shaped like the
    inputs: up, down, left, right.
    """
    out = []
    for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1)):
        r, c = rows + dr, (cols + dc) % width
        over = (r < 0) | (r >= height)
        r = np.clip(r, 0, height - 1)
        c = np.where(over, (c + width // 2) % width, c)
        out.append((r, c))
    return out
