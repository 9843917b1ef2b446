"""The brightness guard: no layer spreads into light far brighter than its strokes.

Edit propagation stops at edges, but it climbs a ramp: a pixel takes the
average of its neighbours that are alike in log radiance, so a gradual rise
(the halo around the sun, a soft glare) passes the selection on step by step
to pixels orders of magnitude brighter than anything a stroke covered. With
the paper's threshold (``S > epsilon``, 1e-4) a layer then takes the sun
beside its wall, and the sun becomes grazing VPLs on a surface metres away.

The guard is part of the seeds (eq. 6), so the extraction and the panel
build the same ones. For each layer with include strokes, let ``B`` be the
pixels' brightness (the mean of the three linear channels, at least the
range encoding's ``delta``) and ``b_k`` a robust high statistic of ``B``
under the layer's include pixels, the :data:`GUARD_QUANTILE` quantile.

* **Cores**: every 8-connected region (wrapping at the lat-long seam) of
  pixels with ``B > ratio * b_k`` that no include pixel of the layer
  touches. A stroke touching any part of a region gives all of it back (a
  lamp the ceiling's stroke brushes stays in the ceiling).
* **Slopes**: the pixels brighter than every include pixel of the layer
  whose steepest ascent (to the brightest 8-neighbour, while it is
  brighter) ends in a core: the halo around the sun, down to the layer's
  own level, which is what the propagation climbs; not a surface beside it
  that rises to maxima of its own.

Both become held exclude seeds of that layer; pixels of the halo dimmer
than the layer's strokes are left to the propagation. The default
:data:`GUARD_RATIO` (three decades) comes from measurements documented in
ARCHITECTURE.md ("Decisions: the selection engine"): far above what a layer
legitimately holds relative to its strokes (13 at most in the bundled
samples; sunlit against shaded wall about 30 at most) and above the
bundled samples' brightest pixels (296 times the room's floor strokes, 891
times the courtyard's roof strokes), below the sun
against a sunlit facade (1,600 to 8,700 in the street canyon; 4,700 to
14,000 times the 99th percentile of real sunny probes). Pure numpy/scipy.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from ..latlong import row_solid_angles

__all__ = ["GUARD_RATIO", "GUARD_QUANTILE", "brightness", "guard_threshold", "guard_cores",
           "ascent_roots", "guarded_pixels", "guard_seeds"]

#: Default ratio: pixels more than this many times brighter than a layer's
#: stroke statistic are guarded (annotation field ``selection.guard_ratio``).
GUARD_RATIO = 1000.0

#: The quantile of the brightness under a layer's include pixels the ratio
#: multiplies: high, yet a few stray pixels under a stroke do not move it.
GUARD_QUANTILE = 0.99

_EIGHT = np.ones((3, 3), dtype=bool)


def brightness(radiance) -> np.ndarray:
    """Brightness the guard compares: the mean of the linear channels, at
    least the ``delta`` of :func:`.exact.range_guide` (1e-3 of the probe's
    solid-angle-weighted mean), below which the range encoding tells no
    pixels apart; so a stroke on black does not make every lit pixel
    "infinitely brighter". ``(H, W)`` float32."""
    rgb = np.asarray(radiance, dtype=np.float32)
    b = rgb.mean(axis=-1, dtype=np.float32)
    h, w = b.shape
    mean = float(np.dot(b.sum(axis=1, dtype=np.float64), row_solid_angles(h, w))
                 / (row_solid_angles(h, w).sum() * w))
    return np.maximum(b, np.float32(max(1e-3 * max(mean, 0.0), 1e-12)))


def guard_threshold(bright, include, ratio=GUARD_RATIO, quantile=GUARD_QUANTILE):
    """``ratio`` times the ``quantile`` of ``bright`` under ``include``.

    Parameters
    ----------
    bright : (H, W) ndarray
        :func:`brightness` of the probe.
    include : (H, W) bool ndarray
        The layer's include pixels (its seeds above 0).
    ratio, quantile : float

    Returns
    -------
    float or None
        None where the layer has no include pixel (nothing propagates).
    """
    vals = np.asarray(bright)[np.asarray(include, dtype=bool)]
    if vals.size == 0:
        return None
    # np.quantile's linear interpolation, on float64 for a stable result
    return float(ratio) * float(np.quantile(vals.astype(np.float64), quantile))


def _seam_merged(labels, n):
    """Component of each label (0 background) once regions touching across
    the seam (column 0 and column W-1, rows within one) are one."""
    left, right = labels[:, 0], labels[:, -1]
    pairs = []
    for dr in (-1, 0, 1):
        a = left[max(dr, 0):len(left) + min(dr, 0)]
        b = right[max(-dr, 0):len(right) + min(-dr, 0)]
        m = (a > 0) & (b > 0)
        pairs.append(np.stack([a[m], b[m]]))
    p = np.concatenate(pairs, axis=1)
    if p.shape[1] == 0:
        return np.arange(n + 1)
    graph = coo_matrix((np.ones(p.shape[1]), (p[0], p[1])), shape=(n + 1, n + 1))
    return connected_components(graph, directed=False)[1]


def _components(mask):
    """8-connected components of ``mask`` across the seam: an id per pixel
    and the id of the pixels off the mask (a component of its own)."""
    labels, n = ndimage.label(mask, structure=_EIGHT)
    comp = _seam_merged(labels, n)
    return comp[labels], comp[0]


def ascent_roots(bright) -> np.ndarray:
    """Where steepest ascent ends from each pixel: each pixel steps to its
    brightest 8-neighbour (columns wrap at the seam) while that one is
    strictly brighter.

    Parameters
    ----------
    bright : (H, W) ndarray
        :func:`brightness` of the probe.

    Returns
    -------
    (H * W,) ndarray of int32 (int64 beyond 2**31 pixels)
        The flat index of the local maximum each pixel's ascent reaches (its
        own where no neighbour is brighter). Depends on the probe only.
    """
    h, w = bright.shape
    b = np.asarray(bright, dtype=np.float32)
    itype = np.int32 if h * w < 2 ** 31 else np.int64
    pad = np.full((h + 2, w), -np.inf, dtype=np.float32)
    pad[1:-1] = b
    best = b.copy()
    ptr = np.arange(h * w, dtype=itype).reshape(h, w)
    rows = np.arange(h, dtype=itype)[:, None] * itype(w)
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            if dr == 0 and dc == 0:
                continue
            nb = np.roll(pad, -dc, axis=1)[1 + dr:h + 1 + dr]
            up = nb > best
            np.maximum(best, nb, out=best)
            cols = ((np.arange(w, dtype=itype) + dc) % w)[None, :]
            ptr = np.where(up, rows + itype(dr * w) + cols, ptr)
    ptr = ptr.ravel()
    # pointer jumping: each pass doubles the length of the paths followed
    while True:
        nxt = ptr[ptr]
        if np.array_equal(nxt, ptr):
            return ptr
        ptr = nxt


def guard_cores(bright, include, ratio=GUARD_RATIO, quantile=GUARD_QUANTILE) -> np.ndarray:
    """The guard's cores for a layer: the 8-connected regions (across the
    seam too) of pixels brighter than :func:`guard_threshold` that hold no
    include pixel, ``(H, W)`` bool (all False where the layer has no include
    pixel). Regions join across the seam, not across the poles (a region
    over a pole is two halves, each touched or not on its own)."""
    bright = np.asarray(bright)
    include = np.asarray(include, dtype=bool)
    thr = guard_threshold(bright, include, ratio, quantile)
    if thr is None:
        return np.zeros(bright.shape, dtype=bool)
    over = bright > thr
    if not over.any():
        return over
    # only the rows holding a bright pixel (the sun: a few rows)
    rows = np.flatnonzero(over.any(axis=1))
    r0, r1 = rows[0], rows[-1] + 1
    ids, off = _components(over[r0:r1])
    touched = np.zeros(int(ids.max()) + 1, dtype=bool)
    touched[ids[include[r0:r1]]] = True
    touched[off] = True                             # off the mask is never a core
    out = np.zeros(bright.shape, dtype=bool)
    out[r0:r1] = ~touched[ids]
    return out


def guarded_pixels(bright, include, ratio=GUARD_RATIO, quantile=GUARD_QUANTILE, roots=None,
                   cores=None):
    """Pixels the guard holds excluded for a layer with these include pixels.

    Parameters
    ----------
    bright : (H, W) ndarray
        :func:`brightness` of the probe.
    include : (H, W) bool ndarray
        The layer's include pixels.
    ratio, quantile : float
        See :func:`guard_threshold`.
    roots : (H * W,) ndarray, optional
        :func:`ascent_roots` of ``bright``, if already computed (they depend
        on the probe only; computed here when a core needs them).
    cores : (H, W) bool ndarray, optional
        :func:`guard_cores` for these arguments, if already computed.

    Returns
    -------
    (H, W) bool ndarray
        The :func:`guard_cores` and their slopes: every pixel brighter than
        all the include pixels whose steepest ascent ends in a core (the
        sun's halo, down to the layer's own level; not the parts of a
        ceiling that rise to a brighter patch of their own). No include
        pixel is ever guarded.
    """
    bright = np.asarray(bright)
    include = np.asarray(include, dtype=bool)
    core = guard_cores(bright, include, ratio, quantile) if cores is None else cores
    if not core.any():
        return core
    if roots is None:
        roots = ascent_roots(bright)
    slope = (bright > bright[include].max()) & ~include
    slope.ravel()[slope.ravel()] = core.ravel()[roots[slope.ravel()]]
    return core | slope


def guard_seeds(seeds, bright, ratio=GUARD_RATIO, quantile=GUARD_QUANTILE) -> np.ndarray:
    """Seeds (eq. 6) with the guard's held exclude seeds added.

    Parameters
    ----------
    seeds : (K, H, W) ndarray
        +1 include, -1 exclude, 0 elsewhere, per layer.
    bright : (H, W) ndarray
        :func:`brightness` of the probe.
    ratio, quantile : float
        See :func:`guard_threshold`.

    Returns
    -------
    (K, H, W) float32 ndarray
        A new array: ``-1`` at each layer's :func:`guarded_pixels`, the seeds
        elsewhere (a guarded pixel never holds an include seed of its layer).
    """
    out = np.array(seeds, dtype=np.float32)
    roots = None
    for k in range(out.shape[0]):
        include = out[k] > 0
        cores = guard_cores(bright, include, ratio, quantile)
        if not cores.any():
            continue
        if roots is None:
            roots = ascent_roots(bright)
        out[k][guarded_pixels(bright, include, ratio, quantile, roots, cores)] = -1.0
    return out
