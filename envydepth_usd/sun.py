"""Compact, very bright distant sources (the sun) found in a probe.

A lat-long probe of an outdoor scene holds the sun in a few pixels that carry
a quarter to over half of its power. Left in the dome, a renderer samples it
as a noisy patch of sky; swallowed by a local layer, it becomes grazing VPLs
of enormous intensity on a wall a few metres away. This module finds such
sources, measures them and takes them out of the probe so that a
DistantLight carries them (docs/formats/output-stage.md, "The sun").

The rule (:data:`RULE`)
-----------------------
Luminance ``Y`` is compared with the probe's *bulk*, the solid-angle-weighted
median of ``Y`` (half the sphere is darker): a robust statistic that one hot
pixel, or the sun itself, cannot move.

1. **Core**: pixels with ``Y > 1000 x bulk``. A clear sky's radiance is 10^3
   to 10^4 cd/m^2, the sun's 1.6e9: five orders of magnitude above the sky,
   and still three to four in a probe whose sun is clipped (blender-data's at
   about 32000). Sunlit walls, clouds and bright skies stay within a few
   hundred times the median (``courtyard.exr``: 770 at its brightest pixel).
2. **Extent**: the pixels with ``Y > 100 x bulk`` connected (8-neighbours,
   across the u seam and through the poles) to a core, and the ring of
   pixels around them (they hold the disk's anti-aliased rim): the source's
   glow goes with it, so no propagation can carry it into a layer.
3. **Compact**: the extent's equal-solid-angle diameter (before the ring) is
   at most 5 degrees.
   The sun is 0.53 degrees; capture blur and compression spread it to 1-4
   degrees in blender-data's 1k probes (0.35 degrees a pixel); a studio's
   softboxes (6-14 degrees) are area lights, not distant sources.
4. **Significant**: it holds at least 1 % of the probe's luminance power
   (``Y dOmega``). Below that its shadows are too faint to matter and the dome
   carries it as well. At most 8 sources are taken, the most powerful first
   (each its own DistantLight for the renderer; blender-data's ``night`` has 6).

Measured on blender-data's 1k probes (``tests/test_sun.py`` pins it):
``city`` (the sun, 24 % of the power), ``sunrise`` (the sun, 59 %),
``sunset`` (the hazy sun on the horizon, 2 %) and ``forest`` (the sun through
the leaves, 6 %) get one source each; ``interior`` gets its two ceiling
downlights and a wall lamp (23, 13 and 4.5 %; its window is curtained) and
``night`` six floodlights (1 to 17 %); ``courtyard`` (no pixel 1000x its
bulk: 770 at most) and ``studio`` (softboxes of 6-14 degrees) get none.
Whether a compact source is 3 m or 150 million km away is not in the pixels:
a source treated as distant is what the dome already did with it (only
sharper), and an include stroke of a local layer keeps it local (a lamp on a
ceiling), as does ``sun.keep_local`` in the document.

Measurement and exactness
-------------------------
The dome keeps, at a source's pixels, the sky around them: the harmonic
(Laplace) fill ``F`` of the pixels from the ring of pixels around the region,
continuous at the border and never outside the ring's range (no black disk,
no overshoot). What the pixels hold above it, ``x_c = max(L_c - F_c, 0)``, is
the source's. Its direction is ``d = M / |M|``, ``M = sum Y(x) dOmega omega``
the first moment of the excess luminance. A channel's own moment can point a
few hundredths of a degree aside (the halo's colour is not symmetric) and one
light has one direction, so per channel the source takes the largest part
``r_c <= x_c`` whose moment is parallel to ``d`` (the leftover, a linear
programme's least-power solution, stays in the dome at the region's rim:
0.2 % of the luminance in ``city``, 1.4 % in ``sunrise``, mostly blue). Its
irradiance is ``E_c = d . sum r_c dOmega omega``. For every receiver normal
``n`` whose horizon does not cut the region, the pixels gave
``sum r_c dOmega (omega . n) = E_c (d . n)``, exactly what the DistantLight
gives, so sun + dome + layers keep the probe's irradiance at the centre.

Where a normal's horizon cuts the region, the DistantLight (one direction)
misses what the pixels beyond the horizon cancelled: the error is
``sum r max(0, -omega . n) dOmega``, largest for ``n`` at right angles to ``d``,
where it is half the ``r dOmega``-weighted mean of ``|omega . n|``: at most
``E sin(rho) / 2`` for pixels within ``rho`` of ``d``, and ``2 a / (3 pi)`` of
``E`` for a uniform disk of angular radius ``a`` (0.1 % for the real sun, 0.9 %
for a 5-degree source; renderers that sample the disk of ``inputs:angle``
err less).

The angular diameter is ``2 sqrt(2 <theta^2>)``, with ``<theta^2>`` the
``Y(r) dOmega``-weighted mean squared angle of the pixel centres from ``d``
less each pixel's own footprint variance (a pixel holds the disk convolved
with its footprint, whose second moment adds): exact for a uniform disk, it
measures the spread of the energy (the penumbra a renderer should draw) and
hardly moves with the extent threshold, unlike the region's solid angle,
which counts the dim halo as fully as the core.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy import ndimage
from scipy.optimize import linprog

from .colour import luminance
from .latlong import (angles_of_direction, direction_from_angles,  # noqa: F401 (re-exported)
                      great_circle_distance, grid_neighbours, pixel_directions_at,
                      pixel_solid_angles,
                      row_latitudes, row_solid_angles, uv_to_direction)
from .reconstruction import DistantSource

__all__ = ["SunRule", "RULE", "bulk_luminance", "wrapped_labels", "candidate_regions",
           "harmonic_fill", "measure_source", "cap_mask", "detect_sources", "take_sources",
           "direction_from_angles", "angles_of_direction", "small_disk_error_bound",
           "sources_for", "KEEP_LOCAL_DEG"]


@dataclass(frozen=True)
class SunRule:
    """Thresholds of the detection rule (module docstring, "The rule")."""

    core_ratio: float = 1000.0
    extent_ratio: float = 100.0
    max_diameter_deg: float = 5.0
    min_share: float = 0.01
    #: At most this many detected sources, the most powerful (each holds an
    #: ``(H, W, 3)`` float32 fill: 12 bytes a probe pixel).
    max_sources: int = 8


#: The documented rule.
RULE = SunRule()


def small_disk_error_bound(angle_deg: float) -> float:
    """Largest error, as a fraction of the source's irradiance, of treating a
    uniform disk of angular diameter ``angle_deg`` as one direction, for a
    normal whose horizon cuts the disk: ``2 a / (3 pi)``, ``a`` its radius in radians."""
    return 2.0 * np.radians(angle_deg / 2.0) / (3.0 * np.pi)


def bulk_luminance(y: np.ndarray) -> float:
    """The probe's bulk luminance: the solid-angle-weighted median of the
    lat-long luminance map ``y`` (``(H, W)``), the smallest value ``v`` with
    half the sphere's solid angle at or below it.

    Found by bisection on the float32 bit patterns (monotonic for values >= 0):
    32 counting passes, a few times faster than a sort. Floored at 1e-6 of the
    weighted mean, so a probe that is black over half the sphere still has a
    positive bulk (only then can one bright pixel raise the floor, and only by
    a millionth of its power)."""
    y = np.ascontiguousarray(np.maximum(y, 0.0), dtype=np.float32)
    h, w = y.shape
    dw = row_solid_angles(h, w)
    half = 0.5 * float(dw.sum()) * w
    bits = y.view(np.int32)
    lo, hi = 0, int(bits.max())
    while lo < hi:                      # smallest pattern whose lower part holds half
        mid = (lo + hi) // 2
        if float(dw @ (bits <= mid).sum(axis=1)) >= half:
            hi = mid
        else:
            lo = mid + 1
    med = float(np.array([lo], dtype=np.int32).view(np.float32)[0])
    mean = float(dw @ y.sum(axis=1, dtype=np.float64)) / (half * 2.0)
    return max(med, 1e-6 * mean, float(np.finfo(np.float32).tiny))


def wrapped_labels(mask: np.ndarray) -> tuple[np.ndarray, int]:
    """8-connected components of a lat-long mask, joined across the u seam
    (column 0 touches column W-1) and through each pole (every pixel of the
    top row touches every other there, likewise the bottom row).

    Returns ``labels`` (0 outside, 1..n) and ``n``."""
    labels, n = ndimage.label(mask, structure=np.ones((3, 3), dtype=bool))
    if n == 0:
        return labels, 0
    parent = np.arange(n + 1)

    def find(a):
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    def union(a, b):
        ra, rb = find(a), find(b)
        if ra != rb:
            parent[max(ra, rb)] = min(ra, rb)

    h = mask.shape[0]
    left, right = labels[:, 0], labels[:, -1]
    for r in range(h):
        for rr in (r - 1, r, r + 1):
            if 0 <= rr < h and left[r] and right[rr]:
                union(left[r], right[rr])
    for row in (labels[0], labels[-1]):
        ids = np.unique(row[row > 0])
        for a in ids[1:]:
            union(ids[0], a)
    roots = np.array([find(a) for a in range(n + 1)])
    uniq, dense = np.unique(roots, return_inverse=True)
    return dense[labels].reshape(labels.shape).astype(np.int32), len(uniq) - 1


def candidate_regions(radiance: np.ndarray, rule: SunRule = RULE) -> list[np.ndarray]:
    """The extents of the sources the rule finds, ``(H, W)`` bool masks,
    largest luminance power first."""
    h, w = radiance.shape[:2]
    y = luminance(radiance)
    row_omega = row_solid_angles(h, w)
    bulk = bulk_luminance(y)
    labels, n = wrapped_labels(y > rule.extent_ratio * bulk)
    if n == 0:
        return []
    idx = np.arange(1, n + 1)
    # Per-region maxima and sums over the labelled pixels only: bincount in
    # the map's order, as ndimage.sum adds them, so the same sums.
    inside = np.flatnonzero(labels)
    lab = labels.ravel()[inside]
    y_in = y.ravel()[inside]
    dw_in = row_omega[inside // w]
    peak = np.full(n + 1, -np.inf, dtype=y_in.dtype)
    np.maximum.at(peak, lab, y_in)
    core = peak[1:] > rule.core_ratio * bulk
    omega = np.bincount(lab, weights=dw_in, minlength=n + 1)[1:]
    diameter = np.degrees(2.0 * np.arccos(np.clip(1.0 - omega / (2.0 * np.pi), -1.0, 1.0)))
    power = max(float((y * row_omega[:, None]).sum()), 1e-300)
    share = np.bincount(lab, weights=y_in * dw_in, minlength=n + 1)[1:] / power
    keep = core & (diameter <= rule.max_diameter_deg) & (share >= rule.min_share)
    order = [int(i) for i in np.argsort(-share) if keep[i]][:rule.max_sources]
    return [_with_ring(labels == idx[i]) for i in order]


def _with_ring(mask: np.ndarray) -> np.ndarray:
    """``mask`` and its 8-neighbours, across the u seam."""
    padded = np.concatenate([mask[:, -1:], mask, mask[:, :1]], axis=1)
    grown = ndimage.binary_dilation(padded, structure=np.ones((3, 3), dtype=bool))
    return grown[:, 1:-1]


def cap_mask(height: int, width: int, direction, angle_deg: float) -> np.ndarray:
    """Pixels whose centre lies within ``angle_deg / 2`` of ``direction``,
    and always the pixel that holds it."""
    d = np.asarray(direction, dtype=np.float64)
    d = d / np.linalg.norm(d)
    mask = np.zeros((height, width), dtype=bool)
    r = np.radians(angle_deg) / 2.0
    lat = np.arcsin(np.clip(d[1], -1.0, 1.0))
    band = np.nonzero(np.abs(row_latitudes(height) - lat) <= r + np.pi / height)[0]
    rr, cc = np.repeat(band, width), np.tile(np.arange(width), band.size)
    near = great_circle_distance(pixel_directions_at(height, width, rr, cc), d) <= r
    mask[rr[near], cc[near]] = True
    u = np.mod(0.5 - np.arctan2(d[0], d[2]) / (2.0 * np.pi), 1.0)
    v = np.arccos(np.clip(d[1], -1.0, 1.0)) / np.pi
    mask[min(int(v * height), height - 1), int(u * width) % width] = True
    return mask


def harmonic_fill(radiance: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """The radiance inside ``mask`` filled in from the ring around it.

    Solves the discrete Laplace equation on the mask's pixels (4-neighbours,
    across the seam and the poles) with the pixels around it as boundary
    values: continuous at the border and within the ring's range (the
    maximum principle). Returns ``(N, 3)`` float64, the fill at the mask's
    pixels in ``np.nonzero(mask)`` order.
    """
    h, w = mask.shape
    rows, cols = np.nonzero(mask)
    n = rows.size
    out = np.zeros((n, 3))
    if n == 0:
        return out
    index = -np.ones((h, w), dtype=np.int64)
    index[rows, cols] = np.arange(n)
    a_rows, a_cols = [], []
    b = np.zeros((n, 3))
    for r, c in grid_neighbours(rows, cols, h, w):
        inside = index[r, c] >= 0
        a_rows.append(np.arange(n)[inside])
        a_cols.append(index[r, c][inside])
        b[~inside] += np.asarray(radiance[r[~inside], c[~inside]], dtype=np.float64)
    ii = np.concatenate(a_rows)
    a = sp.csr_matrix((np.concatenate([-np.ones(ii.size), np.full(n, 4.0)]),
                       (np.concatenate([ii, np.arange(n)]),
                        np.concatenate(a_cols + [np.arange(n)]))), shape=(n, n))
    if not np.any(b):
        return out
    solve = spla.factorized(a.tocsc())
    for ch in range(3):
        out[:, ch] = solve(b[:, ch])
    return np.maximum(out, 0.0)


def _parallel_part(x, dw, dirs, d):
    """Per channel, the largest part ``r <= x`` of the excess ``x`` whose first
    moment is parallel to ``d``: the leftover ``x - r`` of least power that
    cancels the moment's component across ``d`` (a linear programme with two
    equality constraints, so the leftover sits on a few pixels at the
    region's rim)."""
    t1 = np.cross(d, [0.0, 1.0, 0.0] if abs(d[1]) < 0.9 else [1.0, 0.0, 0.0])
    t1 /= np.linalg.norm(t1)
    t2 = np.cross(d, t1)
    across = np.stack([dirs @ t1, dirs @ t2]) * dw[None, :]      # (2, n)
    r = x.copy()
    for c in range(x.shape[1]):
        target = across @ x[:, c]
        if np.abs(target).max() <= 1e-12 * max(float(dw @ x[:, c]), 1e-300):
            continue
        res = linprog(dw, A_eq=across, b_eq=target, bounds=np.column_stack([np.zeros(len(dw)), x[:, c]]),
                      method="highs")
        if res.status == 0:
            r[:, c] = np.clip(x[:, c] - res.x, 0.0, x[:, c])
        else:                                   # pragma: no cover - x itself is feasible
            r[:, c] = 0.0
    return r


