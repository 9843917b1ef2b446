"""Welding the layers' meshes where they meet.

Where two local layers meet on different primitives (a floor and the walls,
the walls and the ceiling) the ray through their common lattice corner meets
each primitive at a different point, so the two meshes, each on its own
primitive, leave a crack between them. Seen from the probe centre the crack
is closed (both points lie on the one ray); from anywhere else it opens onto
the dome behind, whose invented fill is no wall.

A vertex can slide along its own lattice ray without changing anything seen
from the probe centre: a face's projection from the centre is bounded by
the great circles through its corners' rays whatever their distances, and
its texture coordinates are the corners'. So every corner that the cells of
two or more layers touch gets one position for all of them, and neighbouring
layers' faces share their edges: no crack from anywhere.

The rule is the *nearest* of the layers' hits along the ray: the geometry
in front is kept, so no layer's surface pokes through another's, and a
far hit (a floor's plane met beyond the wall it ends at, a wall's met
below the floor) is pulled in to where the nearer surface already stops the
ray. ``benchmarks/README.md`` ("Welding the layers' meshes") measures it
against the farthest hit and against no weld.

A corner where a layer meets pixels no mesh covers (distant pixels, or a
local pixel whose corner missed its primitive) has nothing to weld to: the
dome holds the probe's radiance there, and only one layer's vertex.
Column ``W``'s corners are column 0's (the u seam) and a pole row's corners
are one point (its pole), so layers meeting across the seam or at a pole are
welded too.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from .mesh import LayerCells, lattice_directions

__all__ = ["WELD_RULES", "weld_corners", "open_edges"]

#: The rules for a shared corner's distance along its ray.
WELD_RULES = ("nearest", "farthest")


def _fold(a: np.ndarray, reduce) -> np.ndarray:
    """``a`` (``(R, C)``) with the seam's two columns and each pole row's
    corners made one: ``reduce`` (``np.logical_or``, ``np.fmin``, ...)
    over each group, written back to all its members."""
    a = a.copy()
    a[:, 0] = a[:, -1] = reduce(a[:, 0], a[:, -1])
    for r in (0, -1):
        a[r, :] = reduce.reduce(a[r, :])
    return a


def _distance(points):
    """``np.linalg.norm(points, axis=-1)`` for ``(..., 3)``, bit for bit (its
    sum of squares in the same order), without the reduction's overhead
    over an axis of three: half the time."""
    x, y, z = points[..., 0], points[..., 1], points[..., 2]
    return np.sqrt((x * x + y * y) + z * z)


def weld_corners(cells: list[LayerCells], height: int, width: int,
                 rule: str = "nearest") -> tuple[list[LayerCells], np.ndarray]:
    """Give every lattice corner that two or more layers' cells touch one
    position on its ray for all of them (module docstring).

    Parameters
    ----------
    cells : list of LayerCells
        The layers' cells on one lattice (:func:`~.mesh.layer_cells`).
    height, width : int
        The probe's size.
    rule : {"nearest", "farthest"}
        Which of the layers' hits along the ray a shared corner takes.

    Returns
    -------
    welded : list of LayerCells
        The same cells, their shared corners moved (new arrays; the other
        corners untouched).
    shared : (R, C) bool ndarray
        The corners that were welded (the seam's and a pole's members alike).
    """
    if rule not in WELD_RULES:
        raise ValueError(f"weld rule must be one of {WELD_RULES}, not {rule!r}")
    if not cells:
        return [], np.zeros((0, 0), dtype=bool)
    lattice = cells[0].lattice
    if any(c.lattice != lattice for c in cells):
        raise ValueError("the layers' cells must share one lattice to be welded")
    used = [_fold(c.corners_used(), np.logical_or) for c in cells]
    count = np.sum(used, axis=0)
    shared = count >= 2
    if not shared.any():
        return list(cells), shared
    pick, none = (np.fmin, np.inf) if rule == "nearest" else (np.fmax, -np.inf)
    t = np.full(shared.shape, none)
    for c, u in zip(cells, used):
        tk = _distance(c.points)
        t = pick(t, np.where(u, _fold(tk, pick), none))
    # one product for every layer: the shared points are bitwise equal
    p = lattice_directions(height, width, lattice) * np.where(shared, t, 0.0)[..., None]
    out = []
    for c, u in zip(cells, used):
        move = shared & u
        out.append(replace(c, points=np.where(move[..., None], p, c.points)))
    return out, shared


def open_edges(surfaces) -> int:
    """The edges that one face alone has, over all ``surfaces`` together
    (end points matched by position to a micrometre): the cracks between
    layers, and their borders with pixels no surface covers. A closed room's
    welded meshes have none.

    Parameters
    ----------
    surfaces : sequence of EmissiveSurface
    """
    pts, ends, base = [], [], 0
    for s in surfaces:
        counts = np.asarray(s.face_vertex_counts)
        starts = np.r_[0, np.cumsum(counts)[:-1]]
        for k in range(4):
            f = counts > k
            i = s.face_vertex_indices[starts[f] + k]
            j = s.face_vertex_indices[starts[f] + (k + 1) % counts[f]]
            ends.append(np.stack([i, j], axis=1) + base)
        pts.append(np.round(np.asarray(s.points) * 1e6).astype(np.int64))
        base += len(s.points)
    if not pts:
        return 0
    _, place = np.unique(np.concatenate(pts), axis=0, return_inverse=True)
    e = np.sort(place.reshape(-1)[np.concatenate(ends)], axis=1)
    _, count = np.unique(e, axis=0, return_counts=True)
    return int((count == 1).sum())
