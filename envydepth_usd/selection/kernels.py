"""Compiled loops of the selection engine (numba).

Only what measured to matter is here (benchmarks/README.md):

* the per-pair weights of the work operator
  (:func:`.operator.work_operator`), a few million node pairs a probe,
  which numpy evaluated in some fifty passes over arrays of that size
  (0.93 s for the fine node model at 1600x800; these loops and numpy's
  exponential: 0.22 s). The numpy statement of the maths is the tests'
  reference (``tests/reference_selection.py``);
* the nearest-node searches of :func:`.nodes.cell_nodes` (a pixel against
  its cell's few samples: numpy's per-node passes over every pixel took 85
  of its 230 ms at 1600x800);
* the Krylov passes' tridiagonal power sum (:func:`.passes.lanczos_sum`:
  microseconds, where a dense eigendecomposition took a millisecond a
  check);
* the session preview's upsampling (:func:`.upsampling.upsample_binary`),
  bit for bit numpy's float32 sums.

The kernels are serial and release the GIL; the caller splits the rows over
its own threads (so any numba threading layer will do, and the GUI's worker
threads may call them concurrently). Compiled once per install
(``cache=True``): the set-up runs :func:`.warmup.warm_up` (``python -m
envydepth_usd.selection.warmup``), so that the first selection does not
wait for it.
"""

from __future__ import annotations

import math

import numba
import numpy as np

#: Range models of :func:`pair_weights`.
RANGE_PLAIN, RANGE_EXPECTED, RANGE_GREY_TWO_POINT = 0, 1, 2


#: Exponentials a pair needs, per range model (see :func:`pair_exponents`).
EXPONENTS = (1, 1, 4)


@numba.njit(cache=True, nogil=True, inline="always")
def _exponents(kind, g, var, i, j, sigma_r, spatial, out, q):
    """The exponents of the weight of nodes ``i`` and ``j`` into ``out[q]``
    (their exponentials summed, times the returned factor, are the range
    weight times ``exp(spatial)``)."""
    nch = g.shape[1]
    d2 = 0.0
    along = 0.0
    for c in range(nch):
        t = g[i, c] - g[j, c]
        d2 += t * t
        along += t
    if kind == RANGE_PLAIN:
        out[q, 0] = spatial - d2 / sigma_r
        return 1.0
    if kind == RANGE_EXPECTED:
        den = sigma_r + 2.0 * (var[i, 0] + var[j, 0])
        out[q, 0] = spatial - d2 / den
        return math.pow(sigma_r / den, 0.5 * nch)
    # grey axis: two points at mean +- sd along it (var[:, 2] holds the
    # deviation), normal across it
    along /= math.sqrt(nch)
    dc = sigma_r + 2.0 * (var[i, 1] + var[j, 1])
    e = spatial - max(d2 - along * along, 0.0) / dc
    a = abs(along)
    x1 = var[i, 2] + var[j, 2]
    x2 = abs(var[i, 2] - var[j, 2])
    inv = -1.0 / sigma_r
    out[q, 0] = e + (a + x1) * (a + x1) * inv
    out[q, 1] = e + (a - x1) * (a - x1) * inv
    out[q, 2] = e + (a + x2) * (a + x2) * inv
    out[q, 3] = e + (a - x2) * (a - x2) * inv
    if nch == 3:
        return 0.25 * (sigma_r / dc)
    return 0.25 * math.pow(sigma_r / dc, 0.5 * (nch - 1))


@numba.njit(cache=True, nogil=True)
def cell_rows(lo, hi, nodes_of_cell, cell_ptr, cell_idx, cell_dist, s_eff, row_ptr, cols,
              spatial):
    """Cells ``lo:hi``: the row every node of the cell shares, every node of
    each neighbouring cell (first nodes in the cells' pattern order, then
    second nodes, and so on), from ``row_ptr[c]`` into ``cols``, with the
    spatial exponent ``-Delta^2 / s_eff`` of the two cells."""
    ranks = nodes_of_cell.shape[1]
    for c in range(lo, hi):
        pos = row_ptr[c]
        for r in range(ranks):
            for t in range(cell_ptr[c], cell_ptr[c + 1]):
                j = nodes_of_cell[cell_idx[t], r]
                if j >= 0:
                    d = cell_dist[t]
                    cols[pos] = j
                    spatial[pos] = -d * d / s_eff
                    pos += 1


