"""The mesh of a local layer's emissive proxy: its primitive over its pixels.

Every vertex is where the ray through a pixel-lattice *corner* meets the
layer's primitive, so that from the probe centre a face covers its pixel's
cell (or its block of ``lattice x lattice`` pixels). Where layers meet, the
corners they share are then welded to one point on their ray
(:mod:`.weld`, composed by :func:`~.representation.emissive_representation`):
those vertices leave the primitive, nothing else changes.

Which pixels
------------
A pixel is in the mesh when it became a VPL (``LayerResult.local``) and the
rays through all four corners of its cell hit the primitive (not grazing,
not beyond ``max_distance``, not through a pole for a vertical surface). A
pixel left out stays in the dome with its true radiance: still exact at the
probe centre, only without parallax. With ``lattice > 1`` a cell is in the
mesh when all its pixels are and its four corners hit; the pixels of the
other cells stay in the dome the same way.

Exactness seen from the centre
------------------------------
A face's edges along a pixel column lie in the meridian plane through the
origin that bounds the column, so they are exact. The edges along a pixel
row are chords of the curve where the row's latitude cone meets the
primitive (a circle around the nadir on a floor, a hyperbola on a wall);
seen from the centre a chord's middle sits off the row's boundary by about
``sin(2 delta) pi L / (8 W)`` of a cell's height on a floor (``delta`` the
depression angle; at most 2.5e-4 of a pixel at 1600x800): the
*chord-versus-parallel* approximation. Neighbouring faces share those
chords, so the mesh tiles the layer without a gap, and a ray in the sliver
meets the neighbour's face at its edge, reading the texture there. No ray of
16 x 16 a pixel reads another pixel's texel at 128x64
(``tests/test_emissive_mesh.py`` checks 6 x 6).

The primitives
--------------
===================  ======================================================
``horizontal_plane`` ``y = height``: analytic, every face planar; the pole
                     row's cells (a floor under the probe) are triangles
                     with their own pole vertex at the cell's middle ``s``
``vertical_plane``   the fitted plane ``p . m = distance`` (``m`` from
                     ``LayerResult.geometry["plane_axis"]``): analytic
``extrusion``        the wall's foot is the polygon through the foot points
                     at the column *centres* (the VPLs' outline, float64, as
                     :func:`~envydepth_usd.primitives.intersect_extrusion`
                     computes it); a corner at the boundary between two
                     columns lies on the segment between their foot points.
                     Faces are planar (two vertical edges). A VPL at a
                     column centre sits on its polygon's vertex, its face on
                     the chord between the boundary corners: off it only
                     where the outline turns (a room's corner column), by at
                     most the outline's sagitta over one cell. The floor
                     limit applies to the pixel centres (``local``), not to
                     the corners: a bottom face may dip below the floor by
                     less than a pixel at the contact.
===================  ======================================================

The lattice
-----------
A cell of ``lattice x lattice`` pixels keeps a plane's faces on the plane
but the interpolated ``st`` drifts off the true lat-long coordinate inside
a large cell (perspective), an extruded wall's faces span more of its
outline, and the layers' partial border cells drop back into the dome. The
default, :func:`default_lattice`, bounds the probe's cells at half a
million: lattice 1 up to 1024x512 (measured in ``benchmarks/README.md``).

Texture coordinates are :mod:`.representation`'s (``s = c / W``,
``t = 1 - r / H`` at corner ``(r, c)``; column ``W``'s corners are separate
vertices). Faces are wound so that their right-handed normal faces the
probe centre.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numba
import numpy as np

from ..latlong import column_longitudes, uv_to_direction
from ..primitives import MIN_COSINE, intersect_extrusion

__all__ = ["LayerMesh", "LayerCells", "MAX_CELLS", "default_lattice", "corner_points",
           "layer_cells", "cells_mesh", "layer_mesh", "lattice_edges", "lattice_directions"]

#: The default lattice keeps the probe's lattice to at most this many cells
#: (:func:`default_lattice`).
MAX_CELLS = 2 ** 19


def default_lattice(height: int, width: int) -> int:
    """The default lattice: the smallest ``L`` whose ``ceil(H / L) x
    ceil(W / L)`` cells number at most :data:`MAX_CELLS` (half a million):
    1 up to 1024x512, 2 at 1600x800 and 2048x1024, 4 at 4096x2048.

    Measured on the box room (``benchmarks/README.md``, "The emissive
    meshes' lattice"): at 1600x800 lattice 1 is 1.28 M faces and 26 MB of
    meshes, lattice 2 a quarter of that, 99.7 % of the VPL pixels still
    covered (the rest, in the layers' partial border cells, stay in the
    dome) and the centre still exact (cells of 2.8 degrees read their own
    texel from every pixel centre); the error grows with a cell's angle, so
    a bound on the cells' number is a bound on the angle too.
    """
    lattice = 1
    while -(-height // lattice) * -(-width // lattice) > MAX_CELLS:
        lattice += 1
    return lattice


@dataclass
class LayerMesh:
    """A layer's mesh before texturing (fields as in
    :class:`~.representation.EmissiveSurface`)."""

    points: np.ndarray
    st: np.ndarray
    face_vertex_counts: np.ndarray
    face_vertex_indices: np.ndarray
    pixels: np.ndarray
    lattice: int

    @property
    def n_faces(self) -> int:
        return int(self.face_vertex_counts.size)


def lattice_edges(n: int, lattice: int) -> np.ndarray:
    """Pixel boundaries ``0, L, 2L, ..., n`` of a lattice of ``L`` pixels a
    cell (the last cell holds the remainder)."""
    e = np.arange(0, n, lattice)
    return np.r_[e, n].astype(np.int64)


@functools.lru_cache(maxsize=4)
def lattice_directions(height: int, width: int, lattice: int) -> np.ndarray:
    """Unit directions of a whole lattice's corners, ``(R, C, 3)`` (rows
    and columns :func:`lattice_edges`), exact at the poles; shared by the
    layers (read-only)."""
    d = _corner_directions(height, width, lattice_edges(height, lattice),
                           lattice_edges(width, lattice))
    d.flags.writeable = False
    return d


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


def extrusion_outline(layer_result, reference_selection, height: int, width: int):
    """Horizontal distance of an extrusion's foot at every column centre,
    ``(W,)`` float64 (NaN where unknown): the VPLs' outline, from the same
    intersection the pipeline ran, along horizontal rays."""
    p = layer_result.layer.primitive
    ref_height = layer_result.geometry["reference_height"]
    phi = column_longitudes(width)
    d = np.stack([np.sin(phi), np.zeros(width), np.cos(phi)], axis=1)
    hits = intersect_extrusion(d, np.arange(width), layer_result.selection,
                               reference_selection, ref_height, where=p.type)
    return hits.t


def _extrusion(d, rho_centres, width, b):
    """Rays through corners (``(R, len(b), 3)``, corner columns ``b``)
    against the polygon through the column centres' foot points: corner
    column ``b`` lies between columns ``b - 1`` and ``b`` (cyclically)."""
    phi = column_longitudes(width)
    px, pz = rho_centres * np.sin(phi), rho_centres * np.cos(phi)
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


def corner_points(layer_result, height: int, width: int, lattice: int = 1,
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
        t = _extrusion(d, rho, width, cols)
    else:
        raise ValueError(f"primitive {p.type!r} has no surface")
    if p.max_distance is not None:
        t = np.where(t > p.max_distance, np.nan, t)
    return rows, cols, d * t[..., None]


@dataclass
class LayerCells:
    """A layer's lattice before its mesh is assembled: the corners' points
    and which cells are in (:func:`layer_cells`).

    Attributes
    ----------
    rows, cols : ndarray of int
        The corners' pixel boundaries (:func:`lattice_edges`).
    points : (R, C, 3) float64 ndarray
        Each corner's vertex, NaN where its ray misses the primitive.
    cells : (R - 1, C - 1) bool ndarray
        The cells in the mesh.
    pixels : (H, W) bool ndarray
        The pixels those cells cover.
    lattice : int
        Pixels per cell side.
    """

    rows: np.ndarray
    cols: np.ndarray
    points: np.ndarray
    cells: np.ndarray
    pixels: np.ndarray
    lattice: int

    def corners_used(self) -> np.ndarray:
        """``(R, C)`` bool: the corners a cell of the mesh touches (a pole
        cell's pole corners included: its pole vertex is that point)."""
        used = np.zeros(self.points.shape[:2], dtype=bool)
        c = self.cells
        used[:-1, :-1] |= c
        used[:-1, 1:] |= c
        used[1:, :-1] |= c
        used[1:, 1:] |= c
        return used


def layer_cells(layer_result, height: int, width: int, lattice: int = 1,
                reference_selection=None) -> LayerCells:
    """The cells of one local layer's mesh and their corners' points on its
    primitive (module docstring: which pixels). Parameters as
    :func:`layer_mesh`."""
    lattice = int(lattice)
    if lattice < 1:
        raise ValueError(f"lattice must be >= 1, not {lattice}")
    rows, cols, pts = corner_points(layer_result, height, width, lattice, reference_selection)
    local = np.ascontiguousarray(layer_result.local, dtype=bool)
    # (three ANDs: a reduction over an axis of three is several times slower)
    hit = np.isfinite(pts[..., 0]) & np.isfinite(pts[..., 1]) & np.isfinite(pts[..., 2])
    # a cell is in when its four corners hit and every pixel of it is local
    cell = hit[:-1, :-1] & hit[:-1, 1:] & hit[1:, :-1] & hit[1:, 1:]
    pixels = np.zeros((height, width), dtype=bool)
    _full_cells(local, rows, cols, cell, pixels)
    return LayerCells(rows=rows, cols=cols, points=pts, cells=cell, pixels=pixels,
                      lattice=lattice)


@numba.njit(cache=True, nogil=True)
def _full_cells(local, rows, cols, cell, pixels):
    """Clear the cells of ``cell`` (``(R - 1, C - 1)``, corners ``rows``,
    ``cols``) with a pixel not ``local``; mark the others' pixels in
    ``pixels``. Each pixel is read at most once (no summed-area table of
    the whole probe)."""
    for i in range(rows.size - 1):
        r0, r1 = rows[i], rows[i + 1]
        for j in range(cols.size - 1):
            if not cell[i, j]:
                continue
            c0, c1 = cols[j], cols[j + 1]
            full = True
            for r in range(r0, r1):
                for c in range(c0, c1):
                    if not local[r, c]:
                        full = False
                        break
                if not full:
                    break
            cell[i, j] = full
            if full:
                pixels[r0:r1, c0:c1] = True


def cells_mesh(cells: LayerCells, height: int, width: int) -> LayerMesh:
    """The mesh of a layer's cells (:func:`layer_cells`, possibly welded to
    its neighbours' by :func:`~.weld.weld_corners`)."""
    ci, cj = np.nonzero(cells.cells)
    return _assemble(cells.points, cells.rows, cells.cols, ci, cj, height, width,
                     cells.pixels, cells.lattice)


def layer_mesh(layer_result, height: int, width: int, lattice: int = 1,
               reference_selection=None) -> LayerMesh:
    """The mesh of one local layer over the pixels it covers (module
    docstring), on its own: every vertex on its primitive.

    Parameters
    ----------
    layer_result : LayerResult
        A local layer (``local`` holds the pixels that became VPLs).
    height, width : int
        The probe's size.
    lattice : int
        Pixels per mesh cell side (1: a vertex at every pixel corner).
    reference_selection : (H, W) bool ndarray, optional
        An extrusion's reference layer's selection.

    Returns
    -------
    LayerMesh
    """
    return cells_mesh(layer_cells(layer_result, height, width, lattice, reference_selection),
                      height, width)


def _assemble(pts, rows, cols, ci, cj, height, width, pixels, lattice):
    """Vertices, texture coordinates and faces of the cells ``(ci, cj)``."""
    nr1, nc1 = pts.shape[:2]
    used = np.zeros((nr1, nc1), dtype=bool)
    north = rows[ci] == 0                  # cells whose top corners are the north pole
    south = rows[ci + 1] == height         # cells whose bottom corners are the south pole
    # corners each cell uses: top two unless at the north pole, bottom two unless south
    for di, dj, skip in ((0, 0, north), (0, 1, north), (1, 1, south), (1, 0, south)):
        used[ci[~skip] + di, cj[~skip] + dj] = True
    index = -np.ones((nr1, nc1), dtype=np.int64)
    ur, uc = np.nonzero(used)
    index[ur, uc] = np.arange(ur.size)
    points = [pts[ur, uc]]
    st = [np.stack([cols[uc] / width, 1.0 - rows[ur] / height], axis=1)]
    nv = ur.size
    # one pole vertex per pole cell, at the cell's middle s
    pole_cells = np.nonzero(north | south)[0]
    pole_index = -np.ones(ci.size, dtype=np.int64)
    pole_index[pole_cells] = nv + np.arange(pole_cells.size)
    if pole_cells.size:
        pr = np.where(north[pole_cells], 0, nr1 - 1)
        points.append(pts[pr, cj[pole_cells]])
        smid = 0.5 * (cols[cj[pole_cells]] + cols[cj[pole_cells] + 1]) / width
        st.append(np.stack([smid, np.where(north[pole_cells], 1.0, 0.0)], axis=1))
    points = np.concatenate(points) if ci.size else np.zeros((0, 3))
    st = np.concatenate(st).astype(np.float32) if ci.size else np.zeros((0, 2), np.float32)
    a = index[ci, cj]
    b = index[ci, cj + 1]
    c = index[ci + 1, cj + 1]
    d = index[ci + 1, cj]
    quad = ~(north | south)
    # north pole: (pole, bottom-right, bottom-left); south: (top-left, top-right,
    # pole); a cell spanning both poles (a lattice as tall as the probe) has none
    blocks = [np.stack([a, b, c, d], axis=1)[quad],
              np.stack([pole_index, c, d], axis=1)[north & ~south],
              np.stack([a, b, pole_index], axis=1)[south & ~north]]
    blocks = [_wind(points, f) for f in blocks]
    counts = np.concatenate([np.full(f.shape[0], f.shape[1]) for f in blocks])
    indices = np.concatenate([f.reshape(-1) for f in blocks])
    return LayerMesh(points=points, st=st, face_vertex_counts=counts.astype(np.int32),
                     face_vertex_indices=indices.astype(np.int32), pixels=pixels,
                     lattice=lattice)


def _wind(points, faces):
    """The faces (``(F, n)`` vertex indices) in the order whose right-handed
    normal faces the origin."""
    if faces.shape[0] == 0:
        return faces
    out = np.ascontiguousarray(faces, dtype=np.int64)
    _wind_faces(np.ascontiguousarray(points, dtype=np.float64), out)
    return out


@numba.njit(cache=True, nogil=True)
def _wind_faces(points, faces):
    """Reverse, in place, the faces whose normal (from the diagonals of a
    quad, two edges of a triangle) points away from the origin as seen from
    the face's centroid; the products and sums in numpy's order for
    ``np.cross`` and ``mean`` (the same faces flip)."""
    n = faces.shape[1]
    for f in range(faces.shape[0]):
        i0, i1, i2 = faces[f, 0], faces[f, 1], faces[f, 2]
        if n == 4:
            i3 = faces[f, 3]
            a0, a1, a2 = (points[i2, 0] - points[i0, 0], points[i2, 1] - points[i0, 1],
                          points[i2, 2] - points[i0, 2])
            b0, b1, b2 = (points[i3, 0] - points[i1, 0], points[i3, 1] - points[i1, 1],
                          points[i3, 2] - points[i1, 2])
        else:
            a0, a1, a2 = (points[i1, 0] - points[i0, 0], points[i1, 1] - points[i0, 1],
                          points[i1, 2] - points[i0, 2])
            b0, b1, b2 = (points[i2, 0] - points[i0, 0], points[i2, 1] - points[i0, 1],
                          points[i2, 2] - points[i0, 2])
        c0 = a1 * b2 - a2 * b1
        c1 = a2 * b0 - a0 * b2
        c2 = a0 * b1 - a1 * b0
        dot = 0.0
        for k in range(3):
            centroid = points[faces[f, 0], k]
            for v in range(1, n):
                centroid += points[faces[f, v], k]
            centroid /= n
            ck = c0 if k == 0 else (c1 if k == 1 else c2)
            dot = ck * centroid if k == 0 else dot + ck * centroid
        if dot > 0:
            for v in range(n // 2):
                faces[f, v], faces[f, n - 1 - v] = faces[f, n - 1 - v], faces[f, v]
