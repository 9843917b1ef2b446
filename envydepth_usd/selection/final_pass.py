"""The filter's last pass, taken at the probe's own pixels.

After the passes on the work grid (:mod:`.passes`), each fine pixel near a
selection's boundary takes the last pass of eq. 7 from the nodes around it,
with the filter's own weights (:func:`final_pass`); a pixel whose nearest
cells all lie on one side of the threshold keeps that side without it
(:func:`fill_away_from_boundaries`).
"""

from __future__ import annotations

import numpy as np

from ..latlong import pixel_directions_at
from .operator import TRUNCATION, nodes_by_rank
from .upsampling import straddles
from .workgrid import cell_neighbourhood, work_grid

__all__ = ["final_pass", "fill_away_from_boundaries", "FINAL_PASS_WINDOW", "FINAL_PASS_REACH",
           "FINAL_PASS_MARGIN"]

#: Offsets from a pixel's anchor cell (the cell whose centre is up-left of
#: it) of the 2 x 2 cells whose nodes decide whether it needs the final pass.
FINAL_PASS_WINDOW = range(0, 2)
#: The final pass blends the nodes of the cells within this many spatial
#: deviations plus this many cell pitches of the pixel's cell centre (so
#: every node within FINAL_PASS_REACH deviations of the pixel itself).
FINAL_PASS_REACH = 2.0
FINAL_PASS_MARGIN = 0.5


def final_pass(S, node_rep, modes, variance, mass, extra, guide, hc, wc,
                sigma_r, sigma_s, pixels, iterations, start=None, grid=None):
    """The last pass of the filter (eq. 7), evaluated at fine pixels from the
    nodes' selections after the other passes.

    Pixel ``i`` takes the weighted mean of the nodes within reach, each
    weighing as many fine pixels as it stands for (``mass``) times the
    *expected* range weight between pixel ``i``'s own range encoding and a
    pixel of the node's mode (a Gaussian convolved with a Gaussian, the
    pixel's variance zero), times the spatial weight of eq. 8. That is the
    paper's pass with its sum over pixels estimated from the nodes; unlike
    a joint bilateral upsampling's few taps, it sees every node the
    filter's kernel reaches, so a pixel on a feature smaller than a cell
    finds the feature's nodes wherever they are, and an edge pixel is
    weighed against both sides by the filter's own weights.

    The pixel's own weight in eq. 7 is 1, against ``a_i`` for all the
    others together: a pixel unlike everything around it (an anti-aliased
    rim) barely moves from its start in ``iterations`` passes. Its value is
    therefore ``F + (1 + a_i)^-T (S0 - F)`` with ``F`` the weighted mean,
    which is exact if its neighbours kept their final values throughout.

    The spatial weight uses the chord for the great-circle distance (as a
    dot product; 0.6% apart in weight at three standard deviations), so the
    log weight of every pixel-node pair is one inner product: the pass is,
    per work-grid cell, two small matrix products and an exponential.

    Parameters
    ----------
    S : (N, K) ndarray
        Node selections.
    pixels : (M,) int ndarray
        Flat fine indices to evaluate.
    start : (K, M) ndarray, optional
        The pixels' values before the first pass (their seeds); zero if
        not given.
    grid : WorkGrid, optional
        The cells (default: the regular ``hc x wc`` grid).

    Returns
    -------
    (M, K) ndarray of float32
    """
    h, w, nch = guide.shape
    k = S.shape[1]
    out = np.empty((pixels.size, k), np.float32)
    if pixels.size == 0:
        return out
    std = np.sqrt(sigma_s / 2.0)
    # every node within FINAL_PASS_REACH deviations of a pixel of the cell
    radius = float(FINAL_PASS_REACH * std + FINAL_PASS_MARGIN * np.pi / hc)
    grid = work_grid(h, w, hc, wc, reduced=False) if grid is None else grid
    indptr, indices, _ = cell_neighbourhood(grid, radius, within=float(TRUNCATION * std))
    # every node of every cell within reach: each cell's nodes by rank
    ranks = nodes_by_rank(grid.n, extra)
    var = np.zeros(len(modes)) if variance is None else np.asarray(variance, np.float64)
    if var.ndim == 2:
        # (the pass's one-inner-product form takes one variance per node:
        # the grey and the across variance averaged over the channels)
        var = (var[:, 0] + (nch - 1) * var[:, 1]) / nch
    D = sigma_r + 2.0 * var
    mu = np.asarray(modes, dtype=np.float64)
    m = np.ones(len(mu)) if mass is None else np.asarray(mass, np.float64)
    rr, cc = np.divmod(node_rep, w)
    G = np.concatenate([-1.0 / D[:, None], 2.0 * mu / D[:, None],
                        (2.0 / sigma_s) * pixel_directions_at(h, w, rr, cc),
                        (np.log(m) + 0.5 * nch * np.log(sigma_r / D)
                         - (mu * mu).sum(1) / D - 2.0 / sigma_s)[:, None]], axis=1)
    G = G.astype(np.float32)
    S1 = np.ones((len(S), k + 1), np.float32)       # the last column sums the weights
    S1[:, :k] = S
    r, c = np.divmod(pixels, w)
    cell = grid.cell_of(r, c)
    order = np.argsort(cell, kind="stable")
    bounds = np.r_[0, np.cumsum(np.bincount(cell, minlength=grid.n))]
    r, c = r[order], c[order]
    # per pixel, in cell order: [|g|^2, g, direction, 1]
    g = guide.reshape(-1, nch)[pixels[order]].astype(np.float32)
    F = np.empty((g.shape[0], nch + 5), np.float32)
    F[:, 0] = (g * g).sum(1)
    F[:, 1:nch + 1] = g
    F[:, nch + 1:nch + 4] = pixel_directions_at(h, w, r, c)
    F[:, nch + 4] = 1.0
    num = np.empty((pixels.size, k + 1), np.float32)
    # (two threads measured no faster: the per-cell products are too small)
    for t in np.flatnonzero(np.diff(bounds)):
        lo, hi = bounds[t], bounds[t + 1]
        nodes = ranks[:, indices[indptr[t]:indptr[t + 1]]].ravel()
        if extra is not None:
            nodes = nodes[nodes >= 0]
        W = F[lo:hi] @ G[nodes].T                   # log weights, at most log(mass)
        np.maximum(W, np.float32(-80.0), out=W)     # no float32 subnormals
        np.exp(W, out=W)
        np.matmul(W, S1[nodes], out=num[lo:hi])
    den = num[:, k:]
    val = num[:, :k] / den
    # the pixel's own inertia: (1 + a)^-T, a = den
    stay = np.exp(-iterations * np.log1p(den))
    if start is not None:
        val += stay * (np.asarray(start, np.float32)[:, order].T - val)
    else:
        val -= stay * val
    out[order] = val
    return out


