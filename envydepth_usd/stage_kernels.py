"""The output stage's per-VPL loops, compiled (numba): no pxr here.

* The proxy mesh's quads (:func:`proxy_quads`, which
  :func:`.usd.geometry.proxy_faces` runs). Written with numpy they took a
  tenth of a second of a 1600x800 room's write (an index map of the pixels'
  rows, its shifted copy, four masks, a dozen gathers per chunk of quads).
  :func:`quad_corners` finds them in one pass over that index map, in
  numpy's order (row by row, column by column), and
  :func:`normals_and_sums` computes each quad's normal and the sum of its
  corners with numpy's operations in numpy's order (the same bits); the dot
  product that decides a quad's winding stays numpy's ``einsum`` (its sums
  are not sequential), so the windings are numpy's, and
  :func:`reverse_flipped` reverses the quads they flip.
* The VPL points' widths (:func:`vpl_widths`) and the extents
  (:func:`padded_bounds`): one pass each where numpy made a temporary per
  operation, the same operations in the same order. An extent bound that
  comes out zero is numpy's own (its SIMD minimum may keep either sign).

Compiled once per install (``cache=True``, :mod:`.selection.warmup`);
``nogil``: the writer may author beside other work on another thread
(tests/test_stage_kernels.py compares everything with numpy's).
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["proxy_quads", "quad_corners", "normals_and_sums", "reverse_flipped",
           "vpl_widths", "padded_bounds"]


@numba.njit(cache=True, nogil=True)
def quad_corners(pixels, height, width):
    """(F, 4) int32 vertex indices ``(r, c), (r, c+1), (r+1, c+1), (r+1, c)``
    of each 2 x 2 block of pixels all present, columns wrapping when
    ``width > 2``; ``pixels``: (N, 2) each VPL's (row, column), no pixel twice."""
    n = pixels.shape[0]
    top = height
    bottom = -1
    for k in range(n):
        top = min(top, pixels[k, 0])
        bottom = max(bottom, pixels[k, 0])
    ncols = width if width > 2 else width - 1      # wrap only when it adds a block
    if n == 0 or ncols <= 0 or bottom <= top:
        return np.zeros((0, 4), dtype=np.int32)
    band = bottom - top + 1
    index = np.full((band, width), -1, dtype=np.int32)
    for k in range(n):
        index[pixels[k, 0] - top, pixels[k, 1]] = k
    count = 0
    for r in range(band - 1):
        for c in range(ncols):
            c1 = c + 1 if c + 1 < width else 0
            if (index[r, c] >= 0 and index[r, c1] >= 0 and index[r + 1, c1] >= 0
                    and index[r + 1, c] >= 0):
                count += 1
    quads = np.empty((count, 4), dtype=np.int32)
    f = 0
    for r in range(band - 1):
        for c in range(ncols):
            c1 = c + 1 if c + 1 < width else 0
            a, b = index[r, c], index[r, c1]
            cc, d = index[r + 1, c1], index[r + 1, c]
            if a >= 0 and b >= 0 and cc >= 0 and d >= 0:
                quads[f, 0] = a
                quads[f, 1] = b
                quads[f, 2] = cc
                quads[f, 3] = d
                f += 1
    return quads


@numba.njit(cache=True, nogil=True)
def normals_and_sums(quads, positions, lo, hi, normal, total):
    """For the quads ``lo:hi``, into rows ``0:hi-lo`` of ``normal`` and
    ``total``: ``(p2 - p0) x (p3 - p1)`` (``np.cross``'s operations) and
    ``((p0 + p1) + p2) + p3``."""
    for q in range(lo, hi):
        i0, i1, i2, i3 = quads[q, 0], quads[q, 1], quads[q, 2], quads[q, 3]
        e0 = positions[i2, 0] - positions[i0, 0]
        e1 = positions[i2, 1] - positions[i0, 1]
        e2 = positions[i2, 2] - positions[i0, 2]
        f0 = positions[i3, 0] - positions[i1, 0]
        f1 = positions[i3, 1] - positions[i1, 1]
        f2 = positions[i3, 2] - positions[i1, 2]
        j = q - lo
        normal[j, 0] = e1 * f2 - e2 * f1
        normal[j, 1] = e2 * f0 - e0 * f2
        normal[j, 2] = e0 * f1 - e1 * f0
        for k in range(3):
            total[j, k] = ((positions[i0, k] + positions[i1, k]) + positions[i2, k]) \
                + positions[i3, k]