def measure_source(radiance: np.ndarray, mask: np.ndarray, *, origin: str = "detected",
                   total_power: float | None = None) -> DistantSource | None:
    """The distant source held by ``mask``'s pixels above their fill
    (module docstring, "Measurement and exactness"), or None when they hold
    nothing above it."""
    h, w = mask.shape
    rows, cols = np.nonzero(mask)
    here = np.asarray(radiance[rows, cols], dtype=np.float64)
    dw = row_solid_angles(h, w)[rows]
    dirs = uv_to_direction((cols + 0.5) / w, (rows + 0.5) / h)
    excess = np.maximum(here - harmonic_fill(radiance, mask), 0.0)
    moment = (luminance(excess) * dw) @ dirs
    norm = float(np.linalg.norm(moment))
    if not norm > 0.0:
        return None
    d = moment / norm
    taken = _parallel_part(excess, dw, dirs, d)
    irradiance = (taken * dw[:, None]).T @ dirs @ d
    weight = luminance(taken) * dw
    wsum = float(weight.sum())
    if not wsum > 0.0:
        return None
    theta = great_circle_distance(dirs, d)
    lat = np.pi / 2 - np.pi * (rows + 0.5) / h
    footprint = ((2 * np.pi / w * np.cos(lat)) ** 2 + (np.pi / h) ** 2) / 12.0
    mean_sq = max(float(((theta ** 2 - footprint) * weight).sum()) / wsum, 0.0)
    dome = np.maximum(here - taken, 0.0).astype(np.float32)
    if total_power is None:
        total_power = _power(radiance)
    return DistantSource(direction=d, angle=float(np.degrees(2.0 * np.sqrt(2.0 * mean_sq))),
                         irradiance=np.maximum(irradiance, 0.0), pixels=mask.copy(), fill=dome,
                         power_share=float(wsum / max(total_power, 1e-300)), origin=origin)