def fill_away_from_boundaries(S, extra, hc, wc, h, w, epsilon, binary, grid=None):
    """Where the last pass need not be taken at full resolution.

    Without ``epsilon``: nowhere (every pixel is evaluated). With it, a
    pixel whose nearest 2 x 2 cells (:data:`FINAL_PASS_WINDOW`, every node
    of each) all lie on one side of ``epsilon`` for every layer keeps that
    side, and as soft value its own cell's node's; the others are returned
    for :func:`final_pass`. (The 4 x 4 cells around it select the same
    pixels, measured, at twice the cost.)

    On a reduced ``grid`` each cell of the regular ``hc x wc`` grid reads
    the cell that holds its centre (a pixel's own cell is always among
    those of its 2 x 2 regular cells: a reduced cell is at least as wide
    as a regular one).

    Returns the filled ``(K, H, W)`` output (bool if ``binary``) and the
    flat indices of the pixels still to evaluate.
    """
    k = S.shape[1]
    n = hc * wc if grid is None else grid.n
    dtype = bool if binary else np.float32
    if epsilon is None:
        return np.empty((k, h, w), dtype), np.arange(h * w)
    Sc = S[:n].astype(np.float32)
    above = Sc > epsilon
    below = ~above
    for x in ([] if extra is None else extra):
        has = np.flatnonzero(x >= 0)
        up = S[x[has]] > epsilon
        above[has] |= up
        below[has] |= ~up
    cells = Sc
    if grid is not None and not grid.regular:
        at = grid.of_regular_cell
        above, below = above[at], below[at]
    straddle, side = straddles(above.reshape(hc, wc, k), below.reshape(hc, wc, k),
                                 FINAL_PASS_WINDOW)
    ay = np.floor((np.arange(h) + 0.5) * hc / h - 0.5).astype(np.int64) + 1
    ax = np.floor((np.arange(w) + 0.5) * wc / w - 0.5).astype(np.int64) % wc
    todo = straddle[ay][:, ax]
    if binary:
        out = np.ascontiguousarray(np.moveaxis(side[ay][:, ax], 2, 0))
    elif grid is None or grid.regular:
        cy, cx = np.arange(h) * hc // h, np.arange(w) * wc // w
        out = np.ascontiguousarray(np.moveaxis(cells.reshape(hc, wc, k)[cy][:, cx], 2, 0))
    else:
        own = grid.cell_of(np.arange(h)[:, None], np.arange(w)[None, :])
        out = np.ascontiguousarray(np.moveaxis(cells[own], 2, 0))
    return out, np.flatnonzero(todo)
