"""How a work-grid cell stands for its fine pixels: its nodes.

Each cell of the work grid (:mod:`.workgrid`) is represented by one fine
pixel (:func:`representatives`: the seeded pixel nearest its centre where it
holds a seed, else its centre pixel), whose *mode* is the cell's pixels that
resemble it. A cell whose pixels do not all resemble its sample gets further
nodes (:func:`cell_nodes`), and each node carries its mode's mean and
texture variance, its mass (the pixels it stands for) and, per layer, its
held share of seeded pixels. A :class:`NodeModel` says how many nodes and
how wide their modes are; :data:`NODE_MODELS` holds the two the engine
offers, ``fine`` (the default) and ``fast``.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from . import kernels
from .operator import PRUNE
from .workgrid import work_grid

__all__ = ["NodeModel", "NODE_MODELS", "cell_modes", "cell_nodes", "representatives",
           "nearest_seeded", "MODE_WINDOW", "SECOND_NODE_SHARE", "MAX_NODES_PER_CELL"]

#: Squared range distance, in units of sigma_r, within which a fine pixel
#: counts as the same mode as its cell's sample (cell_modes).
MODE_WINDOW = 3.0
#: A cell gets a further node when at least this share of its pixels lies
#: outside the modes of its nodes so far (cell_nodes), up to
#: MAX_NODES_PER_CELL nodes.
SECOND_NODE_SHARE = 0.1
#: The fast node model's limit. With its wide modes a third node helps the
#: courtyard's fronts (band0 0.957 -> 0.965 against the paper's filter at
#: 256x128) and costs the interior's window (0.944 -> 0.878); more nodes pay
#: only with narrower modes (the fine model, NODE_MODELS).
MAX_NODES_PER_CELL = 2


@dataclasses.dataclass(frozen=True)
class NodeModel:
    """How the sub-sampled engine stands for the fine pixels of a work-grid cell.

    Attributes
    ----------
    max_nodes : int
        Nodes a cell may have (:func:`cell_nodes`).
    mode_window : float
        Squared range distance, in units of sigma_r, within which a pixel
        belongs to a node's mode; pixels outside every mode of a cell make
        a further node.
    grey_axis : bool
        Model a node's texture along the grey axis ``(1, ..., 1) / sqrt(C)``
        apart from across it: two points at the mean plus and minus the
        standard deviation along it, normal across it, instead of one
        variance averaged over the channels. Why: a grey edge's
        anti-aliased pixels vary along the grey axis only, and in the
        paper's filter they are a bridge (two small steps weigh far more
        than one large one); an averaged variance understates that spread
        about threefold and lets several times too little selection through
        the edge, a Gaussian along the axis has tails no cell's pixels have
        and lets several times too much (``benchmarks/edge_leak.py``).
    prune : float
        Row-normalised weights below this are dropped
        (:func:`.operator.work_operator`).
    texture_window : float, optional
        Squared range distance, in units of sigma_r, within which a node's
        pixels give its mean and variance (default: ``mode_window``). A
        pixel beyond the mode but within this window is the node's texture,
        not another mode; beyond it (a cell that ran out of nodes) it is
        left out, so an edge is not mistaken for texture.
    """

    max_nodes: int = MAX_NODES_PER_CELL
    mode_window: float = MODE_WINDOW
    grey_axis: bool = False
    prune: float = PRUNE
    texture_window: float | None = None


#: The sub-sampled engine's node models. ``fast``: two nodes a cell, wide
#: modes. ``fine`` (the default, :data:`.engine.DEFAULT_ENGINE`): up to four nodes
#: of narrow modes with their texture along the grey axis; against the
#: paper's filter at 256x128 every benchmark layer but one reaches IoU 0.97
#: (the fast model: 14 of 18), at 1.1-1.6x the fast model's time
#: (benchmarks/README.md). Its nodes' texture is read over the fast model's
#: wider window (the interior's 12-pixel lamps: IoU 0.692 -> 0.923).
NODE_MODELS = {"fast": NodeModel(), "fine": NodeModel(4, 1.0, True, texture_window=MODE_WINDOW)}


def cell_modes(guide, gc, hc, wc, sigma_r, samples_per_cell=8, cell_rows=None):
    """Colour and texture of each work-grid cell's mode.

    A cell's *mode* is the fine pixels of the cell that resemble the cell's
    sample: within ``MODE_WINDOW * sigma_r`` of it in squared range
    distance. Pixels across an edge are another mode and are left out, so
    an edge cell is not mistaken for a textured one.

    Why: one sample per cell stands for many pixels. On real texture the
    paper's filter links two cells through the *average* range weight of
    all their pixel pairs; a single pair of samples over- or under-states it
    at random (a sample is off its mode's mean by the texture itself). The
    mode's mean and variance let :func:`.operator.work_operator` use the expected
    weight instead (``tests/test_selection.py`` checks it against the
    brute-force pixel-pair average). The fine pixels are strided to at most
    ``samples_per_cell`` a side per cell: enough for a mean and a variance,
    and the cost stays flat with the probe's size.

    Parameters
    ----------
    guide : (H, W, C) ndarray
        Full-resolution range encoding.
    gc : (hc * wc, C) ndarray
        Each cell's sample (see :func:`representatives`).
    cell_rows : (int, int), optional
        Only the cells of rows ``a <= row < b`` (what the whole grid gives
        there, bit for bit: a cell's mode uses its own pixels only).

    Returns
    -------
    modes : (hc * wc, C) ndarray of float64
        Mean range encoding of each cell's mode.
    variance : (hc * wc,) ndarray of float64
        Its variance per channel, averaged over the channels. (With
        ``cell_rows``, ``(b - a) * wc`` of each.)
    """
    h, w, nch = guide.shape
    sr = max(1, (h // hc) // samples_per_cell)
    sc = max(1, (w // wc) // samples_per_cell)
    rows = np.arange(0, h, sr)
    a, b = (0, hc) if cell_rows is None else cell_rows
    rows = rows[(rows * hc // h >= a) & (rows * hc // h < b)]
    cols = np.arange(0, w, sc)
    g = np.asarray(guide, dtype=np.float32)[rows][:, cols]
    rcell = rows * hc // h
    ccell = cols * wc // w
    rstart = np.searchsorted(rcell, np.arange(a, b))
    cstart = np.searchsorted(ccell, np.arange(wc))
    centre = np.asarray(gc, dtype=np.float32).reshape(hc, wc, nch)[rcell][:, ccell]
    d = g - centre
    m = (np.einsum("rwc,rwc->rw", d, d) <= MODE_WINDOW * sigma_r).astype(np.float32)

    def cell_sums(x):
        return np.add.reduceat(np.add.reduceat(x, rstart, axis=0), cstart, axis=1)

    # A cell whose strided pixels all missed its sample's mode counts as
    # untextured (n = 0 there).
    n = np.maximum(cell_sums(m).astype(np.float64), 1.0)
    dm = d * m[..., None]
    mean = cell_sums(dm).astype(np.float64) / n[..., None]
    sq = cell_sums(np.einsum("rwc,rwc->rw", dm, d)).astype(np.float64) / n
    var = (np.maximum(sq - (mean ** 2).sum(-1), 0.0) / nch).ravel()
    return np.asarray(gc, dtype=np.float64)[a * wc:b * wc] + mean.reshape(-1, nch), var


def cell_nodes(guide, S0, rep, hc, wc, sigma_r, samples_per_cell=5, max_nodes=None,
               mode_window=None, grey_axis=False, texture_window=None, grid=None):
    """Up to :data:`MAX_NODES_PER_CELL` nodes per work-grid cell: its
    sample's mode, then, one at a time, the pixels that resemble none of
    the nodes so far.

    A cell that straddles an edge, or holds a feature smaller than itself
    (a lamp, a gap between curtains), has pixels that do not resemble its
    sample. One node per cell drops them from the filter: light cannot leak
    through them to the far side of a thin edge as it does in the paper's
    filter, and nothing carries their own selection. Where at least
    :data:`SECOND_NODE_SHARE` of a cell's pixels lie outside the modes of
    its nodes so far, they become a further node, represented by the one of
    them nearest their mean (a colour that occurs, not a blend). Each pixel
    belongs to the nearest of its cell's samples; each node's pixels within
    ``texture_window * sigma_r`` of its sample (by default its mode, those
    within ``mode_window * sigma_r``) give its mean and variance as in
    :func:`cell_modes`, its mass is its share of the
    cell's pixels, and its held share (:func:`.passes.iterate`) counts the
    seeded pixels that belong to it. Pixels are strided to at most
    ``samples_per_cell`` a side per cell, as in :func:`cell_modes`.

    Parameters
    ----------
    max_nodes : int, optional
        Nodes a cell may have (default :data:`MAX_NODES_PER_CELL`).
    mode_window : float, optional
        Squared range distance, in units of ``sigma_r``, of a node's mode
        (default :data:`MODE_WINDOW`).
    grey_axis : bool
        Return each node's variance along the grey axis and across it
        (see :class:`NodeModel`) instead of one averaged over the channels.
    texture_window : float, optional
        Squared range distance, in units of ``sigma_r``, of the pixels that
        give a node's mean and variance (default ``mode_window``; see
        :class:`NodeModel`).
    grid : WorkGrid, optional
        The cells (default: the regular ``hc x wc`` grid); ``hc * wc``
        below is then its number of cells.

    Returns
    -------
    extra : (R, hc * wc) int
        Node index of each cell's further nodes (row ``r``: its node
        ``r + 2``), -1 where none; the first node of cell ``c`` is node
        ``c``, and the further nodes are numbered from ``hc * wc`` on, row
        by row, in cell order within a row. ``R = max_nodes - 1`` at most
        (rows no cell uses are left out).
    node_rep : (N,) int
        Flat fine index of each node's sample.
    modes, variance, mass : (N, C), (N,), (N,) float64
        ``variance`` is ``(N, 2)`` with ``grey_axis``: the variance of the
        node's grey coordinate (along ``(1, ..., 1) / sqrt(C)``) and its
        variance per channel across that axis.
    free, pinned : (N, K) float64
        The held share of each node and its value, per layer (see :func:`.passes.iterate`).
    """
    h, w, nch = guide.shape
    k = S0.shape[0]
    grid = work_grid(h, w, hc, wc, reduced=False) if grid is None else grid
    n = grid.n
    max_nodes = MAX_NODES_PER_CELL if max_nodes is None else int(max_nodes)
    mode_window = MODE_WINDOW if mode_window is None else float(mode_window)
    flat_guide = guide.reshape(-1, nch)
    sr = max(1, (h // hc) // samples_per_cell)
    sc = max(1, (w // wc) // samples_per_cell)
    rows = np.arange(0, h, sr)
    cols = np.arange(0, w, sc)
    g = np.ascontiguousarray(np.asarray(guide, dtype=np.float32)[::sr, ::sc]).reshape(-1, nch)
    cell = grid.cell_of(rows[:, None], cols[None, :]).ravel()
    pix = (rows[:, None] * w + cols[None, :]).ravel()
    samp1 = flat_guide[rep].astype(np.float32)
    d1 = g - samp1[cell]
    nearest = np.einsum("mc,mc->m", d1, d1)
    del d1
    window = np.float32(mode_window * sigma_r)
    texture = window if texture_window is None else np.float32(float(texture_window) * sigma_r)
    cnt = np.bincount(cell, minlength=n).astype(np.float64)
    extra, reps = [], [rep]
    N = n
    for _ in range(max_nodes - 1):
        outside = nearest > window
        n_out = np.bincount(cell, weights=outside, minlength=n)
        has = (n_out > 0) & (n_out >= SECOND_NODE_SHARE * cnt)
        if not has.any():
            break
        # the new sample: the outside pixel nearest the outside pixels' mean
        cand = np.flatnonzero(outside & has[cell])
        cc = cell[cand]
        mean_out = np.stack([np.bincount(cc, weights=g[cand, c], minlength=n)
                             for c in range(nch)], axis=1) / np.maximum(n_out, 1)[:, None]
        diff = g[cand] - mean_out[cc]
        d_mean = np.einsum("mc,mc->m", diff, diff)
        # per cell the nearest, the first in raster order among equals
        # (minimum.at twice, as nearest_seeded: no sort)
        least = np.full(n, np.inf, dtype=d_mean.dtype)
        np.minimum.at(least, cc, d_mean)
        near = d_mean == least[cc]
        first = np.full(n, len(pix), dtype=np.int64)
        np.minimum.at(first, cc[near], cand[near])
        best = first[first < len(pix)]
        new_cells = cell[best]
        idx = np.full(n, -1, dtype=np.int64)
        idx[new_cells] = N + np.arange(new_cells.size)
        N += new_cells.size
        extra.append(idx)
        reps.append(pix[best])
        local = np.full(n, -1, dtype=np.int64)
        local[new_cells] = np.arange(new_cells.size)
        kernels.nearer_new_node(g, cell, local, flat_guide[pix[best]].astype(np.float32),
                                nearest)
    extra = np.array(extra, dtype=np.int64).reshape(-1, n)
    node_rep = np.concatenate(reps)
    node_cell = np.r_[np.arange(n), np.concatenate([np.flatnonzero(x >= 0) for x in extra])
                      if len(extra) else np.zeros(0, np.int64)]
    samp = flat_guide[node_rep].astype(np.float32)

    def nearer(values, cells, eligible=None):
        """Node of each pixel: the nearest of its cell's samples (of the
        ``eligible`` nodes only, the cell's first node always one), and
        the squared range distance to it (a compiled loop)."""
        node = np.empty(len(cells), dtype=np.int64)
        dist = np.empty(len(cells), dtype=np.float32)
        kernels.nearest_node(np.ascontiguousarray(values, dtype=np.float32),
                             np.ascontiguousarray(cells, dtype=np.int64), samp, extra,
                             np.ones(N, bool) if eligible is None else eligible, node, dist)
        return node, dist

    node_of = nearer(g, cell)[0]
    dd = g - samp[node_of]
    inmode = np.einsum("mc,mc->m", dd, dd) <= texture
    n_mode = np.maximum(np.bincount(node_of, weights=inmode, minlength=N), 1.0)
    mean = np.stack([np.bincount(node_of, weights=dd[:, c] * inmode, minlength=N)
                     for c in range(nch)], axis=1) / n_mode[:, None]
    sq = np.bincount(node_of, weights=np.einsum("mc,mc->m", dd, dd) * inmode,
                     minlength=N) / n_mode
    total = np.maximum(sq - (mean ** 2).sum(1), 0.0)
    if grey_axis and nch > 1:
        grey = dd.sum(1) / np.sqrt(nch)
        gm = np.bincount(node_of, weights=grey * inmode, minlength=N) / n_mode
        gq = np.bincount(node_of, weights=grey * grey * inmode, minlength=N) / n_mode
        v_grey = np.clip(gq - gm ** 2, 0.0, total)
        variance = np.stack([v_grey, (total - v_grey) / (nch - 1)], axis=1)
    else:
        variance = total / nch
    modes = samp.astype(np.float64) + mean
    share = np.bincount(node_of, minlength=N) / cnt[node_cell]
    counts = grid.pixel_counts()
    mass = np.maximum(share * counts[node_cell], 1.0)
    free = np.ones((N, k))
    pinned = np.zeros((N, k))
    flat = S0.reshape(k, -1)
    seeded = np.nonzero((flat != 0).any(axis=0))[0]
    if seeded.size:
        r, c = np.divmod(seeded, w)
        values = flat_guide[seeded].astype(np.float32)
        cells = grid.cell_of(r, c)
        node, dist = nearer(values, cells)
        # A seeded pixel unlike its nearest node (outside its mode) is held
        # on the nearest node whose sample is itself painted (a seeded
        # cell's first node always is): otherwise a lamp's painted pixel
        # could hold the node of the unpainted halo beside it, which the
        # paper's filter leaves almost untouched (the interior's lamps).
        unlike = np.flatnonzero(dist > window)
        if unlike.size and len(extra):
            painted = (flat[:, node_rep] != 0).any(axis=0)
            node[unlike] = nearer(values[unlike], cells[unlike], painted)[0]
        for j in range(k):
            v = flat[j, seeded].astype(np.float64)
            free[:, j] -= np.bincount(node, weights=v != 0, minlength=N) / mass
            pinned[:, j] = np.bincount(node, weights=v, minlength=N) / mass
        np.clip(free, 0.0, 1.0, out=free)
        np.clip(pinned, -1.0, 1.0, out=pinned)
    return extra, node_rep, modes, variance, mass, free, pinned


def representatives(S0, hc, wc, grid=None):
    """Each work-grid cell's representative pixel (see :func:`representatives`),
    with the flat indices of the seeded pixels (of any layer) and their cells.
    ``grid``: the cells (default: the regular ``hc x wc`` grid)."""
    k, h, w = S0.shape
    grid = work_grid(h, w, hc, wc, reduced=False) if grid is None else grid
    rs, cs = grid.centre_pixels()
    rep = rs * w + cs
    seeded = np.nonzero((S0.reshape(k, -1) != 0).any(axis=0))[0]
    cells, nearest, _, cell = nearest_seeded(seeded, h, w, hc, wc, grid)
    rep[cells] = nearest
    return rep, seeded, cell


def nearest_seeded(seeded, h, w, hc, wc, grid=None):
    """The seeded pixel nearest the centre of each work-grid cell that holds
    any (the first in raster order among equals); ``grid``: the cells
    (default: the regular ``hc x wc`` grid).

    Parameters
    ----------
    seeded : (n,) int ndarray
        Flat indices of the seeded pixels of an ``(h, w)`` probe, ascending.

    Returns
    -------
    cells, nearest : (m,) int ndarray
        The cells holding a seeded pixel, and that pixel.
    dist : (m,) float ndarray
        Its squared distance from the cell's centre, in pixels.
    cell : (n,) int ndarray
        The cell of each seeded pixel.
    """
    r, c = np.divmod(seeded, w)
    grid = work_grid(h, w, hc, wc, reduced=False) if grid is None else grid
    n = grid.n
    cell = grid.cell_of(r, c)
    if not seeded.size:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0), cell
    cr, cc = grid.centres()
    dist = (r + 0.5 - cr[cell]) ** 2 + (c + 0.5 - cc[cell]) ** 2
    # minimum.at twice, (distance, then index): no sort of the seeded pixels
    best = np.full(n, np.inf)
    np.minimum.at(best, cell, dist)
    near = dist == best[cell]
    first = np.full(n, h * w, dtype=np.int64)
    np.minimum.at(first, cell[near], seeded[near])
    cells = np.flatnonzero(first < h * w)
    return cells, first[cells], best[cells], cell
