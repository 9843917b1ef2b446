"""Primitives: where each selected pixel's ray meets the layer's surface
(paper, section 4.2).

Frame: probe centre at the origin, +Y up, metres. Every function takes the
unit ray directions of the layer's pixels and returns a :class:`Hits`: the hit
distance ``t`` along each ray (NaN where the ray misses), the surface normal
at the hit, oriented toward the probe, and the fitted parameters to record.

=================  ==========================================================
``horizontal_plane``  the plane ``y = height``; rays with ``d_y`` of the
                      other sign miss
``vertical_plane``    the plane ``p . m = distance`` with ``m`` the horizontal
                      part of the selection's mean (solid-angle weighted)
                      direction; rays with ``d . m <= 0`` miss
``extrusion``         a vertical surface standing on a reference horizontal
                      plane; its foot at each azimuth (image column) is where
                      the selection touches the reference selection; columns
                      with no contact are bridged by straight segments between
                      the neighbouring contact points (exact for polygonal
                      rooms whose corners are visible)
=================  ==========================================================

``max_distance`` (any local primitive) turns hits farther than it into misses.
Misses go back to the distant illumination; the pipeline reports them.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np

from .errors import InputError
from .latlong import column_longitudes, v_to_latitude

__all__ = ["Hits", "intersect_horizontal_plane", "intersect_vertical_plane",
           "extrusion_foot", "intersect_extrusion"]

#: Rays this close to grazing the surface (cosine between ray and normal)
#: count as misses: their VPLs would sit absurdly far with huge intensity.
MIN_COSINE = 1e-4


@dataclass
class Hits:
    """Ray/primitive intersections of N rays: ``t`` (N,) metres, NaN on a
    miss; ``normals`` (N, 3) unit, facing the probe; ``geometry`` the fitted
    parameters (recorded in the stage)."""

    t: np.ndarray
    normals: np.ndarray
    geometry: dict = field(default_factory=dict)

    @property
    def hit(self) -> np.ndarray:
        return np.isfinite(self.t)


def _apply_max_distance(t, max_distance):
    if max_distance is not None:
        t = np.where(t > max_distance, np.nan, t)
    return t


def intersect_horizontal_plane(directions, height, max_distance=None) -> Hits:
    """Rays against the plane ``y = height`` (``height`` non-zero).

    The normal faces the probe: +Y for a floor (``height < 0``), -Y for a
    ceiling.
    """
    d = np.asarray(directions, dtype=np.float64)
    dy = d[:, 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = height / dy
    ok = (np.sign(dy) == np.sign(height)) & (np.abs(dy) >= MIN_COSINE)
    t = np.where(ok, t, np.nan)
    t = _apply_max_distance(t, max_distance)
    n = np.zeros_like(d)
    n[:, 1] = -np.sign(height)
    return Hits(t, n, {"height": float(height)})


def mean_horizontal_direction(directions, weights=None, where="vertical_plane"):
    """Unit horizontal part of the (weighted) mean direction of a selection."""
    d = np.asarray(directions, dtype=np.float64)
    w = np.ones(len(d)) if weights is None else np.asarray(weights, dtype=np.float64)
    m = (d * w[:, None]).sum(0) / max(w.sum(), 1e-300)
    m[1] = 0.0
    norm = np.linalg.norm(m)
    # The mean of a selection that surrounds the probe has no direction.
    if norm < 1e-3:
        raise InputError("the selection surrounds the probe, so its mean direction "
                         "(the plane's normal) is undefined; split it into walls or "
                         "use an extrusion", where)
    return m / norm


def intersect_vertical_plane(directions, distance, normal_from=None, weights=None,
                             max_distance=None, where="vertical_plane") -> Hits:
    """Rays against a vertical plane at horizontal ``distance`` whose
    orientation is the mean direction of ``normal_from`` (defaults to the
    rays themselves), weighted by ``weights`` (solid angles)."""
    d = np.asarray(directions, dtype=np.float64)
    src = d if normal_from is None else normal_from
    m = mean_horizontal_direction(src, weights, where)
    dm = d @ m
    with np.errstate(divide="ignore", invalid="ignore"):
        t = distance / dm
    t = np.where(dm >= MIN_COSINE, t, np.nan)
    t = _apply_max_distance(t, max_distance)
    n = np.broadcast_to(-m, d.shape).copy()
    return Hits(t, n, {"distance": float(distance), "normal": (-m).tolist(),
                       "plane_axis": m.tolist()})


def extrusion_foot(selection, reference, height, max_gap=None):
    """Foot of an extruded surface at every image column.

    Parameters
    ----------
    selection, reference : (H, W) bool ndarray
        The extrusion's and its reference plane's (partitioned) selections.
    height : float
        The reference plane's height (negative: a floor, the surface stands
        above it; positive: a ceiling, it hangs below).
    max_gap : int, optional
        Rows of unowned pixels allowed between the two selections at a
        contact (default: 1 + H // 256).

    Returns
    -------
    foot_rho : (W,) ndarray
        Horizontal distance of the foot at each column's azimuth; NaN where
        the column has no contact.
    contact_row : (W,) ndarray of int
        Row boundary of the contact (-1 where none).

    Notes
    -----
    In a column, a contact is an extrusion pixel directly above (for a
    floor; below, for a ceiling) a reference pixel, up to ``max_gap`` rows
    apart. The contact boundary ``v_c`` is the edge between the two pixels'
    rows (for a gap, its middle); the foot is the reference plane's point in
    that direction: ``rho = height / tan(latitude)``. Of several contacts in a
    column, the one nearest the probe's nadir (zenith) is used. Contacts more
    than 10% off the running median of their neighbours (objects standing on
    the floor) are dropped and bridged.
    """
    sel = np.asarray(selection, dtype=bool)
    ref = np.asarray(reference, dtype=bool)
    h, w = sel.shape
    if max_gap is None:
        max_gap = 1 + h // 256
    floor = height < 0
    if not floor:                      # a ceiling: flip so the logic is one case
        sel, ref = sel[::-1], ref[::-1]
    best = np.full(w, -1.0)
    # only the rows where both selections have pixels can hold a contact
    sel_rows, ref_rows = np.flatnonzero(sel.any(axis=1)), np.flatnonzero(ref.any(axis=1))
    # A contact: sel at row r, ref at row r + 1 + g, rows between owned by neither.
    for g in range(max_gap + 1):
        if h - 1 - g <= 0:
            break
        if sel_rows.size == 0 or ref_rows.size == 0:
            break
        lo = max(int(sel_rows[0]), int(ref_rows[0]) - 1 - g, 0)
        hi = min(int(sel_rows[-1]) + 1, int(ref_rows[-1]) - g, h - 1 - g)
        if hi <= lo:
            continue
        ok = sel[lo:hi] & ref[lo + 1 + g:hi + 1 + g]
        for q in range(g):
            ok &= ~sel[lo + 1 + q:hi + 1 + q] & ~ref[lo + 1 + q:hi + 1 + q]
        rows, cols = np.nonzero(ok)
        rows = rows + lo
        if rows.size:
            edge = rows + 1 + g / 2.0         # boundary in rows from the top
            # nearest the nadir = largest row
            np.maximum.at(best, cols, edge)
    contact = best.copy()
    v = contact / h
    if not floor:
        v = 1.0 - v
        contact = np.where(best >= 0, h - best, -1)
    lat = v_to_latitude(v)
    with np.errstate(divide="ignore", invalid="ignore"):
        rho = height / np.tan(lat)
    valid = (best >= 0) & (rho > 0) & np.isfinite(rho)
    rho = np.where(valid, rho, np.nan)
    rho = _despeckle(rho, max(2, w // 256))
    valid = np.isfinite(rho)
    return rho, np.where(valid, contact, -1).astype(np.int64)


def _despeckle(rho, half):
    """Drop contacts that disagree with their neighbours' median by more
    than 10% (a chair leg or a plant touching the floor in one column);
    the outline then bridges them. A running median keeps real corners."""
    w = rho.size
    idx = (np.arange(w)[:, None] + np.arange(-half, half + 1)[None, :]) % w
    win = rho[idx]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)     # all-NaN windows
        med = np.nanmedian(win, axis=1)
    # a column needs at least half of its window to have contacts to judge it
    enough = np.isfinite(win).sum(axis=1) > half
    bad = enough & np.isfinite(rho) & (np.abs(rho - med) > 0.1 * med)
    out = rho.copy()
    out[bad] = np.nan
    return out


def _bridge_outline(rho, width):
    """Fill columns without contact by straight segments (in the XZ plane)
    between the nearest contact columns on either side, cyclically."""
    phi = column_longitudes(width)
    ax = np.sin(phi)
    az = np.cos(phi)
    have = np.nonzero(np.isfinite(rho))[0]
    out = rho.copy()
    if have.size == 0:
        return out
    if have.size == 1:
        return np.where(np.isfinite(out), out, np.nan)
    px = rho[have] * ax[have]
    pz = rho[have] * az[have]
    missing = np.nonzero(~np.isfinite(rho))[0]
    if missing.size == 0:
        return out
    idx = np.searchsorted(have, missing)
    li = (idx - 1) % have.size
    hi_i = idx % have.size
    ax_, az_ = ax[missing], az[missing]
    # Ray (ax, az) * s against the segment P_lo -> P_hi.
    ex, ez = px[hi_i] - px[li], pz[hi_i] - pz[li]
    denom = ax_ * ez - az_ * ex
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (px[li] * ez - pz[li] * ex) / denom
    s = np.where((np.abs(denom) > 1e-12) & (s > 0), s, np.nan)
    out[missing] = s
    return out


def _outline_normals(rho, width):
    """Horizontal unit normals of the outline polygon at each column,
    facing the probe (central differences, wrapping)."""
    phi = column_longitudes(width)
    p = np.stack([rho * np.sin(phi), rho * np.cos(phi)], axis=1)
    prev = np.roll(p, 1, axis=0)
    nxt = np.roll(p, -1, axis=0)
    # Where a neighbour is unknown, fall back to a one-sided difference.
    prev = np.where(np.isfinite(prev), prev, p)
    nxt = np.where(np.isfinite(nxt), nxt, p)
    tan = nxt - prev
    nrm = np.stack([tan[:, 1], -tan[:, 0]], axis=1)
    ln = np.linalg.norm(nrm, axis=1)
    radial = p / np.maximum(np.linalg.norm(p, axis=1), 1e-300)[:, None]
    nrm = np.where(ln[:, None] > 1e-12, nrm / np.maximum(ln, 1e-300)[:, None], -radial)
    # Orient toward the probe (the origin).
    flip = (nrm * p).sum(1) > 0
    nrm[flip] *= -1
    n3 = np.zeros((width, 3))
    n3[:, 0] = nrm[:, 0]
    n3[:, 2] = nrm[:, 1]
    return n3


def intersect_extrusion(directions, columns, selection, reference, height,
                        max_distance=None, where="extrusion", reference_name=None) -> Hits:
    """Rays of an extrusion's pixels against the surface standing on the
    reference plane ``y = height``.

    Parameters
    ----------
    directions : (N, 3) ndarray
        Unit ray directions of the layer's pixels.
    columns : (N,) ndarray of int
        Image column of each ray.
    selection, reference : (H, W) bool ndarray
        The layer's and its reference's selections (after the partition).
    height : float
        Height of the reference plane.

    Raises
    ------
    InputError
        If the selection touches its reference nowhere in the image.
    """
    h, w = selection.shape
    rho, contact = extrusion_foot(selection, reference, height)
    n_contact = int(np.isfinite(rho).sum())
    if n_contact == 0:
        ref = f"reference {reference_name!r}" if reference_name else "reference plane"
        raise InputError(f"the extrusion's selection never touches its {ref}'s selection "
                         f"({int(reference.sum())} px) in the image, so its foot cannot be "
                         "found; paint the selection down to the reference (up to it for a "
                         "ceiling), or use a vertical_plane", where)
    full = _bridge_outline(rho, w)
    normals_c = _outline_normals(full, w)
    d = np.asarray(directions, dtype=np.float64)
    cols = np.asarray(columns, dtype=np.int64)
    dxz = np.hypot(d[:, 0], d[:, 2])
    r = full[cols]
    n = normals_c[cols]
    # cos between ray and surface normal, for the grazing test
    cos = -(d * n).sum(1)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = r / dxz
    y = t * d[:, 1]
    # Points below a floor (above a ceiling) are not on the surface.
    beyond = (y < height - 1e-9) if height < 0 else (y > height + 1e-9)
    ok = np.isfinite(t) & (dxz > 1e-9) & (cos >= MIN_COSINE) & ~beyond
    t = np.where(ok, t, np.nan)
    t = _apply_max_distance(t, max_distance)
    azimuths = column_longitudes(w)
    have = np.isfinite(full)
    return Hits(t, n, {"reference_height": float(height),
                       "contact_columns": n_contact,
                       "foot_azimuths": azimuths[have].astype(np.float32),
                       "foot_distances": full[have].astype(np.float32)})


