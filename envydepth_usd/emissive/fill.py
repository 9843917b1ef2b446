"""The dome's background behind the local layers: invented radiance.

Where an emissive surface covers a pixel, the probe saw the surface, not
what lies behind it; the emissive representation's dome still needs a value
there (a receiver away from the centre sees it through the gaps parallax
opens beside a facade or a wall's edge). That radiance is **invented**: a
plausible distant background continued from the distant pixels around the
hole, nothing the probe measured. Seen from the probe centre it is hidden
behind the surfaces, so the centre stays exact whatever the fill.

Methods
-------
``pullpush``
    A pull-push pyramid (Gortler et al. 1996): the known pixels are averaged
    down a pyramid of 2x2 blocks (weights clamped to 1) and the coarse
    levels pushed back up, bilinearly, into the holes. O(N); smooth inside
    large holes, but only continuous to a pyramid level's bilinear ramp at
    the border.
``harmonic``
    The discrete Laplace equation on the hole's pixels, the pixels around it
    as boundary values (4-neighbours, across the seam and through the poles):
    continuous at the border, never outside the border's range. Solved by
    conjugate gradients from the pull-push fill (a good start converges in a
    few hundred iterations at 4k).

Both wrap across the u seam and through the poles. The measured choice is
:data:`DEFAULT_METHOD` (``benchmarks/README.md``, "Filling the sky").
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .texture import wrap_pad

__all__ = ["METHODS", "DEFAULT_METHOD", "fill_dome", "pull_push", "harmonic"]

METHODS = ("pullpush", "harmonic")
DEFAULT_METHOD = "pullpush"


def _down(values, weights):
    """One pull step: 2x2 blocks (an odd last row/column wraps or repeats)."""
    h, w = weights.shape
    if h % 2:
        values = np.concatenate([values, values[-1:]], axis=0)
        weights = np.concatenate([weights, weights[-1:]], axis=0)
    if w % 2:
        values = np.concatenate([values, values[:, :1]], axis=1)
        weights = np.concatenate([weights, weights[:, :1]], axis=1)
    H, W = weights.shape
    wv = (values * weights[..., None]).reshape(H // 2, 2, W // 2, 2, -1).sum(axis=(1, 3))
    ws = weights.reshape(H // 2, 2, W // 2, 2).sum(axis=(1, 3))
    with np.errstate(invalid="ignore", divide="ignore"):
        v = np.where(ws[..., None] > 0, wv / np.maximum(ws, 1e-300)[..., None], 0.0)
    return v, np.minimum(ws, 1.0)


def _up(coarse, h, w):
    """Bilinear upsampling of a coarse level to ``(h, w)`` (centres aligned,
    wrapping in columns, through the poles in rows)."""
    ch, cw = coarse.shape[:2]
    p = wrap_pad(coarse, 1)
    y = (np.arange(h) + 0.5) * ch / h - 0.5 + 1
    x = (np.arange(w) + 0.5) * cw / w - 0.5 + 1
    y0 = np.floor(y).astype(np.int64)
    x0 = np.floor(x).astype(np.int64)
    fy = (y - y0)[:, None, None]
    fx = (x - x0)[None, :, None]
    a = p[y0][:, x0]
    b = p[y0][:, x0 + 1]
    c = p[y0 + 1][:, x0]
    d = p[y0 + 1][:, x0 + 1]
    return (1 - fy) * ((1 - fx) * a + fx * b) + fy * ((1 - fx) * c + fx * d)


def pull_push(radiance: np.ndarray, hole: np.ndarray) -> np.ndarray:
    """The pull-push fill (module docstring): ``(H, W, 3)`` float64, equal
    to ``radiance`` outside ``hole``."""
    L = np.asarray(radiance, dtype=np.float64)
    known = ~np.asarray(hole, dtype=bool)
    levels = [(L * known[..., None], known.astype(np.float64))]
    while min(levels[-1][1].shape) > 1 and levels[-1][1].min() < 1.0:
        levels.append(_down(*levels[-1]))
    v, wgt = levels[-1]
    if wgt.min() < 1.0:                     # a hole as large as the coarsest level
        total = wgt.sum()
        mean = (v * wgt[..., None]).sum(axis=(0, 1)) / total if total > 0 else 0.0
        v = wgt[..., None] * v + (1 - wgt[..., None]) * mean
    for lv, lw in reversed(levels[:-1]):
        up = _up(v, *lw.shape)
        v = lw[..., None] * lv + (1 - lw[..., None]) * up
    out = L.copy()
    out[~known] = v[~known]
    return out


def _neighbours(rows, cols, h, w):
    """4-neighbours on the lat-long grid: columns wrap, the row beyond a pole
    is the same row half way round."""
    out = []
    for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1)):
        r, c = rows + dr, (cols + dc) % w
        over = (r < 0) | (r >= h)
        r = np.clip(r, 0, h - 1)
        c = np.where(over, (c + w // 2) % w, c)
        out.append((r, c))
    return out


def harmonic(radiance: np.ndarray, hole: np.ndarray, *, rtol: float = 1e-6,
             maxiter: int = 4000) -> np.ndarray:
    """The harmonic fill (module docstring): ``(H, W, 3)`` float64, equal to
    ``radiance`` outside ``hole``; conjugate gradients to ``rtol`` from the
    pull-push fill."""
    L = np.asarray(radiance, dtype=np.float64)
    m = np.asarray(hole, dtype=bool)
    out = pull_push(L, m)
    h, w = m.shape
    rows, cols = np.nonzero(m)
    n = rows.size
    if n == 0:
        return out
    index = -np.ones((h, w), dtype=np.int64)
    index[rows, cols] = np.arange(n)
    a_r, a_c = [], []
    b = np.zeros((n, 3))
    for r, c in _neighbours(rows, cols, h, w):
        j = index[r, c]
        inside = j >= 0
        a_r.append(np.nonzero(inside)[0])
        a_c.append(j[inside])
        b[~inside] += L[r[~inside], c[~inside]]
    ii = np.concatenate(a_r)
    a = sp.csr_matrix((np.concatenate([-np.ones(ii.size), np.full(n, 4.0)]),
                       (np.concatenate([ii, np.arange(n)]),
                        np.concatenate(a_c + [np.arange(n)]))), shape=(n, n))
    x0 = out[rows, cols]
    for ch in range(3):
        if not np.any(b[:, ch]):
            out[rows, cols, ch] = 0.0
            continue
        x, _ = spla.cg(a, b[:, ch], x0=x0[:, ch], rtol=rtol, maxiter=maxiter)
        out[rows, cols, ch] = x
    return out


def fill_dome(radiance: np.ndarray, hole: np.ndarray, method: str = DEFAULT_METHOD) -> np.ndarray:
    """The dome with its ``hole`` pixels filled in from the pixels around.

    Parameters
    ----------
    radiance : (H, W, 3) ndarray
        The dome's radiance; its values inside ``hole`` are ignored.
    hole : (H, W) bool ndarray
        The pixels to invent.
    method : {'pullpush', 'harmonic'}

    Returns
    -------
    (H, W, 3) float32 ndarray
        ``radiance`` outside ``hole``, non-negative everywhere.
    """
    if method == "pullpush":
        out = pull_push(radiance, hole)
    elif method == "harmonic":
        out = harmonic(radiance, hole)
    else:
        raise ValueError(f"unknown fill method {method!r}; expected one of {', '.join(METHODS)}")
    return np.maximum(out, 0.0).astype(np.float32)