def take_sources(radiance: np.ndarray, masks, origins=None) -> list[DistantSource]:
    """Measure sources one after the other, each on the probe with the
    earlier ones already taken out (so a fill never reads another source's
    pixels); a pixel belongs to the first mask that has it."""
    L = radiance
    h, w = L.shape[:2]
    power = _power(L)
    taken = np.zeros((h, w), dtype=bool)
    out = []
    for i, m in enumerate(masks):
        m = np.asarray(m, dtype=bool) & ~taken
        if not m.any():
            continue
        s = measure_source(L, m, origin=origins[i] if origins else "detected", total_power=power)
        if s is None:
            continue
        taken |= m
        if i + 1 < len(masks):
            if L is radiance:
                L = np.array(radiance, dtype=np.float32)       # one copy, only for a second source
            L[m] = s.fill
        out.append(s)
    return out


def _power(radiance) -> float:
    """The probe's luminance power ``sum Y dOmega``."""
    h, w = radiance.shape[:2]
    return float(row_solid_angles(h, w) @ luminance(radiance).sum(axis=1, dtype=np.float64))


def detect_sources(radiance: np.ndarray, rule: SunRule = RULE) -> list[DistantSource]:
    """Every source the rule finds, measured (largest first)."""
    return take_sources(radiance, candidate_regions(radiance, rule))


