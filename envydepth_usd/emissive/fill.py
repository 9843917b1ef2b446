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
``harmonic`` (the default)
    The discrete Laplace equation on the hole's pixels, the pixels around it
    as boundary values (4-neighbours, across the seam and through the poles):
    continuous at the border, never outside the border's range. Solved
    exactly for small holes; a large one at half resolution (recursively),
    upsampled, with the band along its border solved again at full
    resolution (:func:`harmonic`).
``rows``
    Along each row (a constant elevation), the hole's pixels interpolated
    linearly in longitude between the nearest pixels outside it to the left
    and the right, across the u seam; rows wholly inside the hole (a
    floor's cap) along the meridians, through the pole. A sky's radiance
    changes mostly with elevation, which a harmonic fill of a tall hole (a
    facade from the horizon up) bends toward its border's average; along a
    row the fill keeps the sky's own elevation. A harmonic solve over a band
    along the hole's border (:func:`harmonic_seam`) then makes it continuous
    above and below too. O(N) but for the band's solve.
``cross``
    The row interpolation and the same along the meridians (each great
    circle through the poles a cyclic line), blended by the inverse square
    of the angular distance to each line's nearer border pixel: no solve,
    continuous to the nearer border's weight.

Every method wraps across the u seam and through the poles, and stays within
the range of the pixels it reads (no black, no overshoot: each value is a
weighted mean of known pixels; the pull-push's too).

What the fill reads
-------------------
:func:`fill_dome` reads the pixels ``known`` (default: all outside the
hole) beyond ``margin`` pixels of the hole. A local layer's selection stops
short of its surface's blurred edge, whose pixels mix the surface into the
sky; read as the sky's border they tint the whole fill (the sunlit facade's
hole comes out too bright, the shaded one's too dark). On the canyon at
512x256, ``rows`` errs by 65 % reading every pixel outside the hole and by
6.7 % reading the sky layer's beyond a pixel's margin (``harmonic``: 31 and
7.6 %): the row interpolation takes each row's two nearest pixels, so it is
the most sensitive to what it reads. The emissive representation passes the
distant layers' pixels as ``known`` and the default margin of a pixel.

The measured choice
-------------------
``benchmarks/bench_fill.py`` scores the methods (with scikit-image's
``inpaint_biharmonic``) against the synthetic street canyon's sky behind its
facades and against real skies behind facade-shaped holes; the figures are
in ``benchmarks/README.md`` ("Filling the sky"). ``harmonic`` is the
default: at most 1.3 points from the best method on every case (``rows``:
6.7 % against its 7.7 % on the canyon, whose sky is a function of elevation
alone; but 6.9 % against its 3.2 % on ``sunrise``), the least sensitive to
what it reads, and it spreads a bright feature at the border (the sun's
halo) as a soft glow where ``rows`` draws a streak along the row; 0.2 s at
1600x800. ``cross`` bends the zenith's blue down into a floor's cap;
``pullpush`` errs more on every case; ``biharmonic`` (no maximum principle)
errs 18.7 % on the canyon and is several times slower. A row-median elevation
profile plus a harmonic residual was tried and dropped: 2.5 % on the
canyon, 15 to 40 % on the real skies, which change with azimuth too, and a
step at the hole's top edge.
"""

from __future__ import annotations

import numba
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy import ndimage

from ..latlong import grid_neighbours
from .texture import wrap_pad

__all__ = ["METHODS", "DEFAULT_METHOD", "DEFAULT_MARGIN", "fill_dome", "pull_push", "harmonic",
           "rows_fill", "cross_fill", "grow",
           "seam_band", "harmonic_seam", "seam_width"]

METHODS = ("pullpush", "harmonic", "rows", "cross")
DEFAULT_METHOD = "harmonic"
#: Pixels around the hole the fill does not read by default: the blurred
#: edge a layer's selection leaves out (``benchmarks/README.md``).
DEFAULT_MARGIN = 1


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
    wrapping in columns, through the poles in rows); separable, rows first."""
    ch, cw = coarse.shape[:2]
    p = wrap_pad(coarse, 1)
    y = (np.arange(h) + 0.5) * ch / h + 0.5
    x = (np.arange(w) + 0.5) * cw / w + 0.5
    y0 = np.floor(y).astype(np.int64)
    x0 = np.floor(x).astype(np.int64)
    fy = (y - y0)[:, None, None]
    fx = (x - x0)[None, :, None]
    rows = (1 - fy) * p[y0] + fy * p[y0 + 1]
    return (1 - fx) * rows[:, x0] + fx * rows[:, x0 + 1]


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


#: Holes of at most this many pixels are solved directly (sparse LU); larger
#: ones at half resolution (recursively), upsampled, and solved again
#: directly over a band along their border (:func:`harmonic`).
DIRECT_MAX = 40_000


def _laplace_system(L, rows, cols, h, w):
    """The 5-point Laplace system on the hole pixels ``(rows, cols)``: the
    matrix (4 on the diagonal, -1 a hole neighbour) and the right-hand side
    (the sum of the known neighbours' radiance), ``(n, 3)``."""
    n = rows.size
    index = -np.ones((h, w), dtype=np.int64)
    index[rows, cols] = np.arange(n)
    a_r, a_c = [], []
    b = np.zeros((n, 3))
    for r, c in grid_neighbours(rows, cols, h, w):
        j = index[r, c]
        inside = j >= 0
        a_r.append(np.nonzero(inside)[0])
        a_c.append(j[inside])
        b[~inside] += L[r[~inside], c[~inside]]
    ii = np.concatenate(a_r)
    a = sp.csr_matrix((np.concatenate([-np.ones(ii.size), np.full(n, 4.0)]),
                       (np.concatenate([ii, np.arange(n)]),
                        np.concatenate(a_c + [np.arange(n)]))), shape=(n, n))
    return a, b


def _direct(L, m):
    """``L`` with the pixels ``m`` replaced by the harmonic fill from the
    pixels around them (a sparse LU solve)."""
    out = np.array(L, dtype=np.float64)
    _solve_into(out, m)
    return out


def _solve_into(out, m):
    """:func:`_direct` in place on ``out`` (float64)."""
    h, w = m.shape
    rows, cols = np.nonzero(m)
    if rows.size == 0:
        return
    a, b = _laplace_system(out, rows, cols, h, w)
    solve = spla.factorized(a.tocsc())
    for ch in range(3):
        out[rows, cols, ch] = solve(b[:, ch]) if np.any(b[:, ch]) else 0.0


def harmonic(radiance: np.ndarray, hole: np.ndarray) -> np.ndarray:
    """The harmonic fill (module docstring): ``(H, W, 3)`` float64, equal to
    ``radiance`` outside ``hole``.

    A hole of up to :data:`DIRECT_MAX` pixels is solved exactly. A larger
    one is filled at half resolution (recursively), upsampled bilinearly,
    and its band of :func:`seam_width` pixels along the border solved again
    at full resolution between the border and the upsampled rest: harmonic
    to the coarse level's resolution inside, exact at the border (where the
    border's detail is), in a few direct solves of bands. The steps
    between the solves (the pull to the coarse level, the bilinear push back
    into the hole, the band) are compiled loops over the hole that compute
    bit for bit what their numpy statement computed
    (``tests/reference_emissive.py``); the sparse LU factorisation of the
    bands is most of the time left (at 4096x2048, a band of 330,000 pixels).
    """
    L = np.asarray(radiance)
    # float32 or float64, C-contiguous: the compiled pull's two signatures
    L = np.ascontiguousarray(L, dtype=L.dtype if L.dtype in (np.float32, np.float64)
                             else np.float64)
    m = np.ascontiguousarray(hole, dtype=bool)
    h, w = m.shape
    n = int(np.count_nonzero(m))
    if n == 0:
        return np.array(L, dtype=np.float64)
    if n == h * w:                          # no border: nothing to continue
        return np.zeros(L.shape)
    if n <= DIRECT_MAX or min(h, w) < 16:
        return _direct(L, m)
    # _down and _up as compiled loops: the same sums in the same order, the
    # bilinear reads only at the hole's pixels (no full-size temporaries)
    lc, hc = _pull(L, m)
    coarse = harmonic(lc, hc)
    out = np.array(L, dtype=np.float64)
    _push(out, m, wrap_pad(coarse, 1), coarse.shape[0], coarse.shape[1])
    _solve_into(out, seam_band(m, seam_width(h)))
    return out


@numba.njit(cache=True, nogil=True)
def _pull(L, hole):
    """:func:`_down` of ``(L * known, known)`` (``known = ~hole``) for the
    harmonic fill: the coarse values and the coarse hole (blocks without a
    known pixel). Each block's sums in numpy's order for the same reshaped
    sum, so the values are bitwise :func:`_down`'s."""
    h, w = hole.shape
    hc, wc = (h + 1) // 2, (w + 1) // 2
    v = np.zeros((hc, wc, 3))
    hole_c = np.zeros((hc, wc), dtype=np.bool_)
    for i in range(hc):
        r0 = 2 * i
        r1 = min(r0 + 1, h - 1)             # an odd last row repeats
        for j in range(wc):
            c0 = 2 * j
            c1 = c0 + 1 if c0 + 1 < w else 0     # an odd last column wraps
            k00 = 0.0 if hole[r0, c0] else 1.0
            k01 = 0.0 if hole[r0, c1] else 1.0
            k10 = 0.0 if hole[r1, c0] else 1.0
            k11 = 0.0 if hole[r1, c1] else 1.0
            ws = (k00 + k01) + (k10 + k11)
            if ws == 0.0:
                hole_c[i, j] = True
                continue
            for ch in range(3):
                # (L * known) * known, as _down weights the premultiplied values
                wv = (((np.float64(L[r0, c0, ch]) * k00) * k00
                       + (np.float64(L[r0, c1, ch]) * k01) * k01)
                      + (np.float64(L[r1, c0, ch]) * k10) * k10) \
                    + (np.float64(L[r1, c1, ch]) * k11) * k11
                v[i, j, ch] = wv / max(ws, 1e-300)
    return v, hole_c


@numba.njit(cache=True, nogil=True)
def _push(out, hole, padded, ch, cw):
    """``out`` at the ``hole`` pixels set to :func:`_up`'s bilinear reads
    of the coarse level (``padded``: it through :func:`wrap_pad` by one
    pixel, ``(ch + 2, cw + 2, 3)``), the same products in the same order."""
    h, w = hole.shape
    for r in range(h):
        y = (r + 0.5) * ch / h + 0.5
        y0 = int(np.floor(y))
        fy = y - y0
        for c in range(w):
            if not hole[r, c]:
                continue
            x = (c + 0.5) * cw / w + 0.5
            x0 = int(np.floor(x))
            fx = x - x0
            for k in range(3):
                left = (1 - fy) * padded[y0, x0, k] + fy * padded[y0 + 1, x0, k]
                right = (1 - fy) * padded[y0, x0 + 1, k] + fy * padded[y0 + 1, x0 + 1, k]
                out[r, c, k] = (1 - fx) * left + fx * right


def seam_band(hole: np.ndarray, width: int) -> np.ndarray:
    """The hole's pixels within ``width`` pixels (Euclidean, across the seam
    and through the poles) of a pixel outside it."""
    m = np.ascontiguousarray(hole, dtype=bool)
    h, w = m.shape
    width = int(width)
    k = min(width + 1, h)
    pm = wrap_pad(m, k)
    band = np.zeros((h, w), dtype=bool)
    _band(m, pm, k, min(k, w), width, band)
    return band


@numba.njit(cache=True, nogil=True)
def _band(m, pm, kh, kw, width, band):
    """:func:`seam_band` given the hole ``m`` padded by ``(kh, kw)``
    (``pm``): a hole pixel is in when a pixel outside lies within
    ``width`` (Euclidean). Per column, the nearest outside pixel up or down;
    then along the row, only where a running count finds one in the square
    of side ``2 width + 1``."""
    h, w = m.shape
    ph, pw = pm.shape
    far = width + 1
    # vertical distance to the nearest outside pixel of each padded column
    # from each row, capped at width + 1
    vd = np.full((h, pw), far, dtype=np.int64)
    last = np.full(pw, -10 * far, dtype=np.int64)
    for pr in range(ph):
        r = pr - kh
        for pc in range(pw):
            if not pm[pr, pc]:
                last[pc] = pr
            if 0 <= r < h:
                vd[r, pc] = min(pr - last[pc], far)
    last[:] = 10 * ph + 10 * far
    for pr in range(ph - 1, -1, -1):
        r = pr - kh
        for pc in range(pw):
            if not pm[pr, pc]:
                last[pc] = pr
            if 0 <= r < h:
                vd[r, pc] = min(vd[r, pc], last[pc] - pr)
    w2 = width * width
    for r in range(h):
        # run: columns with an outside pixel within width rows, near column c
        run = 0
        for pc in range(max(kw - width, 0), min(kw + width + 1, pw)):
            run += vd[r, pc] <= width
        for c in range(w):
            if c > 0:
                pa, ps = c + kw + width, c + kw - width - 1
                if pa < pw:
                    run += vd[r, pa] <= width
                if ps >= 0:
                    run -= vd[r, ps] <= width
            if run == 0 or not m[r, c]:
                continue
            for dc in range(width + 1):
                if dc * dc > w2:
                    break
                for pc in (c + kw - dc, c + kw + dc):
                    if 0 <= pc < pw and vd[r, pc] * vd[r, pc] + dc * dc <= w2:
                        band[r, c] = True
                        break
                if band[r, c]:
                    break


def harmonic_seam(filled: np.ndarray, hole: np.ndarray, width: int) -> np.ndarray:
    """``filled`` with the hole's pixels near its border (:func:`seam_band`)
    solved again as a harmonic fill between the border and the rest of the
    fill: continuous at the border as the harmonic fill is, at the cost of
    a band's direct solve."""
    return _direct(filled, seam_band(hole, width))


def seam_width(height: int) -> int:
    """The default :func:`harmonic_seam` band: 4 pixels, or 1/128 of the
    rows (16 at 4096x2048)."""
    return max(4, int(height) // 128)


def _line_interpolation(L, hole):
    """Along axis 1, cyclically, each hole pixel linearly interpolated
    between the nearest pixels outside the hole before and after it.

    Returns the image (``L`` outside the hole), the distance in pixels to
    the nearer of the two (inf on a line wholly in the hole) and the mask of
    those lines' pixels.
    """
    known = ~hole
    h, w = known.shape
    big = np.iinfo(np.int64).max // 4
    here = np.arange(w)[None, :]
    col = np.arange(3 * w) - w                 # the line three times: it wraps
    k3 = np.tile(known, (1, 3))
    prev = np.maximum.accumulate(np.where(k3, col, -big), axis=1)[:, w:2 * w]
    nxt = np.minimum.accumulate(np.where(k3, col, big)[:, ::-1], axis=1)[:, ::-1][:, w:2 * w]
    reach = (prev > -big) & (nxt < big)
    prev = np.where(reach, prev, here)
    nxt = np.where(reach, nxt, here)
    span = np.maximum(nxt - prev, 1)
    f = ((here - prev) / span)[..., None]
    rows = np.arange(h)[:, None]
    out = (1 - f) * L[rows, prev % w] + f * L[rows, nxt % w]
    out[known] = L[known]
    dist = np.where(reach, np.minimum(here - prev, nxt - here), np.inf).astype(np.float64)
    return out, dist, ~reach


def _meridians(img):
    """``(H, W, ...)`` -> ``(W / 2, 2 H, ...)``: each great circle through
    the poles as one cyclic line, column ``c`` down and column ``c + W / 2``
    back up."""
    h, w = img.shape[:2]
    half = w // 2
    line = np.concatenate([img[:, :half], img[::-1, half:]], axis=0)
    return np.swapaxes(line, 0, 1)


def _from_meridians(line, h):
    """The inverse of :func:`_meridians`."""
    line = np.swapaxes(line, 0, 1)
    return np.concatenate([line[:h], line[h:][::-1]], axis=1)


def cross_fill(radiance: np.ndarray, hole: np.ndarray) -> np.ndarray:
    """The ``cross`` fill (module docstring): ``(H, W, 3)`` float64, equal
    to ``radiance`` outside ``hole``."""
    L = np.asarray(radiance, dtype=np.float64)
    m = np.asarray(hole, dtype=bool)
    h, w = m.shape
    along, d_row, _ = _line_interpolation(L, m)
    if w % 2:                                   # no meridian circles: rows alone
        return np.where(np.isfinite(d_row)[..., None], along, pull_push(L, m))
    down, d_col, _ = _line_interpolation(_meridians(L), _meridians(m))
    down, d_col = _from_meridians(down, h), _from_meridians(d_col, h)
    # angular distances: a row's pixel spans 2 pi cos(latitude) / W, a
    # column's pi / H; weights 1 / d^2, so the nearer border's line wins
    lat = np.pi / 2 - np.pi * (np.arange(h) + 0.5) / h
    a_row = np.maximum(d_row * (2 * np.pi / w) * np.cos(lat)[:, None], 1e-12)
    a_col = d_col * (np.pi / h)
    w_row = np.where(np.isfinite(a_row), 1.0 / a_row ** 2, 0.0)
    w_col = np.where(np.isfinite(a_col), 1.0 / np.maximum(a_col, 1e-12) ** 2, 0.0)
    total = w_row + w_col
    with np.errstate(invalid="ignore", divide="ignore"):
        out = (w_row[..., None] * along + w_col[..., None] * down) / total[..., None]
    none = m & (total == 0)
    if none.any():                              # reached by no line
        out[none] = pull_push(L, m)[none]
    out[~m] = L[~m]
    return out


def rows_fill(radiance: np.ndarray, hole: np.ndarray) -> np.ndarray:
    """The ``rows`` fill (module docstring): ``(H, W, 3)`` float64, equal to
    ``radiance`` outside ``hole``."""
    L = np.asarray(radiance, dtype=np.float64)
    m = np.asarray(hole, dtype=bool)
    out, _, left = _line_interpolation(L, m)
    left &= m
    if left.any():
        # rows wholly in the hole: from the meridians (through the poles)
        down, _, _ = _line_interpolation(_meridians(out), _meridians(left))
        out[left] = _from_meridians(down, m.shape[0])[left]
    return harmonic_seam(out, m, seam_width(L.shape[0]))


def grow(mask: np.ndarray, k: int) -> np.ndarray:
    """``mask`` grown by ``k`` pixels (8-neighbours, across the seam and
    through the poles)."""
    m = np.asarray(mask, dtype=bool)
    if k <= 0:
        return m.copy()
    h, w = m.shape
    p = ndimage.binary_dilation(wrap_pad(m, k), structure=np.ones((3, 3), bool), iterations=k)
    kh, kw = min(k, h), min(k, w)
    return p[kh:kh + h, kw:kw + w]


def fill_dome(radiance: np.ndarray, hole: np.ndarray, method: str = DEFAULT_METHOD,
              margin: int = DEFAULT_MARGIN, known: np.ndarray | None = None) -> np.ndarray:
    """The dome with its ``hole`` pixels filled in from the pixels around.

    Parameters
    ----------
    radiance : (H, W, 3) ndarray
        The dome's radiance; its values inside ``hole`` are ignored.
    hole : (H, W) bool ndarray
        The pixels to invent.
    method : {'pullpush', 'harmonic', 'rows'}
    margin : int
        Pixels around the hole that the fill does not read (they keep their
        own radiance).
    known : (H, W) bool ndarray, optional
        The pixels the fill may read (default: all outside ``hole``); the
        others outside ``hole`` keep their radiance but are solved for like
        the hole. :func:`~.representation.emissive_representation` passes
        the distant layers' pixels: a local layer's selection stops short
        of its surface's blurred edge, whose pixels, unowned, mix the
        surface's radiance into the sky's; read as the sky's border they
        would tint the whole fill.

    Returns
    -------
    (H, W, 3) float32 ndarray
        ``radiance`` outside ``hole``, non-negative everywhere.
    """
    m = np.asarray(hole, dtype=bool)
    grown = grow(m, int(margin))
    if known is not None:
        grown |= ~np.asarray(known, dtype=bool)
    if grown.all():                         # nothing to read: the hole's own border
        grown = m
    if method == "pullpush":
        out = pull_push(radiance, grown)
    elif method == "harmonic":
        out = harmonic(radiance, grown)
    elif method == "rows":
        out = rows_fill(radiance, grown)
    elif method == "cross":
        out = cross_fill(radiance, grown)
    else:
        raise ValueError(f"unknown fill method {method!r}; expected one of {', '.join(METHODS)}")
    np.copyto(out, radiance, where=~m[..., None])
    return np.maximum(out, 0.0, out=out).astype(np.float32)