@numba.njit(cache=True, nogil=True)
def reverse_flipped(quads, flip):
    """Reverse, in place, the corners of the quads where ``flip``."""
    for q in range(quads.shape[0]):
        if flip[q]:
            a, b = quads[q, 0], quads[q, 1]
            quads[q, 0], quads[q, 1] = quads[q, 3], quads[q, 2]
            quads[q, 2], quads[q, 3] = b, a


def proxy_quads(pixels, positions, shape) -> np.ndarray:
    """:func:`envydepth_usd.usd.geometry.proxy_faces` (its parameters and
    result): the quads over a layer's pixels, each wound so that its
    right-handed normal points toward the origin."""
    height, width = int(shape[0]), int(shape[1])
    pixels = np.asarray(pixels, dtype=np.int64).reshape(-1, 2)
    positions = np.ascontiguousarray(positions, dtype=np.float64).reshape(-1, 3)
    if len(pixels) == 0 or height < 2:
        return np.zeros((0, 4), dtype=np.int32)
    quads = quad_corners(np.ascontiguousarray(pixels), height, width)
    if len(quads) == 0:
        return quads
    # Flip where the normal (p2 - p0) x (p3 - p1) faces away from the origin (n . sum p_k > 0):
    # np.cross's and the sum's operations in order (compiled), numpy's einsum for the dot
    # product (so the same flips), in chunks that stay in cache.
    chunk = 1 << 15
    normal, total = np.empty((chunk, 3)), np.empty((chunk, 3))
    flip = np.empty(len(quads), dtype=bool)
    for lo in range(0, len(quads), chunk):
        hi = min(lo + chunk, len(quads))
        normals_and_sums(quads, positions, lo, hi, normal, total)
        flip[lo:hi] = np.einsum("ij,ij->i", normal[:hi - lo], total[:hi - lo]) > 0
    reverse_flipped(quads, flip)
    return quads


@numba.njit(cache=True, nogil=True, error_model="numpy")
def vpl_widths(positions, dot, solid_angle):
    """Each VPL's disc diameter ``sqrt(4 A / pi)``, ``A = dOmega d^2 /
    max(cos, 1e-6)``, ``d = |p|``, ``cos = -dot / d`` (NaN as 0, infinities
    as the largest floats: ``np.nan_to_num``); ``dot`` is ``n . p``."""
    n = positions.shape[0]
    widths = np.empty(n)
    big = np.finfo(np.float64).max
    for i in range(n):
        x, y, z = positions[i, 0], positions[i, 1], positions[i, 2]
        d = np.sqrt((x * x + y * y) + z * z)
        c = -dot[i] / d
        if c != c:
            c = 0.0
        elif c == np.inf:
            c = big
        elif c == -np.inf:
            c = -big
        if not (c > 1e-6):
            c = 1e-6
        area = solid_angle[i] * d * d / c
        widths[i] = np.sqrt(4.0 * area / np.pi)
    return widths


@numba.njit(cache=True, nogil=True)
def _bounds(positions, pad, padded):
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    nan = np.zeros(3, dtype=np.bool_)
    for i in range(positions.shape[0]):
        r = pad[i] if padded else 0.0
        for k in range(3):
            a = positions[i, k] - r if padded else positions[i, k]
            b = positions[i, k] + r if padded else positions[i, k]
            if a != a or b != b:
                nan[k] = True
            if a < lo[k]:
                lo[k] = a
            if b > hi[k]:
                hi[k] = b
    for k in range(3):
        if nan[k]:
            lo[k] = np.nan
            hi[k] = np.nan
    return lo, hi


def padded_bounds(positions, pad=None):
    """Per axis, ``(x - pad).min()`` and ``(x + pad).max()`` of (N, 3)
    ``positions`` (N >= 1), numpy's values: ``(lo, hi)`` lists."""
    positions = np.ascontiguousarray(positions, dtype=np.float64)
    padded = pad is not None
    pad_ = np.ascontiguousarray(pad, dtype=np.float64) if padded else np.zeros(0)
    lo, hi = _bounds(positions, pad_, padded)
    lo, hi = lo.tolist(), hi.tolist()
    for k in range(3):
        if lo[k] == 0.0 or hi[k] == 0.0:         # the sign of a zero: numpy's
            x = positions[:, k]
            lo[k] = (x if pad is None else x - pad_).min()
            hi[k] = (x if pad is None else x + pad_).max()
    return lo, hi
