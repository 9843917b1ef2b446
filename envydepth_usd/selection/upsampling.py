"""The session preview's joint bilateral upsampling, with its weights kept,
and the anchor-window tests it shares with the engine's last pass.

A joint bilateral upsampling blends, for each preview pixel, the work-grid
cells around it with weights that depend only on the guide and the cells'
samples, never on the selections. Painting changes the selections at
every stroke but the samples only in the few cells a new
stroke's representative pixel moved to, so the weights are computed once
(:func:`upsampling_taps`), refreshed only around the cells whose sample
changed (:func:`refresh_taps`), and each stroke costs a weighted sum at the
pixels near a selection's boundary (:func:`upsample_binary`). The result is
bit for bit the plain upsampling's (``tests/reference_selection.py``'s
``jbu(..., epsilon=, binary=True)``): the same float32 weights, summed in
the same order (``tests/test_upsampling.py``).

Each pixel's *anchor* is the cell whose centre is up-left of it;
:func:`window_any` and :func:`straddles` say which anchors' windows hold a
cell, or nodes on both sides of the threshold: a pixel whose window lies on
one side keeps that side whatever the blend, so only the pixels near a
boundary are blended (here and in :mod:`.final_pass`).

numpy and one compiled loop (:func:`.kernels.upsample_binary`); no Qt.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import kernels

__all__ = ["UpsamplingTaps", "upsampling_taps", "refresh_taps", "upsample_binary", "tap_offsets",
           "window_any", "straddles", "RESEMBLE"]

#: Range weight below which a preview pixel resembles none of its narrow
#: window's cells (more than two range deviations away) and blends the wide one.
RESEMBLE = float(np.exp(-4.0))


def tap_offsets(n):
    """Offsets from a pixel's anchor cell of an ``n``-tap upsampling window."""
    lo = -(n // 2 - 1) if n > 1 else 0
    return tuple(range(lo, lo + n))


def window_any(mask, offs):
    """For each upsampling anchor cell (rows -1 .. hc-1, every column):
    whether any cell of its window (rows clamped, columns wrapped) is set
    in ``mask`` ``(hc, wc, K)``; row ``a + 1`` is anchor row ``a``:
    ``(hc + 1, wc, K)``. Separable: the rows, then the columns."""
    hc = mask.shape[0]
    rows0 = np.arange(-1, hc)
    rows = np.zeros((hc + 1,) + mask.shape[1:], bool)
    for dy in offs:
        rows |= mask[np.clip(rows0 + dy, 0, hc - 1)]
    out = np.zeros_like(rows)
    for dx in offs:
        out |= np.roll(rows, -dx, axis=1)                  # column b holds column b + dx
    return out


def straddles(above, below, offs):
    """For each upsampling anchor cell (rows -1 .. hc-1, every column):
    whether, for some layer, the window's cells have nodes on both sides of
    epsilon; and, per layer, whether they lie above it (meaningful where
    they do not straddle it). ``above``, ``below``: ``(hc, wc, K)``, whether
    some node of each cell lies above epsilon, and whether some lies at or
    below it. Row ``a + 1`` of the results is anchor row ``a``:
    ``(hc + 1, wc)`` and ``(hc + 1, wc, K)``."""
    any_above = window_any(above, offs)
    any_below = window_any(below, offs)
    return (any_above & any_below).any(axis=2), any_above & ~any_below


@dataclass
class UpsamplingTaps:
    """Upsampling weights of every preview pixel (``P = h * w`` of them).

    ``narrow``: ``(P, taps**2)`` float32, the weights of the cells at the
    narrow offsets from the pixel's anchor cell (range times spatial,
    floored at ``e^-80`` before the spatial part). ``lost``:
    ``(P,)`` bool: the pixels no narrow cell resembles, which blend the wide
    window instead, with ``wide``: ``(P, wide_taps**2)`` float32 (range
    times spatial, or spatial alone where no wide cell resembles the pixel
    either; meaningful only where ``lost``). ``y0``, ``x0``: each preview
    row's and column's anchor cell (rows from -1, columns unwrapped)."""

    hc: int
    wc: int
    sigma_r: float
    resemble: float
    narrow_offsets: tuple
    wide_offsets: tuple
    y0: np.ndarray
    x0: np.ndarray
    narrow: np.ndarray
    wide: np.ndarray
    lost: np.ndarray

    @property
    def shape(self):
        return self.y0.size, self.x0.size

    def tables(self, offsets):
        """Cell row (times ``wc``) of each preview row and cell column of
        each preview column, per offset: ``(n, h)`` and ``(n, w)``."""
        rows = np.stack([np.clip(self.y0 + d, 0, self.hc - 1) * self.wc for d in offsets])
        cols = np.stack([(self.x0 + d) % self.wc for d in offsets])
        return rows, cols

    def cells(self, r, c, offsets):
        """Flat cell index of each tap of the pixels at rows ``r``, columns
        ``c``: ``(n, len(offsets)**2)``."""
        rows, cols = self.tables(offsets)
        rows, cols = rows[:, r], cols[:, c]
        return (rows[:, None, :] + cols[None, :, :]).reshape(-1, r.size).T


def _coordinates(h, w, hc, wc):
    y = (np.arange(h) + 0.5) * hc / h - 0.5
    x = (np.arange(w) + 0.5) * wc / w - 0.5
    return y, np.floor(y).astype(np.int64), x, np.floor(x).astype(np.int64)


def _weights(taps, gc, guide, r, c, sigma_r, resemble):
    """Fill the weights of the preview pixels at rows ``r``, columns ``c``
    (in place)."""
    h, w = taps.shape
    y_all, _, x_all, _ = _coordinates(h, w, taps.hc, taps.wc)
    pixels = r * w + c
    y, x = y_all[r], x_all[c]
    y0, x0 = taps.y0[r], taps.x0[c]
    fg = np.ascontiguousarray(guide, dtype=np.float32).reshape(h * w, -1)[pixels]
    gcf = np.asarray(gc, dtype=np.float32)[:taps.hc * taps.wc]
    inv_r = np.float32(1.0 / sigma_r)
    max_d2 = np.float32(-np.log(resemble) * sigma_r)
    # The narrow window, as the plain upsampling computes it: float32 spatial factors from
    # float64 distances, the range exponent floored at -80.
    cells = taps.cells(r, c, taps.narrow_offsets)
    narrow = np.empty((pixels.size, cells.shape[1]), np.float32)
    dmin = np.full(pixels.size, np.inf, np.float32)
    t = 0
    for dy in taps.narrow_offsets:
        wy = np.exp(-0.5 * (y - (y0 + dy)) ** 2).astype(np.float32)
        for dx in taps.narrow_offsets:
            wx = np.exp(-0.5 * (x - (x0 + dx)) ** 2).astype(np.float32)
            diff = fg - gcf[cells[:, t]]
            d2 = np.einsum("nc,nc->n", diff, diff)
            np.minimum(dmin, d2, out=dmin)
            d2 *= -inv_r
            np.maximum(d2, np.float32(-80.0), out=d2)
            wgt = np.exp(d2, out=d2)
            wgt *= wy
            wgt *= wx
            narrow[:, t] = wgt
            t += 1
    lost = dmin > max_d2
    taps.narrow[pixels] = narrow
    taps.lost[pixels] = lost
    # The wide window, as the plain upsampling computes it, only where it is used.
    sel = np.flatnonzero(lost)
    if not sel.size:
        return
    px, y, x, y0, x0, fg = pixels[sel], y[sel], x[sel], y0[sel], x0[sel], fg[sel]
    cells = taps.cells(r[sel], c[sel], taps.wide_offsets)
    ws_all = np.empty((px.size, cells.shape[1]), np.float32)
    wide = np.empty_like(ws_all)
    best = np.zeros(px.size, np.float32)
    t = 0
    for dy in taps.wide_offsets:
        wy = np.exp(-0.5 * (y - (y0 + dy)) ** 2)
        for dx in taps.wide_offsets:
            ws = (wy * np.exp(-0.5 * (x - (x0 + dx)) ** 2)).astype(np.float32)
            diff = fg - gcf[cells[:, t]]
            wr = np.exp(-np.einsum("nc,nc->n", diff, diff) * inv_r)
            np.maximum(best, wr, out=best)
            ws_all[:, t] = ws
            wide[:, t] = ws * wr
            t += 1
    alone = best < resemble
    wide[alone] = ws_all[alone]
    taps.wide[px] = wide


def upsampling_taps(guide_c, guide, hc, wc, sigma_r, taps=2, wide_taps=4, resemble=RESEMBLE):
    """The upsampling weights of every pixel of ``guide`` (the preview's
    range encoding, ``(h, w, C)``) from the work grid's samples ``guide_c``
    (``(hc * wc, C)``): ``taps`` and ``wide_taps`` a side of the narrow and
    wide windows, ``resemble`` the range weight below which a pixel resembles
    no cell of the narrow window and blends the wide one."""
    h, w = guide.shape[:2]
    _, y0, _, x0 = _coordinates(h, w, hc, wc)
    n, nw = len(tap_offsets(taps)) ** 2, len(tap_offsets(wide_taps)) ** 2
    out = UpsamplingTaps(hc, wc, sigma_r, resemble, tap_offsets(taps),
                         tap_offsets(wide_taps), y0, x0,
                         np.empty((h * w, n), np.float32), np.zeros((h * w, nw), np.float32),
                         np.zeros(h * w, bool))
    r, c = np.divmod(np.arange(h * w), w)
    _weights(out, guide_c, guide, r, c, sigma_r, resemble)
    return out


def _pixels_of_anchors(taps, anchors):
    """Rows and columns of the preview pixels whose anchor is set in
    ``anchors`` ``(hc + 1, wc)``."""
    return np.nonzero(anchors[taps.y0 + 1][:, taps.x0 % taps.wc])


def refresh_taps(taps, guide_c, guide, changed):
    """Recompute, in place, the weights of the pixels whose wide window
    holds a cell in ``changed`` (flat cell indices whose sample changed)."""
    changed = np.asarray(changed, dtype=np.int64)
    if not changed.size:
        return taps
    mask = np.zeros(taps.hc * taps.wc, bool)
    mask[changed] = True
    anchors = window_any(mask.reshape(taps.hc, taps.wc, 1), taps.wide_offsets)[..., 0]
    r, c = _pixels_of_anchors(taps, anchors)
    if r.size:
        _weights(taps, guide_c, guide, r, c, taps.sigma_r, taps.resemble)
    return taps


def _runs(anchor, wrap=None):
    """Runs of equal anchor in a monotonic anchor array: ``(n, 3)`` int64
    rows of (first index, end, anchor, wrapped by ``wrap`` if given)."""
    edges = np.r_[0, np.flatnonzero(np.diff(anchor)) + 1, anchor.size]
    a = anchor[edges[:-1]]
    if wrap is not None:
        a = a % wrap
    return np.stack([edges[:-1], edges[1:], a], axis=1).astype(np.int64)


def upsample_binary(taps, S_c, epsilon):
    """Binary selections ``S > epsilon`` at the preview's resolution,
    ``(K, h, w)`` bool, from the work grid's soft selections ``S_c``
    (``(hc * wc, K)``). Only the pixels whose wide window straddles
    ``epsilon`` for some layer are blended (any blend of values on one side
    stays on that side)."""
    hc, wc = taps.hc, taps.wc
    h, w = taps.shape
    k = S_c.shape[1]
    S = np.ascontiguousarray(S_c[:hc * wc], dtype=np.float32)
    above = (S > epsilon).reshape(hc, wc, k)
    straddle, side = straddles(above, ~above, taps.wide_offsets)
    out = np.empty((k, h, w), dtype=bool)
    kernels.upsample_binary(S, straddle, side, _runs(taps.y0 + 1), _runs(taps.x0, wc),
                            *taps.tables(taps.narrow_offsets), taps.narrow,
                            *taps.tables(taps.wide_offsets), taps.wide, taps.lost,
                            np.float32(epsilon), out)
    return out