@numba.njit(cache=True, nogil=True)
def pair_exponents(lo, hi, cell_of_node, cell_row_ptr, cell_cols, cell_spatial, row_ptr,
                   kind, g, var, sigma_r, cols, exponents, factor):
    """Rows ``lo:hi`` of the node pairs (node ``i``'s row is its cell's,
    :func:`cell_rows`), written from ``row_ptr[i]`` into ``cols``, and each
    pair's exponents and factor (range times spatial weight = factor times
    the sum of the exponentials) from ``exponents[0]`` on, for numpy to
    exponentiate (its exponential is vectorised; a compiled loop's is
    not)."""
    base = row_ptr[lo]
    if kind == RANGE_GREY_TWO_POINT and g.shape[1] == 3:
        # the RGB guide's case, written out (a third of the general loop's time)
        inv = -1.0 / sigma_r
        root = 1.0 / math.sqrt(3.0)
        for i in range(lo, hi):
            c = cell_of_node[i]
            q = row_ptr[i] - base
            g0, g1, g2 = g[i, 0], g[i, 1], g[i, 2]
            vi, si = var[i, 1], var[i, 2]
            for p in range(cell_row_ptr[c], cell_row_ptr[c + 1]):
                j = cell_cols[p]
                t0 = g0 - g[j, 0]
                t1 = g1 - g[j, 1]
                t2 = g2 - g[j, 2]
                d2 = t0 * t0 + t1 * t1 + t2 * t2
                along = (t0 + t1 + t2) * root
                dc = sigma_r + 2.0 * (vi + var[j, 1])
                e = cell_spatial[p] - max(d2 - along * along, 0.0) / dc
                a = abs(along)
                sj = var[j, 2]
                x1 = si + sj
                x2 = abs(si - sj)
                exponents[q, 0] = e + (a + x1) * (a + x1) * inv
                exponents[q, 1] = e + (a - x1) * (a - x1) * inv
                exponents[q, 2] = e + (a + x2) * (a + x2) * inv
                exponents[q, 3] = e + (a - x2) * (a - x2) * inv
                factor[q] = 0.25 * sigma_r / dc
                cols[q + base] = j
                q += 1
        return
    for i in range(lo, hi):
        c = cell_of_node[i]
        q = row_ptr[i] - base
        for p in range(cell_row_ptr[c], cell_row_ptr[c + 1]):
            j = cell_cols[p]
            cols[q + base] = j
            factor[q] = _exponents(kind, g, var, i, j, sigma_r, cell_spatial[p], exponents, q)
            q += 1


@numba.njit(cache=True, nogil=True)
def pair_weights(lo, hi, row_ptr, cols, exponentials, factor, mass, raw, rowsum):
    """Rows ``lo:hi``: ``raw`` (the pair weights) from the exponentials of
    :func:`pair_exponents`, and ``rowsum[i] = sum_j raw_ij mass_j``."""
    base = row_ptr[lo]
    m = exponentials.shape[1]
    for i in range(lo, hi):
        total = 0.0
        for p in range(row_ptr[i], row_ptr[i + 1]):
            s = 0.0
            for e in range(m):
                s += exponentials[p - base, e]
            w = factor[p - base] * s
            raw[p] = w
            total += w * mass[cols[p]]
        rowsum[i] = total


@numba.njit(cache=True, nogil=True)
def prune_counts(lo, hi, row_ptr, cols, raw, mass, rowsum, prune, kept, kept_sum):
    """How many pairs of rows ``lo:hi`` survive pruning, and their weight.

    A pair is kept when the geometric mean of its two row-normalised
    weights, ``raw_ij sqrt(m_i m_j / (d_i d_j))``, is at least ``prune``:
    the same test both ways, so the kept pattern stays symmetric."""
    for i in range(lo, hi):
        si = math.sqrt(mass[i] / rowsum[i])
        n = 0
        total = 0.0
        for p in range(row_ptr[i], row_ptr[i + 1]):
            j = cols[p]
            if raw[p] * si * math.sqrt(mass[j] / rowsum[j]) >= prune:
                n += 1
                total += raw[p] * mass[j]
        kept[i] = n
        kept_sum[i] = total


