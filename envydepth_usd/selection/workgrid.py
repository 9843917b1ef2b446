"""The sub-sampled engine's work grid: which fine pixels each cell stands for.

The work grid has the rows of a regular ``hc x wc`` lat-long grid. On a
*regular* grid every row has ``wc`` cells, and toward the poles they shrink
to slivers: at 80 degrees a cell is a sixth of the pitch wide. The kernel
reaches a fixed angle, so a polar cell has up to six times the equator's
neighbours: on the 48 x 96 grid of a 1600 x 800 probe the rows beyond 60
degrees of latitude (13% of the sphere) held 64% of the filter's pairs.

A *reduced* grid (as in the reduced Gaussian grids of numerical weather
prediction) gives row ``a`` fewer cells, ``widths[a] = ceil(wc * min(1,
cos(lat) / REDUCED_CELL_WIDTH))``, ``lat`` the latitude of the row's edge nearer
the equator: a row whose regular cells are narrower than
:data:`REDUCED_CELL_WIDTH` of the pitch gets cells that wide (a little
less, rounded to whole cells); no cell is wider than the pitch. At 1600 x
800 that is 3,800 cells instead of 4,608 and 2.1x fewer cell pairs.

Why 0.6 and not 1 (every cell a pitch wide, 3.5x fewer pairs): the
agreement with the paper's filter. On the 18 layers of
``benchmarks/agreement_exact.py`` (256 x 128), the pixels the
``fine`` engine gets wrong total 1464 on the regular grid, 1471 at 0.6,
1610 at 0.7 and 1964 at 1; the ``fast`` model's 2980 are unchanged at 0.6
and grow at 0.7 and 0.8.

Cell ``j`` of row ``a`` holds the fine pixels of rows ``r`` with ``r * hc //
h == a`` and columns ``c`` with ``c * widths[a] // w == j``; cells are
numbered row by row. Pure numpy.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np

from ..latlong import cap_half_width, row_latitudes

__all__ = ["WorkGrid", "work_grid", "grid_neighbourhood", "regular_neighbourhood",
           "cell_neighbourhood", "clear_caches", "MIN_ROW_CELLS", "REDUCED_CELL_WIDTH"]

#: Fewest cells a reduced row has (the rows at the poles).
MIN_ROW_CELLS = 4
#: Width of a reduced row's cells, as a share of the pitch (at the row's
#: edge nearer the equator; at most this, rounded to whole cells). A row
#: whose regular cells are at least this wide keeps them.
REDUCED_CELL_WIDTH = 0.6


@dataclasses.dataclass(frozen=True, eq=False)
class WorkGrid:
    """Cells of the work grid over an ``h x w`` probe (see the module
    docstring).

    Attributes
    ----------
    h, w : int
        The probe's size.
    hc, wc : int
        Rows of the grid, and cells of its widest row.
    widths : tuple of int
        Cells in each row (``wc`` each on a regular grid).
    """

    h: int
    w: int
    hc: int
    wc: int
    widths: tuple

    @functools.cached_property
    def offsets(self) -> np.ndarray:
        """First cell of each row, and the number of cells: ``(hc + 1,)``."""
        return np.r_[0, np.cumsum(self.widths)].astype(np.int64)

    @property
    def n(self) -> int:
        return int(self.offsets[-1])

    @property
    def regular(self) -> bool:
        return all(x == self.wc for x in self.widths)

    @functools.cached_property
    def _widths(self) -> np.ndarray:
        return np.asarray(self.widths, dtype=np.int64)

    def cell_of(self, rows, cols) -> np.ndarray:
        """Cell of fine pixels (``rows`` and ``cols`` broadcast together)."""
        a = np.asarray(rows) * self.hc // self.h
        return self.offsets[a] + np.asarray(cols) * self._widths[a] // self.w

    @functools.cached_property
    def row_of_cell(self) -> np.ndarray:
        return np.repeat(np.arange(self.hc), self._widths)

    @functools.cached_property
    def col_of_cell(self) -> np.ndarray:
        return np.arange(self.n) - self.offsets[self.row_of_cell]

    def centres(self):
        """Each cell's centre in fine pixel coordinates (row, column), as
        floats: ``(n,)`` each."""
        a = self.row_of_cell
        return (a + 0.5) * self.h / self.hc, (self.col_of_cell + 0.5) * self.w / self._widths[a]

    def centre_pixels(self):
        """The fine pixel nearest each cell's centre, ``(rows, cols)``."""
        cr, cc = self.centres()
        return (np.minimum(cr.astype(np.int64), self.h - 1),
                np.minimum(cc.astype(np.int64), self.w - 1))

    def pixel_counts(self) -> np.ndarray:
        """Fine pixels in each cell, ``(n,)`` float64."""
        rows_per = np.bincount(np.arange(self.h) * self.hc // self.h, minlength=self.hc)
        out = np.empty(self.n)
        for a, na in enumerate(self.widths):
            cols_per = np.bincount(np.arange(self.w) * na // self.w, minlength=na)
            out[self.offsets[a]:self.offsets[a + 1]] = rows_per[a] * cols_per
        return out

    @functools.cached_property
    def of_regular_cell(self) -> np.ndarray:
        """The cell holding the centre of each cell of the regular ``hc x wc``
        grid, ``(hc * wc,)``: what the code that works on the regular grid's
        windows (the last pass's boundary test) reads."""
        a = np.repeat(np.arange(self.hc), self.wc)
        j = np.tile(np.arange(self.wc), self.hc)
        # the regular cell's centre column, in the reduced row's cells
        return self.offsets[a] + ((2 * j + 1) * self._widths[a]) // (2 * self.wc)


def work_grid(h: int, w: int, hc: int, wc: int, reduced: bool = True) -> WorkGrid:
    """The work grid of ``hc`` rows over an ``h x w`` probe, at most ``wc``
    cells a row: reduced toward the poles (see the module docstring) or
    regular."""
    if not reduced:
        return WorkGrid(h, w, hc, wc, (wc,) * hc)
    edge = np.pi * np.arange(hc + 1) / hc - 0.5 * np.pi          # row edges' latitudes
    nearer = np.minimum(np.abs(edge[:-1]), np.abs(edge[1:]))
    nearer[(edge[:-1] < 0) & (edge[1:] > 0)] = 0.0               # a row across the equator
    widths = np.ceil(wc * np.minimum(np.cos(nearer) / REDUCED_CELL_WIDTH, 1.0) - 1e-9).astype(np.int64)
    widths = np.clip(widths, min(MIN_ROW_CELLS, wc), wc)
    widths = np.minimum(widths, widths[::-1])      # the rows mirror about the equator exactly
    return WorkGrid(h, w, hc, wc, tuple(int(x) for x in widths))


def grid_neighbourhood(grid: WorkGrid, radius: float, within: float | None = None):
    """Sparsity pattern of the truncated spatial kernel on ``grid``: CSR
    ``indptr``, ``indices`` and the great-circle distance of each pair of
    cells whose centres are within ``radius`` radians (the cell itself
    included). With ``within`` (at least ``radius``), the pairs are taken
    from that radius's pattern (cached once for both: the filter's
    pattern serves the last pass's narrower one)."""
    if within is None or within <= radius:
        return _grid_neighbourhood(grid.hc, grid.widths, float(radius))
    indptr, indices, dist = _grid_neighbourhood(grid.hc, grid.widths, float(within))
    keep = dist <= radius
    counts = np.add.reduceat(keep, indptr[:-1]) if len(keep) else np.zeros(grid.n, np.int64)
    counts[np.diff(indptr) == 0] = 0                  # (reduceat of an empty row)
    return np.r_[0, np.cumsum(counts)].astype(np.int64), indices[keep], dist[keep]


@functools.lru_cache(maxsize=8)
def _grid_neighbourhood(hc, widths, radius):
    widths = np.asarray(widths, dtype=np.int64)
    offsets = np.r_[0, np.cumsum(widths)]
    lat = row_latitudes(hc)
    sa, ca = np.sin(lat), np.cos(lat)
    counts, parts_b, parts_j, parts_d = [], [], [], []
    top = (hc + 1) // 2
    for a in range(top):          # the rows below the equator mirror those above
        na = int(widths[a])
        lon_a = (np.arange(na) + 0.5) * 2.0 * np.pi / na
        bs = np.nonzero(np.abs(lat - lat[a]) <= radius + 1e-12)[0]
        nb = widths[bs]
        step = 2.0 * np.pi / nb
        half = cap_half_width(lat[a], lat[bs], radius)
        # candidate cells of each row b (axis 0) for each cell of row a
        # (axis 1): centres within the cap's half-width, one more each side
        # for rounding (the distance test below decides)
        lo = np.floor((lon_a[None] - half[:, None]) / step[:, None] - 0.5).astype(np.int64) - 1
        hi = np.ceil((lon_a[None] + half[:, None]) / step[:, None] - 0.5).astype(np.int64) + 1
        cnt = np.minimum(hi - lo + 1, nb[:, None]).ravel()
        rep = np.repeat(np.arange(cnt.size), cnt)                 # (b, i) pair of each candidate
        first = np.cumsum(cnt) - cnt
        bi, i = np.divmod(rep, na)
        j = (lo.ravel()[rep] + np.arange(rep.size) - first[rep]) % nb[bi]
        b = bs[bi]
        dlon = lon_a[i] - (j + 0.5) * step[bi]
        cosd = sa[a] * sa[b] + ca[a] * ca[b] * np.cos(dlon)
        # chord-based angle: accurate for the small distances that matter
        chord = np.sqrt(np.maximum(2.0 - 2.0 * cosd, 0.0))
        ang = 2.0 * np.arcsin(np.minimum(chord / 2.0, 1.0))
        keep = np.flatnonzero(ang <= radius)
        order = keep[np.argsort(i[keep], kind="stable")]            # row a's cells in order
        parts_b.append(b[order])
        parts_j.append(j[order])
        parts_d.append(ang[order])
        counts.append(np.bincount(i[keep], minlength=na))
    for a in range(top, hc):
        m = hc - 1 - a
        parts_b.append(hc - 1 - parts_b[m])
        parts_j.append(parts_j[m])
        parts_d.append(parts_d[m])
        counts.append(counts[m])
    indptr = np.r_[0, np.cumsum(np.concatenate(counts))].astype(np.int64)
    indices = (offsets[np.concatenate(parts_b)] + np.concatenate(parts_j)).astype(np.int32)
    dist = np.concatenate(parts_d)
    for arr in (indptr, indices, dist):
        arr.setflags(write=False)
    return indptr, indices, dist


@functools.lru_cache(maxsize=8)
def regular_neighbourhood(hc, wc, radius):
    """Sparsity pattern of the truncated spatial kernel on an hc x wc
    lat-long grid, in CSR form: ``indptr``, ``indices`` and the great-circle
    distance of each pair, for all pixel pairs whose centres are within
    ``radius`` radians.

    Depends only on the grid (not on the probe), so it is cached. Because
    the grid is symmetric under rotation in longitude, the neighbours of
    pixel (a, c) are those of (a, 0) shifted by c columns: the distances are
    computed once per row, not once per pixel.
    """
    lat = row_latitudes(hc)
    dlon = 2.0 * np.pi / wc
    sa, ca = np.sin(lat), np.cos(lat)
    per_row_b, per_row_off, per_row_d = [], [], []
    for a in range(hc):
        bs = np.nonzero(np.abs(lat - lat[a]) <= radius + 1e-12)[0]
        half = cap_half_width(lat[a], lat[bs], radius)      # at each row it reaches
        m = np.minimum(wc // 2, np.floor(half / dlon).astype(np.int64) + 1)
        cnt = 2 * m + 1
        full = cnt > wc
        cnt = np.where(full, wc, cnt)
        rep = np.repeat(np.arange(bs.size), cnt)
        first = np.cumsum(cnt) - cnt
        off = np.arange(rep.size) - first[rep] - np.where(full, wc // 2, m)[rep]
        b = bs[rep]
        cosd = sa[a] * sa[b] + ca[a] * ca[b] * np.cos(off * dlon)
        # chord-based angle: accurate for the small distances that matter
        chord = np.sqrt(np.maximum(2.0 - 2.0 * cosd, 0.0))
        ang = 2.0 * np.arcsin(np.minimum(chord / 2.0, 1.0))
        keep = ang <= radius
        per_row_b.append(b[keep])
        per_row_off.append(off[keep])
        per_row_d.append(ang[keep])
    counts = np.array([x.size for x in per_row_b])
    indptr = np.concatenate([[0], np.cumsum(np.repeat(counts, wc))])
    cols = np.arange(wc, dtype=np.int32)[:, None]
    indices = np.empty(int(indptr[-1]), dtype=np.int32)
    dist = np.empty(int(indptr[-1]))
    pos = 0
    for b, off, d in zip(per_row_b, per_row_off, per_row_d):
        # column c of the row: (off + c) mod wc, with off reduced once
        # (written in place, int32: np.tile and a modulo per pair were most
        # of the time)
        t = indices[pos:pos + wc * off.size].reshape(wc, off.size)
        np.add(cols, np.mod(off, wc).astype(np.int32)[None, :], out=t)
        t -= np.int32(wc) * (t >= wc)
        t += (b * wc).astype(np.int32)[None, :]
        dist[pos:pos + wc * off.size].reshape(wc, off.size)[:] = d
        pos += wc * off.size
    for arr in (indptr, indices, dist):
        arr.setflags(write=False)
    return indptr, indices, dist


def cell_neighbourhood(grid, radius, within=None):
    """The cells within ``radius`` of each cell of ``grid`` (CSR with
    distances); on a reduced grid taken from the pattern of the larger
    radius ``within`` when given (:func:`grid_neighbourhood`)."""
    if grid.regular:
        return regular_neighbourhood(grid.hc, grid.wc, radius)
    return grid_neighbourhood(grid, radius, within)


def clear_caches():
    """Forget the cached neighbourhoods (a benchmark's cold start)."""
    regular_neighbourhood.cache_clear()
    _grid_neighbourhood.cache_clear()