#: A detected source is kept local when a ``sun.keep_local`` direction of the
#: document lies within this many degrees of its luminance centroid.
KEEP_LOCAL_DEG = 3.0


def _centroid(radiance, mask):
    h, w = mask.shape
    rows, cols = np.nonzero(mask)
    m = (luminance(radiance[rows, cols]) * row_solid_angles(h, w)[rows]) @ \
        pixel_directions_at(h, w, rows, cols)
    return m / np.linalg.norm(m)


def sources_for(annotations, radiance: np.ndarray, rule: SunRule = RULE) -> list[DistantSource]:
    """The distant sources an extraction takes out of the probe.

    The document's declared sources (``sun.sources``: a cap around a
    direction, or the pixels of include strokes) come first, then, unless
    ``sun.detect`` is false, the sources the rule finds, less those that
    overlap a declared one, that an include stroke of a local layer touches
    (a lamp on a ceiling stays in its layer) and those a ``sun.keep_local``
    direction names (within :data:`KEEP_LOCAL_DEG` of the source's centroid).
    """
    from .strokes import rasterize_strokes

    h, w = radiance.shape[:2]
    params = annotations.sun
    masks, origins = [], []
    for i, so in enumerate((params.sources or ()) if params else ()):
        if so.strokes:
            masks.append(rasterize_strokes(so.strokes, h, w) > 0)
        else:
            masks.append(cap_mask(h, w, direction_from_angles(so.azimuth, so.elevation), so.angle))
        origins.append(f"sun.sources[{i}]")
    if params is None or params.detect is not False:
        claimed = np.zeros((h, w), dtype=bool)
        for m in masks:
            claimed |= m
        for lay in annotations.layers:
            inc = tuple(s for s in lay.strokes if s.mode == "include")
            if lay.primitive.is_local and inc:
                claimed |= rasterize_strokes(inc, h, w) > 0
        keep = [direction_from_angles(a, e) for a, e in ((params.keep_local or ()) if params else ())]
        for m in candidate_regions(radiance, rule):
            if (m & claimed).any():
                continue
            c = _centroid(radiance, m) if keep else None
            if keep and any(np.degrees(great_circle_distance(c, k)) <= KEEP_LOCAL_DEG for k in keep):
                continue
            masks.append(m)
            origins.append("detected")
    return take_sources(radiance, masks, origins)