@numba.njit(cache=True, nogil=True)
def prune_write(lo, hi, row_ptr, cols, raw, mass, rowsum, prune, kept_sum, indptr,
                indices, data):
    """Rows ``lo:hi`` of the pruned, row-normalised operator: ``data =
    raw_ij m_j / kept_sum_i`` at ``indptr[i]`` on (the test of
    :func:`prune_counts`)."""
    for i in range(lo, hi):
        si = math.sqrt(mass[i] / rowsum[i])
        q = indptr[i]
        inv = 1.0 / kept_sum[i]
        for p in range(row_ptr[i], row_ptr[i + 1]):
            j = cols[p]
            if raw[p] * si * math.sqrt(mass[j] / rowsum[j]) >= prune:
                indices[q] = j
                data[q] = raw[p] * mass[j] * inv
                q += 1


def split_rows(row_ptr, parts):
    """Row bounds that split ``row_ptr``'s entries into ``parts`` equal
    shares (for threads)."""
    total = row_ptr[-1]
    cuts = [0] + [int(np.searchsorted(row_ptr, total * p // parts)) for p in range(1, parts)]
    cuts.append(len(row_ptr) - 1)
    return [(a, b) for a, b in zip(cuts[:-1], cuts[1:]) if b > a]


@numba.njit(cache=True, nogil=True, inline="always")
def _blend(S, rows_tab, cols_tab, r, c, weights, p, num):
    """One pixel's joint bilateral blend into ``num`` (float32, ``K``): tap
    ``t = a * nx + b`` is cell ``rows_tab[a, r] + cols_tab[b, c]`` of
    weight ``weights[p, t]``, summed in tap order in float32 as
    the preview's joint bilateral upsampling does; returns the clamped
    normaliser."""
    k = S.shape[1]
    for j in range(k):
        num[j] = 0.0
    den = np.float32(0.0)
    t = 0
    for a in range(rows_tab.shape[0]):
        ro = rows_tab[a, r]
        for b in range(cols_tab.shape[0]):
            cell = ro + cols_tab[b, c]
            wt = weights[p, t]
            for j in range(k):
                num[j] += wt * S[cell, j]
            den += wt
            t += 1
    return max(den, np.float32(1e-30))


@numba.njit(cache=True, nogil=True)
def upsample_binary(S, straddles, side, row_runs, col_runs, narrow_rows, narrow_cols,
                    narrow, wide_rows, wide_cols, wide, lost, epsilon, out):
    """The preview's binary selections (:func:`.upsampling.upsample_binary`)
    into ``out`` ``(K, h, w)``, anchor block by anchor block: ``row_runs``
    ``(n, 3)`` holds each run of preview rows of one anchor row (first row,
    end, anchor row), ``col_runs`` likewise for columns. A block whose
    anchor's window does not straddle ``epsilon`` takes its side; in the
    others each pixel takes its blend (the wide window where ``lost``)
    against ``epsilon`` (float32)."""
    k = S.shape[1]
    w = out.shape[2]
    num = np.empty(k, np.float32)
    for i in range(row_runs.shape[0]):
        r0, r1, ar = row_runs[i, 0], row_runs[i, 1], row_runs[i, 2]
        for q in range(col_runs.shape[0]):
            c0, c1, ac = col_runs[q, 0], col_runs[q, 1], col_runs[q, 2]
            if not straddles[ar, ac]:
                for j in range(k):
                    out[j, r0:r1, c0:c1] = side[ar, ac, j]
                continue
            for r in range(r0, r1):
                for c in range(c0, c1):
                    p = r * w + c
                    if lost[p]:
                        d = _blend(S, wide_rows, wide_cols, r, c, wide, p, num)
                    else:
                        d = _blend(S, narrow_rows, narrow_cols, r, c, narrow, p, num)
                    for j in range(k):
                        out[j, r, c] = num[j] / d > epsilon


@numba.njit(cache=True, nogil=True)
def tridiagonal_power_sum(alpha, beta, passes, out):
    """``out[:, j] = sum_{i<passes} T_j^i e_1``, ``T_j`` the symmetric
    tridiagonal matrix of diagonal ``alpha[:, j]`` and off-diagonal
    ``beta[:, j]`` (:func:`.passes.lanczos_sum`)."""
    m, k = alpha.shape
    x = np.empty(m)
    y = np.empty(m)
    for j in range(k):
        for r in range(m):
            x[r] = 0.0
            out[r, j] = 0.0
        x[0] = 1.0
        out[0, j] = 1.0
        reach = 1                  # T^i e_1 is zero beyond its first i + 1 entries
        for _ in range(1, passes):
            reach = min(reach + 1, m)
            for r in range(reach):
                v = alpha[r, j] * x[r]
                if r > 0:
                    v += beta[r - 1, j] * x[r - 1]
                if r + 1 < m:
                    v += beta[r, j] * x[r + 1]
                y[r] = v
            for r in range(reach):
                x[r] = y[r]
                out[r, j] += y[r]


@numba.njit(cache=True, nogil=True)
def nearest_node(values, cells, samp, extra, eligible, node, dist):
    """Node of each pixel (:func:`.nodes.cell_nodes`): the
    nearest, in float32 squared range distance, of its cell's samples (the
    cell's first node ``cells[i]``, then its further nodes ``extra[r,
    cell]`` that are ``eligible``, a later one only if strictly nearer),
    written to ``node`` and ``dist``."""
    m, nch = values.shape
    for i in range(m):
        c = cells[i]
        best = c
        d = np.float32(0.0)
        for ch in range(nch):
            t = values[i, ch] - samp[c, ch]
            d += t * t
        for r in range(extra.shape[0]):
            j = extra[r, c]
            if j < 0 or not eligible[j]:
                continue
            e = np.float32(0.0)
            for ch in range(nch):
                t = values[i, ch] - samp[j, ch]
                e += t * t
            if e < d:
                best = j
                d = e
        node[i] = best
        dist[i] = d


@numba.njit(cache=True, nogil=True)
def nearer_new_node(values, cells, index, samp, nearest):
    """``nearest[i] = min(nearest[i], |values[i] - samp[index[cells[i]]]|^2)``
    where the pixel's cell has a new node (``index >= 0``), float32."""
    m, nch = values.shape
    for i in range(m):
        j = index[cells[i]]
        if j < 0:
            continue
        e = np.float32(0.0)
        for ch in range(nch):
            t = values[i, ch] - samp[j, ch]
            e += t * t
        if e < nearest[i]:
            nearest[i] = e


@numba.njit(cache=True, nogil=True)
def filter_kernel_lower(lo, hi, d, g, inv_sigma_s, inv_sigma_r, z):
    """Rows ``lo:hi`` of the lower triangle (``j <= i``) of the paper's kernel
    (eq. 8), ``z[i, j] = exp(-Delta_ij^2 / sigma_s - ||g_i - g_j||^2 / sigma_r)``,
    for :func:`.exact.propagate_exact`, which reads only that triangle.

    ``Delta`` is the great-circle angle from the chord (accurate at the small
    angles that dominate the kernel); the squared range distance expands as
    ``|g_i|^2 + |g_j|^2 - 2 g_i.g_j``, clamped at 0, as the numpy statement
    of the tests does.
    """
    nch = g.shape[1]
    for i in range(lo, hi):
        gi2 = 0.0
        for c in range(nch):
            gi2 += g[i, c] * g[i, c]
        for j in range(i + 1):
            dot = d[i, 0] * d[j, 0] + d[i, 1] * d[j, 1] + d[i, 2] * d[j, 2]
            chord = math.sqrt(max(2.0 - 2.0 * dot, 0.0))
            angle = 2.0 * math.asin(min(chord / 2.0, 1.0))
            gj2 = 0.0
            gij = 0.0
            for c in range(nch):
                gj2 += g[j, c] * g[j, c]
                gij += g[i, c] * g[j, c]
            r2 = max(gi2 + gj2 - 2.0 * gij, 0.0)
            z[i, j] = math.exp(-angle * angle * inv_sigma_s - r2 * inv_sigma_r)
